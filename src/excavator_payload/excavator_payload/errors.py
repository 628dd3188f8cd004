"""The one exception type that offline commands turn into a one-line message."""
from __future__ import annotations


class UserError(Exception):
    """A mistake in the user's input: bad file, bad bag, bad arguments.

    exit_code 1 is bad data, 2 a usage mistake (contract: offline commands
    never print a traceback for these).
    """

    def __init__(self, message: str, exit_code: int = 1) -> None:
        super().__init__(message.splitlines()[0] if message else 'error')
        self.exit_code = exit_code

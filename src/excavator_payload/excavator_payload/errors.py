"""The one exception type that offline commands turn into a one-line message, and that line."""
from __future__ import annotations


class UserError(Exception):
    """A mistake in the user's input: bad file, bad bag, bad arguments.

    exit_code 1 is bad data, 2 a usage mistake (contract: offline commands
    never print a traceback for these).
    """

    def __init__(self, message: str, exit_code: int = 1) -> None:
        super().__init__(message.splitlines()[0] if message else 'error')
        self.exit_code = exit_code


def one_line(what: object) -> str:
    """`what` (an exception or a text) as one line: whitespace runs collapsed; an exception without
    a message by its type's name."""
    text = ' '.join(str(what).split())
    if not text and isinstance(what, BaseException):
        return type(what).__name__
    return text

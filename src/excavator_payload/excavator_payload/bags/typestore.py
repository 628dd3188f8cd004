"""Message definitions for rosbags: ROS 2 Jazzy's, or a bag's own definition of one contract type.

Bags are written with Jazzy's definitions (`TYPESTORE`, built on first use:
about 0.15 s that `estimate` need not pay, since the codec decodes Jazzy's
layouts without it). Reading parses no definition unless it must: a contract
topic whose type hash is not Jazzy's (or that has no hash but a definition) is
decoded by that definition alone; the definitions of other topics are never
looked at (a bag recorded with service events holds definitions rosbags
cannot parse). rosbags' type system (16 ms of imports) is imported only then.
"""
from __future__ import annotations

import functools
from typing import TYPE_CHECKING, Any

from rosbags.interfaces import Connection, MessageDefinitionFormat

from excavator_payload.bags.streams import BagError
from excavator_payload.errors import one_line

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore


@functools.cache
def jazzy() -> Typestore:
    """The ROS 2 Jazzy message definitions (`TYPESTORE`): bags are written with them, the codec's
    layouts are theirs."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


if TYPE_CHECKING:
    TYPESTORE: Typestore
    """`jazzy()`, built on first use (the module's `__getattr__`)."""


def __getattr__(name: str) -> Any:
    if name == 'TYPESTORE':
        return jazzy()
    raise AttributeError(f'module {__name__!r} has no attribute {name!r}')


_IDL_SEPARATOR = '=' * 80 + '\n'


def own_typestore(connection: Connection, where: str) -> Typestore:
    """A typestore holding the definition `connection` carries of its type (and what that uses).

    BagError (one line, `where` first) when the bag holds none or one rosbags cannot parse.
    """
    from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore

    msgdef = connection.msgdef
    what = f'{where}: topic {connection.topic}: its definition of {connection.msgtype}'
    if msgdef.format == MessageDefinitionFormat.NONE or not msgdef.data:
        raise BagError(f"{what} differs from ROS 2 Jazzy's and the bag does not hold it")
    try:
        if msgdef.format == MessageDefinitionFormat.MSG:
            types = get_types_from_msg(msgdef.data, connection.msgtype)
        elif msgdef.data.startswith(f'{_IDL_SEPARATOR}IDL: '):
            types = {}
            for part in msgdef.data.split(_IDL_SEPARATOR)[1:]:
                types.update(get_types_from_idl(part.split('\n', 1)[1]))
        else:
            types = get_types_from_idl(msgdef.data)
        store = get_typestore(Stores.EMPTY)
        store.register(types)
    except Exception as exc:  # noqa: BLE001 - any parse failure is one line for the user
        reason = one_line(exc)[:200]
        raise BagError(f'{what} cannot be parsed: {reason}') from None
    return store


def definition_hash(connection: Connection, where: str) -> str:
    """The RIHS01 hash of the connection's type: the recorded one, else that of its own definition
    (parsed), else '' (a bag that records neither)."""
    if connection.digest:
        return connection.digest
    if connection.msgdef.format == MessageDefinitionFormat.NONE or not connection.msgdef.data:
        return ''
    store = own_typestore(connection, where)
    try:
        return store.hash_rihs01(connection.msgtype)
    except Exception as exc:  # noqa: BLE001 - an incomplete definition is one line for the user
        reason = one_line(exc)[:200]
        raise BagError(f'{where}: topic {connection.topic}: its definition of '
                       f'{connection.msgtype} is incomplete: {reason}') from None


__all__ = ['TYPESTORE', 'definition_hash', 'jazzy', 'own_typestore']

"""Reading and writing ROS 2 parameter files as ROS reads them.

ROS 2 parses parameter files as YAML 1.2, where `1.0e5` and `1e5` are numbers (a
YAML 1.1 reader such as PyYAML makes them strings), so this module uses ruamel.yaml
in its pure safe mode. A file maps node names (`/**` for every node) to
`ros__parameters` mappings; rclpy hands a node its parameters with dotted names
(`machine.boom.length`), hence flatten and unflatten.
"""
from __future__ import annotations

import array
import copy
import os
import re
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from ruamel.yaml import YAML
from ruamel.yaml.error import MarkedYAMLError, YAMLError

from excavator_payload.errors import one_line

WILDCARD_NODE = '/**'


class ParameterFileError(ValueError):
    """A parameter file that cannot be read; the message is one line naming the file and the
    reason."""


def _yaml() -> YAML:
    y = YAML(typ='safe', pure=True)
    y.default_flow_style = False
    # set on the representer: YAML's own attribute is typed None in ruamel (None = sort)
    y.representer.sort_base_mapping_type_on_output = False
    return y


def _yaml_reason(exc: YAMLError) -> str:
    if isinstance(exc, MarkedYAMLError) and exc.problem:
        mark = exc.problem_mark
        where = f' at line {mark.line + 1}, column {mark.column + 1}' if mark is not None else ''
        return one_line(f'not valid YAML: {exc.problem}{where}')
    return one_line(f'not valid YAML: {exc}')


def _node_parameters(doc: Any, path: str) -> dict[str, Any]:
    """The ros__parameters of the `/**` entry, else of the only node entry (descending
    namespaces)."""
    if not isinstance(doc, Mapping):
        kind = 'empty' if doc is None else f'a {type(doc).__name__}, not a mapping of node names'
        raise ParameterFileError(f'{path}: not a ROS 2 parameter file (the document is {kind})')
    if WILDCARD_NODE in doc:
        node, entry = WILDCARD_NODE, doc[WILDCARD_NODE]
    elif len(doc) == 1:
        node, entry = next(iter(doc.items()))
        node = str(node)
        while isinstance(entry, Mapping) and 'ros__parameters' not in entry and len(entry) == 1:
            child, inner = next(iter(entry.items()))
            if not isinstance(inner, Mapping):
                break
            node, entry = f'{node}/{child}', inner
    else:
        names = ', '.join(repr(str(k)) for k in doc)
        raise ParameterFileError(f"{path}: no '{WILDCARD_NODE}' entry and several node entries "
                                 f"({names}); cannot choose")
    if not isinstance(entry, Mapping) or 'ros__parameters' not in entry:
        raise ParameterFileError(f"{path}: no ros__parameters under '{node}'")
    params = entry['ros__parameters']
    if not isinstance(params, Mapping):
        raise ParameterFileError(f"{path}: ros__parameters under '{node}' is not a mapping")
    return dict(params)


_PARSED: dict[tuple[str, str], Any] = {}
"""Documents parsed, by path and text: a command reads one file for several models, and the pure
YAML parser takes a tenth of a second for an identified parameter file."""


def load_parameter_file(path: str | os.PathLike[str]) -> dict[str, Any]:
    """The ros__parameters mapping of a ROS 2 parameter file: of its `/**` entry, or of its only
    node entry."""
    p = os.fspath(path)
    try:
        text = Path(p).read_text(encoding='utf-8')
    except FileNotFoundError:
        raise ParameterFileError(f'{p}: no such file') from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ParameterFileError(one_line(f'{p}: cannot read: {exc}')) from None
    key = (p, text)
    if key not in _PARSED:
        doc = _plain_load(text)
        if doc is _NOT_PLAIN:
            try:
                doc = _yaml().load(text)
            except YAMLError as exc:
                raise ParameterFileError(f'{p}: {_yaml_reason(exc)}') from None
        if len(_PARSED) >= 4:
            _PARSED.clear()
        _PARSED[key] = doc
    return copy.deepcopy(_node_parameters(_PARSED[key], p))


_NOT_PLAIN = object()
_NODE_PROPERTY = re.compile(r'(?:^|[\s\[{,])[!&*%]')
"""A tag, anchor, alias or directive may start here (or a comment's '!': ruamel reads those)."""
_INT = re.compile(r'[-+]?(?:0|[1-9][0-9]*)')
_FLOAT = re.compile(r'[-+]?[0-9]+(?:\.[0-9]*(?:[eE][-+]?[0-9]+)?|[eE][-+]?[0-9]+)')
_VERSION = re.compile(r'[0-9]+(?:\.[0-9]+){2,}')
_WORDY = re.compile(r'[g-hj-mp-su-wyG-HJ-MP-SU-WY]')
"""A letter that no YAML number or timestamp holds: the scalar is a string."""
_SPECIAL = {'.inf': float('inf'), '+.inf': float('inf'), '-.inf': float('-inf'),
            '.nan': float('nan')}
_TRUE, _FALSE, _NULL = {'true', 'True', 'TRUE'}, {'false', 'False', 'FALSE'}, {'null', 'Null',
                                                                               'NULL', '~', ''}


class _Ambiguous(Exception):
    """A document that libyaml with the YAML 1.2 core schema might read otherwise than ruamel."""


def _plain_load(text: str) -> Any:
    """The document parsed by libyaml (PyYAML's C parser, ~15× faster than ruamel's pure one:
    0.006 against 0.09 s for an identified parameter file) when it holds nothing but mappings,
    sequences and plain scalars whose YAML 1.2 type is beyond doubt (strings, booleans, null,
    decimal ints, floats); _NOT_PLAIN otherwise (tags, anchors, directives, duplicate keys,
    octal-looking or other number-like scalars, a parse error), which ruamel then reads and
    judges."""
    if _NODE_PROPERTY.search(text) or '<<' in text:
        return _NOT_PLAIN
    try:
        import yaml  # type: ignore[import-untyped]  # PyYAML: installed with the ROS wheels
        loader_base = yaml.CSafeLoader
    except (ImportError, AttributeError):
        return _NOT_PLAIN
    node_kinds = (yaml.MappingNode, yaml.SequenceNode)

    class Loader(loader_base):  # type: ignore[misc, valid-type]
        def construct_object(self, node: Any, deep: bool = False) -> Any:
            if isinstance(node, node_kinds):
                if isinstance(node, yaml.MappingNode):
                    keys = [k.value for k, _ in node.value]
                    if len(set(keys)) != len(keys):
                        raise _Ambiguous
                return super().construct_object(node, deep)
            if node.style is not None and node.style != '':
                return str(node.value)
            return _core_scalar(node.value)

    try:
        return yaml.load(text, Loader=Loader)
    except (_Ambiguous, yaml.YAMLError, ValueError, TypeError):
        return _NOT_PLAIN


def _core_scalar(value: str) -> Any:
    """A plain scalar by the YAML 1.2 core schema; _Ambiguous unless its type is beyond doubt."""
    if value in _NULL:
        return None
    if value in _TRUE or value in _FALSE:
        return value in _TRUE
    if _INT.fullmatch(value):
        return int(value)
    if _FLOAT.fullmatch(value):
        return float(value)
    if value in _SPECIAL:
        return _SPECIAL[value]
    if _VERSION.fullmatch(value) or _WORDY.search(value):
        return value
    if value[0] in '0123456789+-.=<' or ('_' in value and value.replace('_', '').isdigit()):
        raise _Ambiguous
    return value


def _plain(value: Any) -> Any:
    """Python builtins that YAML writes as ROS reads them: floats stay floats, sequences become
    lists."""
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value)
    if isinstance(value, str):
        return value
    if isinstance(value, (list, tuple, array.array, np.ndarray)):
        return [_plain(v) for v in (value.tolist() if isinstance(value, np.ndarray) else value)]
    raise TypeError(f'cannot write a {type(value).__name__} to a parameter file')


def write_parameter_file(path: str | os.PathLike[str], params: Mapping[str, Any],
                         node: str = WILDCARD_NODE) -> None:
    """Write `params` as the ros__parameters of `node` (atomically: a partial file is never left
    behind)."""
    doc = {node: {'ros__parameters': _plain(params)}}
    target = Path(os.fspath(path))
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f'.{target.name}.', dir=target.parent)
    try:
        with os.fdopen(fd, 'w', encoding='utf-8') as out:
            _yaml().dump(doc, out)
        os.replace(tmp, target)
    except BaseException:
        os.unlink(tmp)
        raise


def flatten(nested: Mapping[str, Any], prefix: str = '') -> dict[str, Any]:
    """Dotted names as rclpy delivers them: {'machine': {'boom': {'length': 4.6}}} ->
    {'machine.boom.length': 4.6}.

    Lists are values, not levels; an empty mapping is kept as a value.
    """
    flat: dict[str, Any] = {}
    for key, value in nested.items():
        name = f'{prefix}{key}'
        if isinstance(value, Mapping) and value:
            for sub, leaf in flatten(value, f'{name}.').items():
                if sub in flat:
                    raise ValueError(f'parameter {sub!r} is given twice')
                flat[sub] = leaf
        else:
            if name in flat:
                raise ValueError(f'parameter {name!r} is given twice')
            flat[name] = value
    return flat


def unflatten(flat: Mapping[str, Any]) -> dict[str, Any]:
    """The nested form of dotted names; a name that is both a value and a level is a ValueError."""
    nested: dict[str, Any] = {}
    for name, value in flat.items():
        parts = str(name).split('.')
        if any(not part for part in parts):
            raise ValueError(f'parameter name {name!r} has an empty component')
        node = nested
        for i, part in enumerate(parts[:-1]):
            child = node.setdefault(part, {})
            if not isinstance(child, dict):
                raise ValueError(f"parameter {name!r} conflicts with {'.'.join(parts[:i + 1])!r}, "
                                 f"which holds a value")
            node = child
        leaf = parts[-1]
        if leaf in node:
            raise ValueError(f'parameter {name!r} is given twice or conflicts with a deeper name')
        node[leaf] = value
    return nested


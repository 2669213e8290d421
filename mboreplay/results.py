"""Result files: typed results that save and load themselves, exactly (evo's `Result`).

A result (ReplayResult, LogEvents, CheckResult) is a dataclass that derives from `SavedResult`.
`save(path)` writes one self-describing `.npz` file (`allow_pickle=False`): an entry
`__header__` holds UTF-8 JSON — the file format, its schema version, the result's kind, the tool
version that wrote it, and the result's fields as a tree whose arrays are references to the
file's other entries (`{"__array__": "a3"}`). `load(path)` rebuilds the dataclasses from their
type hints, so the round trip is exact: arrays keep their dtype, shape and bits; floats are
written with `repr` (shortest exact form; NaN and ±Infinity as JSON's common extension); tuples
stay tuples. Fields typed `Any` hold JSON-shaped data (dicts with string keys, lists, numbers,
strings, None), plus arrays, numpy scalars and tuples, which are tagged.

A result records where it came from in its `provenance` (Provenance: tool version, command,
input path and content hash, the effective configuration and the command's options).

Compatibility: a file of a schema this tool reads (`READABLE_SCHEMAS`) is read, a field it lacks
takes its default; a file of another schema, another kind or no result at all is a
ResultFileError naming the file, what it holds and what this tool expects.
"""

from __future__ import annotations

import dataclasses
import io
import json
import types
import typing
import zipfile
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar, Literal, TypeVar, Union, get_args, get_origin

import numpy as np

from mboreplay import __version__
from mboreplay.atomic import write_atomically
from mboreplay.errors import MboreplayError

if typing.TYPE_CHECKING:
    from mboreplay.log import JointLog

FORMAT = "mboreplay-result"
#: The schema this tool writes; bump it when a result's fields change incompatibly.
SCHEMA = 1
#: Schemas this tool reads (a missing field with a default is filled in).
READABLE_SCHEMAS = frozenset({1})
HEADER = "__header__"
#: Where `load_result` finds the class of each kind (imported when first needed).
KIND_MODULES = {"replay": "mboreplay.replay", "events": "mboreplay.events",
                "check": "mboreplay.check"}

_ARRAY, _TUPLE, _DICT = "__array__", "__tuple__", "__dict__"
_MARKERS = (_ARRAY, _TUPLE, _DICT)

R = TypeVar("R", bound="SavedResult")


class ResultFileError(MboreplayError):
    """A result file cannot be read: not one, damaged, another kind or an unreadable schema."""


@dataclass
class Provenance:
    """Where a result came from: the tool, the input log, the configuration.

    `config` is the effective configuration (section → key → value, defaults and file);
    `options` what the command resolved from its flags over it.
    """

    version: str
    command: str
    input_path: str | None
    input_hash: str | None  # the log's content hash (LogMeta.content_hash)
    config: dict[str, Any] = field(default_factory=dict)
    options: dict[str, Any] = field(default_factory=dict)
    tool: str = "mboreplay"


def provenance_of(log: JointLog, command: str, config: Mapping[str, Any],
                  options: Mapping[str, Any]) -> Provenance:
    """The provenance of a result computed by `command` on `log` (JSON copies of the inputs)."""
    sections = {k: v for k, v in config.items() if isinstance(v, dict)}
    return Provenance(__version__, command, log.meta.path, log.meta.content_hash or None,
                      json.loads(json.dumps(sections, default=str)),
                      json.loads(json.dumps(dict(options), default=str)))


_REGISTRY: dict[str, type[SavedResult]] = {}


class SavedResult:
    """A dataclass result that saves itself to one `.npz` file and loads back exactly."""

    KIND: ClassVar[str] = ""
    provenance: Provenance | None  # each result declares it as its last field (default None)

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if cls.KIND:
            _REGISTRY[cls.KIND] = cls

    def save(self, path: str | Path) -> Path:
        """Write the result to `path` (atomically); returns the path."""
        arrays: dict[str, np.ndarray] = {}
        tree = _encode(self, type(self), arrays)
        header = {"format": FORMAT, "schema": SCHEMA, "kind": self.KIND,
                  "version": __version__, "data": tree}
        text = json.dumps(header, allow_nan=True, separators=(",", ":"))
        entries = {HEADER: np.frombuffer(text.encode("utf-8"), dtype=np.uint8), **arrays}

        def write(tmp: Path) -> None:
            with tmp.open("wb") as fh:
                np.savez_compressed(fh, allow_pickle=False, **entries)

        return write_atomically(path, write)

    @classmethod
    def load(cls: type[R], path: str | Path) -> R:
        """Read a result of this kind from `path` (see the module docstring)."""
        kind, data, arrays = _read(Path(path))
        if kind != cls.KIND:
            raise ResultFileError(f"{path}: a {kind!r} result; expected a {cls.KIND!r} result "
                                  f"(mboreplay {cls.KIND} --save writes those)")
        return _decode_result(cls, data, arrays, Path(path))


def load_result(path: str | Path) -> SavedResult:
    """Read a result file of any kind (replay, events, check)."""
    import importlib

    kind, data, arrays = _read(Path(path))
    if kind not in _REGISTRY and kind in KIND_MODULES:
        importlib.import_module(KIND_MODULES[kind])
    if kind not in _REGISTRY:
        raise ResultFileError(f"{path}: a result of unknown kind {kind!r}; this mboreplay "
                              f"{__version__} reads {', '.join(sorted(KIND_MODULES))}")
    return _decode_result(_REGISTRY[kind], data, arrays, Path(path))


def _decode_result(cls: type[R], data: Any, arrays: Mapping[str, np.ndarray], path: Path) -> R:
    try:
        out = _decode(data, cls, arrays)
    except (TypeError, ValueError, KeyError) as err:
        raise ResultFileError(f"{path}: not a readable {cls.KIND!r} result ({err})") from None
    return typing.cast("R", out)


def _read(path: Path) -> tuple[str, Any, dict[str, np.ndarray]]:
    """The kind, the field tree and the arrays of a result file; ResultFileError if unusable."""
    try:
        raw = path.read_bytes()
    except OSError as err:
        raise ResultFileError(f"{path}: cannot read the result file ({err.strerror})") from None
    try:
        with np.load(io.BytesIO(raw), allow_pickle=False) as npz:
            if not hasattr(npz, "files") or HEADER not in npz.files:
                raise ResultFileError(f"{path}: not an mboreplay result file (no {HEADER} entry)")
            header = json.loads(npz[HEADER].tobytes().decode("utf-8"))
            arrays = {k: npz[k] for k in npz.files if k != HEADER}
    except ResultFileError:
        raise
    except (OSError, ValueError, EOFError, zipfile.BadZipFile, UnicodeDecodeError) as err:
        raise ResultFileError(f"{path}: not an mboreplay result file ({err})") from None
    if not isinstance(header, dict) or header.get("format") != FORMAT:
        raise ResultFileError(f"{path}: not an mboreplay result file (its header has no "
                              f"format {FORMAT!r})")
    schema, version = header.get("schema"), header.get("version", "?")
    if schema not in READABLE_SCHEMAS:
        readable = ", ".join(str(s) for s in sorted(READABLE_SCHEMAS))
        raise ResultFileError(f"{path}: result schema {schema} (written by mboreplay {version});"
                              f" this mboreplay {__version__} reads schema {readable}: "
                              "compute the result again")
    return str(header.get("kind")), header.get("data"), arrays


# ------------------------------------------------------------------------------ the codec
def _hints(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _members(hint: Any) -> tuple[Any, ...]:
    return tuple(a for a in get_args(hint) if a is not type(None))


def _is_union(hint: Any) -> bool:
    return get_origin(hint) in (Union, types.UnionType)


def _fits(value: Any, hint: Any) -> bool:
    """Whether `value` is of type `hint` (enough to pick a union's member)."""
    if hint is Any:
        return True
    origin = get_origin(hint) or hint
    if origin is Literal:
        return value in get_args(hint)
    if hint is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    if hint is int:
        return isinstance(value, (int, np.integer)) and not isinstance(value, bool)
    if hint is bool:
        return isinstance(value, (bool, np.bool_))
    if origin in (Sequence, list):
        return isinstance(value, list)
    if origin is Mapping:
        return isinstance(value, Mapping)
    return isinstance(value, origin)


def _array_node(value: np.ndarray | np.generic, arrays: dict[str, np.ndarray]) -> dict[str, Any]:
    key = f"a{len(arrays)}"
    arr = np.asarray(value)
    if arr.dtype.hasobject:
        raise TypeError("object arrays cannot be saved without pickle")
    arrays[key] = arr
    return {_ARRAY: key, "scalar": True} if isinstance(value, np.generic) else {_ARRAY: key}


def _encode(value: Any, hint: Any, arrays: dict[str, np.ndarray]) -> Any:
    """The JSON node of `value`, typed `hint`; arrays go to `arrays`."""
    if value is None:
        return None
    if hint is Any or hint is object:
        return _encode_any(value, arrays)
    if _is_union(hint):
        for member in _members(hint):
            if _fits(value, member):
                return _encode(value, member, arrays)
        raise TypeError(f"{type(value).__name__} is not a {hint}")
    origin, args = get_origin(hint), get_args(hint)
    if hint is np.ndarray or origin is np.ndarray:
        return _array_node(value, arrays)
    if isinstance(hint, type) and dataclasses.is_dataclass(hint):
        hints = _hints(hint)
        return {f.name: _encode(getattr(value, f.name), hints[f.name], arrays)
                for f in dataclasses.fields(hint)}
    if origin is tuple:
        items = args[:1] * len(value) if len(args) == 2 and args[1] is Ellipsis else args
        return [_encode(v, h, arrays) for v, h in zip(value, items, strict=True)]
    if origin in (list, Sequence):
        return [_encode(v, args[0] if args else Any, arrays) for v in value]
    if origin in (dict, Mapping):
        if not all(isinstance(k, str) for k in value):
            raise TypeError("only string keys can be saved")
        return {k: _encode(v, args[1] if args else Any, arrays) for k, v in value.items()}
    if hint is float:
        return float(value)
    if hint is int:
        return int(value)
    if hint is bool:
        return bool(value)
    if hint is str or origin is Literal:
        return value
    raise TypeError(f"cannot save a field of type {hint}")


def _encode_any(value: Any, arrays: dict[str, np.ndarray]) -> Any:
    if isinstance(value, (np.ndarray, np.generic)):  # before float: np.float64 is one
        return _array_node(value, arrays)
    if value is None or isinstance(value, (bool, int, float, str)):
        return value
    if isinstance(value, tuple):
        return {_TUPLE: [_encode_any(v, arrays) for v in value]}
    if isinstance(value, list):
        return [_encode_any(v, arrays) for v in value]
    if isinstance(value, dict):
        if not all(isinstance(k, str) for k in value):
            raise TypeError("only string keys can be saved")
        out = {k: _encode_any(v, arrays) for k, v in value.items()}
        return {_DICT: out} if any(m in value for m in _MARKERS) else out
    raise TypeError(f"cannot save a {type(value).__name__} in an untyped field")


def _decode(node: Any, hint: Any, arrays: Mapping[str, np.ndarray]) -> Any:
    """The value typed `hint` that `_encode` turned into `node`."""
    if node is None:
        return None
    if hint is Any or hint is object:
        return _decode_any(node, arrays)
    if _is_union(hint):
        return _decode(node, _pick_member(node, _members(hint)), arrays)
    origin, args = get_origin(hint), get_args(hint)
    if hint is np.ndarray or origin is np.ndarray:
        return _array(node, arrays)
    if isinstance(hint, type) and dataclasses.is_dataclass(hint):
        return _decode_dataclass(node, hint, arrays)
    if origin is tuple:
        items = args[:1] * len(node) if len(args) == 2 and args[1] is Ellipsis else args
        return tuple(_decode(v, h, arrays) for v, h in zip(_list(node), items, strict=True))
    if origin in (list, Sequence):
        return [_decode(v, args[0] if args else Any, arrays) for v in _list(node)]
    if origin in (dict, Mapping):
        if not isinstance(node, dict):
            raise TypeError(f"expected a mapping, found {type(node).__name__}")
        return {k: _decode(v, args[1] if args else Any, arrays) for k, v in node.items()}
    if hint is float:
        if not _fits(node, float):
            raise TypeError(f"expected a number, found {node!r}")
        return float(node)
    if hint in (int, str, bool):
        if not isinstance(node, hint) or (hint is int and isinstance(node, bool)):
            raise TypeError(f"expected {hint.__name__}, found {node!r}")
        return node
    if origin is Literal:
        return node
    raise TypeError(f"cannot load a field of type {hint}")


def _decode_dataclass(node: Any, cls: type, arrays: Mapping[str, np.ndarray]) -> Any:
    if not isinstance(node, dict):
        raise TypeError(f"{cls.__name__}: expected a mapping, found {type(node).__name__}")
    hints = _hints(cls)
    known = {f.name: f for f in dataclasses.fields(cls)}
    unknown = sorted(set(node) - set(known))
    if unknown:
        raise KeyError(f"{cls.__name__} has no fields {unknown}")
    kwargs = {}
    for name, f in known.items():
        if name in node:
            kwargs[name] = _decode(node[name], hints[name], arrays)
        elif f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING:
            raise KeyError(f"{cls.__name__}.{name} is missing")
    return cls(**kwargs)


def _pick_member(node: Any, members: tuple[Any, ...]) -> Any:
    """The union member a JSON node was written from (by its shape)."""
    def shape(hint: Any) -> Callable[[Any], bool]:
        origin = get_origin(hint) or hint
        if hint is Any:
            return lambda _n: True
        if hint is np.ndarray or origin is np.ndarray:
            return lambda n: isinstance(n, dict) and _ARRAY in n
        if (isinstance(hint, type) and dataclasses.is_dataclass(hint)) or origin in (dict,
                                                                                   Mapping):
            return lambda n: isinstance(n, dict) and _ARRAY not in n
        if origin in (list, tuple, Sequence):
            return lambda n: isinstance(n, list)
        if origin is Literal:
            return lambda n: n in get_args(hint)
        if hint is float:
            return lambda n: _fits(n, float)
        return lambda n: isinstance(n, origin) and not (origin is int and isinstance(n, bool))

    # exact scalar types first (an int node is an int member's before a float member's)
    ordered = sorted(members, key=lambda h: h is float or h is Any)
    for member in ordered:
        if shape(member)(node):
            return member
    raise TypeError(f"{node!r} fits none of {members}")


def _list(node: Any) -> list[Any]:
    if not isinstance(node, list):
        raise TypeError(f"expected a list, found {type(node).__name__}")
    return node


def _array(node: Any, arrays: Mapping[str, np.ndarray]) -> Any:
    if not isinstance(node, dict) or node.get(_ARRAY) not in arrays:
        raise KeyError(f"array {node!r} is not in the file")
    arr = arrays[node[_ARRAY]]
    return arr[()] if node.get("scalar") else arr


def _decode_any(node: Any, arrays: Mapping[str, np.ndarray]) -> Any:
    if isinstance(node, list):
        return [_decode_any(v, arrays) for v in node]
    if isinstance(node, dict):
        if _ARRAY in node:
            return _array(node, arrays)
        if _TUPLE in node:
            return tuple(_decode_any(v, arrays) for v in node[_TUPLE])
        inner = node.get(_DICT, node) if set(node) == {_DICT} else node
        return {k: _decode_any(v, arrays) for k, v in inner.items()}
    return node

"""The byte layout of one serialized ROS message: where every leaf field sits.

Shared by reading (the column-wise batch decoder in `mboreplay.ingest.columnar`) and writing
(`mboreplay.record.Template`), which are inverses of each other over the same layout. Both ROS 1
serialization and little-endian CDR are handled.
"""

from __future__ import annotations

import re
import struct
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from rosbags.interfaces import Nodetype

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

BASE_TYPES: dict[str, tuple[str, int]] = {
    "bool": ("?", 1),
    "byte": ("u1", 1),
    "char": ("u1", 1),
    "int8": ("i1", 1),
    "uint8": ("u1", 1),
    "int16": ("<i2", 2),
    "uint16": ("<u2", 2),
    "int32": ("<i4", 4),
    "uint32": ("<u4", 4),
    "int64": ("<i8", 8),
    "uint64": ("<u8", 8),
    "float32": ("<f4", 4),
    "float64": ("<f8", 8),
}
STRING_TYPES = frozenset({"string", "wstring"})
_U32 = struct.Struct("<I")


@dataclass(slots=True)
class Leaf:
    """One leaf field: where it starts, its numpy dtype (or "str"), and how many."""

    offset: int
    dtype: str  # numpy dtype, or "str"
    count: int | None  # None for a scalar; element count for arrays; byte count for strings


class LayoutError(Exception):
    """The template does not parse against its type definition."""


class Layout:
    """Byte offsets of every leaf field of one serialized message."""

    def __init__(self, store: Typestore, msgtype: str, raw: bytes | memoryview, cdr: bool) -> None:
        self.store = store
        self.buf = memoryview(raw)
        self.cdr = cdr
        self.leaves: dict[str, Leaf] = {}
        self.prefixes: list[int] = []
        start = 4 if cdr else 0
        try:
            self.end = self._struct(msgtype, start, "")
        except (struct.error, IndexError, KeyError) as err:
            raise LayoutError(str(err)) from None

    def _align(self, pos: int, size: int) -> int:
        if not self.cdr or size == 1:
            return pos
        size = min(size, 8)
        return 4 + (pos - 4 + size - 1) // size * size

    def _count(self, pos: int) -> tuple[int, int]:
        pos = self._align(pos, 4)
        (n,) = _U32.unpack_from(self.buf, pos)
        if n > len(self.buf) - pos - 4:  # every element takes at least one byte
            raise LayoutError(f"count {n} at byte {pos} exceeds the message")
        self.prefixes.append(pos)
        return n, pos + 4

    def _struct(self, msgtype: str, pos: int, path: str) -> int:
        for name, desc in self.store.fielddefs[msgtype][1]:
            pos = self._field(desc, pos, path + name)
        return pos

    def _field(self, desc: Any, pos: int, path: str) -> int:
        nodetype, rest = desc
        if nodetype == Nodetype.BASE:
            return self._base(rest[0], pos, path)
        if nodetype == Nodetype.NAME:
            return self._struct(rest, pos, path + ".")
        if nodetype == Nodetype.ARRAY:
            return self._elements(rest[0], rest[1], pos, path)
        if nodetype == Nodetype.SEQUENCE:
            n, pos = self._count(pos)
            return self._elements(rest[0], n, pos, path)
        raise LayoutError(f"unknown node type {nodetype}")

    def _elements(self, sub: Any, n: int, pos: int, path: str) -> int:
        nodetype, rest = sub
        if nodetype == Nodetype.BASE and rest[0] not in STRING_TYPES:
            dtype, size = BASE_TYPES[rest[0]]
            if n:
                pos = self._align(pos, size)
            self.leaves[path] = Leaf(pos, dtype, n)
            return pos + n * size
        for i in range(n):
            pos = self._field(sub, pos, f"{path}.{i}")
        return pos

    def _base(self, name: str, pos: int, path: str) -> int:
        if name in STRING_TYPES:
            n, pos = self._count(pos)
            chars = n - 1 if self.cdr and n else n  # CDR counts the terminating NUL
            self.leaves[path] = Leaf(pos, "str", chars)
            return pos + n
        dtype, size = BASE_TYPES[name]
        pos = self._align(pos, size)
        self.leaves[path] = Leaf(pos, dtype, None)
        return pos + size


def _pattern_regex(pattern: str) -> re.Pattern[str]:
    parts = [r"([^.]+)" if p == "*" else re.escape(p) for p in pattern.split(".")]
    return re.compile(r"\.".join(parts) + r"$")


def match_leaves(leaves: dict[str, Leaf], pattern: str) -> list[Leaf]:
    """The leaves matching `pattern`, in element order."""
    head, _, last = pattern.rpartition(".")
    array = leaves.get(head) if head else None
    if array is not None and array.count is not None and array.dtype != "str":
        if last == "*":  # every element of a numeric array
            return [array]
        if last.isdigit():  # one element of a numeric array
            k = int(last)
            size = np.dtype(array.dtype).itemsize
            return [Leaf(array.offset + k * size, array.dtype, None)] if k < array.count else []
    if "*" not in pattern:
        leaf = leaves.get(pattern)
        return [leaf] if leaf is not None else []
    rx = _pattern_regex(pattern)
    found = []
    for path, leaf in leaves.items():
        m = rx.match(path)
        if m:
            found.append((tuple(int(g) if g.isdigit() else -1 for g in m.groups()), leaf))
    found.sort(key=lambda x: x[0])  # stable: named fields keep their definition order
    return [leaf for _, leaf in found]

"""Column-wise decoding of serialized ROS messages, many messages at a time.

Decoding message objects one by one is the slow part of reading a bag. Messages of one topic
almost always share one byte layout: the same string lengths and array sizes. This module
walks the layout of one message (a template) from its type definition, then checks, for a whole
batch at once, that every length prefix in the other messages equals the template's. Where it
does, each requested field is a strided view over the batch and is copied out with numpy in one
operation. Messages whose layout differs are decoded by rosbags, so the result is always exact.
Both ROS 1 serialization and little-endian CDR are handled.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from rosbags.interfaces import Nodetype

from mboreplay.errors import LogFormatError, MessageTypeError
from mboreplay.ingest.bagindex import windows
from mboreplay.msglayout import BASE_TYPES, Layout, LayoutError, Leaf, match_leaves

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore


@dataclass(frozen=True, slots=True)
class FieldSpec:
    """One requested column, by dotted path; `*` matches any one element index or field name.

    `kind` is "num" for numbers (the matched leaves are concatenated per message) or "str" for
    strings (a tuple of the matched strings per message).
    """

    key: str
    pattern: str
    kind: str = "num"


def _is_scalar(store: Typestore, msgtype: str, pattern: str) -> bool:
    """Whether `pattern` names one base-type value (not an array, no wildcard)."""
    if "*" in pattern:
        return False
    desc: Any = (Nodetype.NAME, msgtype)
    for part in pattern.split("."):
        nodetype, rest = desc
        if part.isdigit() and nodetype in (Nodetype.ARRAY, Nodetype.SEQUENCE):
            desc = rest[0]
            continue
        if nodetype != Nodetype.NAME:
            return False
        fields = dict(store.fielddefs.get(rest, ([], []))[1])
        if part not in fields:
            return False
        desc = fields[part]
    return desc[0] == Nodetype.BASE


def _spec_dtype(store: Typestore, msgtype: str, pattern: str) -> np.dtype:
    """The numpy dtype of the leaves a pattern names, from the type definition."""
    desc: Any = (Nodetype.NAME, msgtype)
    for part in pattern.split("."):
        nodetype, rest = desc
        if nodetype in (Nodetype.ARRAY, Nodetype.SEQUENCE):
            desc = rest[0]
            if part in ("*",) or part.isdigit():
                continue
            nodetype, rest = desc
        if nodetype != Nodetype.NAME:
            break
        fields = store.fielddefs.get(rest, ([], []))[1]
        if not fields:
            break
        desc = fields[0][1] if part == "*" else dict(fields).get(part, desc)
    while desc[0] in (Nodetype.ARRAY, Nodetype.SEQUENCE):
        desc = desc[1][0]
    if desc[0] == Nodetype.BASE and desc[1][0] in BASE_TYPES:
        return np.dtype(BASE_TYPES[desc[1][0]][0]).newbyteorder("=")
    return np.dtype(np.float64)


def _resolve(obj: Any, parts: list[str]) -> list[Any]:
    """Values at a dotted path in a decoded message, `*` expanding over sequences."""
    if not parts:
        return [obj]
    head, rest = parts[0], parts[1:]
    if head == "*":
        if isinstance(obj, (list, tuple, np.ndarray)):
            items = list(obj)
        else:
            items = [getattr(obj, f) for f in obj.__dataclass_fields__ if not f.startswith("__")]
        return [v for item in items for v in _resolve(item, rest)]
    if head.isdigit():
        return _resolve(obj[int(head)], rest) if int(head) < len(obj) else []
    return _resolve(getattr(obj, head), rest)


def _rows(rows: np.ndarray) -> np.ndarray | slice:
    """`rows` as a slice where they are consecutive (a copy, not a scatter), else as they are."""
    n = len(rows)
    if n and int(rows[-1]) - int(rows[0]) == n - 1 and (n == 1 or bool(
            (np.diff(rows) == 1).all())):
        return slice(int(rows[0]), int(rows[0]) + n)
    return rows


def _string_span(leaf: Leaf) -> tuple[int, int]:
    """Where a string leaf's bytes start and end in its message (its count is a byte count)."""
    return leaf.offset, leaf.offset + (leaf.count or 0)


@dataclass
class TopicData:
    """Decoded columns of one topic, in message order.

    `fields[key]` is (M,) for a scalar or (M, width) otherwise; rows narrower than the widest are
    padded (NaN, False or 0). `strings[key]` is (distinct tuples, per-message index into them).
    """

    log_ns: np.ndarray
    fields: dict[str, np.ndarray]
    strings: dict[str, tuple[list[tuple[str, ...]], np.ndarray]]
    fallback_messages: int = 0

    def __len__(self) -> int:
        return len(self.log_ns)


@dataclass
class _Piece:
    rows: np.ndarray
    values: np.ndarray


@dataclass
class _Plan:
    """One message layout's reading plan, kept per message length on the fast path.

    The matched leaves, the bytes that must equal the template's (length prefixes, requested
    strings) and the bytes of every spec whose leaves share a dtype, taken in one gather.
    """

    matched: dict[str, list[Leaf]]
    idx: np.ndarray
    tmpl: np.ndarray
    #: the checked bytes as 4-byte words of the message: word index, byte mask, template
    words: np.ndarray = field(default_factory=lambda: np.zeros(0, np.intp))
    word_mask: np.ndarray = field(default_factory=lambda: np.zeros(0, "<u4"))
    word_tmpl: np.ndarray = field(default_factory=lambda: np.zeros(0, "<u4"))
    tail: np.ndarray = field(default_factory=lambda: np.zeros(0, np.intp))  # past the words
    tail_tmpl: np.ndarray = field(default_factory=lambda: np.zeros(0, np.uint8))
    #: the bytes of every spec whose leaves share one dtype, in one gather (`fused`): per such
    #: spec, its (start, stop) in the gathered row, its leaves' dtype and its value count
    fused: np.ndarray = field(default_factory=lambda: np.zeros(0, np.intp))
    fused_specs: dict[str, tuple[int, int, np.dtype, int]] = field(default_factory=dict)

    @classmethod
    def build(cls, matched: dict[str, list[Leaf]], idx: np.ndarray, head: np.ndarray) -> _Plan:
        """The plan, with its checked bytes also grouped into words (`agrees`)."""
        whole = len(head) // 4 * 4
        inside, tail = idx[idx < whole], idx[idx >= whole]
        words = np.unique(inside // 4)
        mask = np.zeros((len(words), 4), np.uint8)
        mask[np.searchsorted(words, inside // 4), inside % 4] = 0xFF
        word_mask = mask.view("<u4").reshape(-1)
        word_tmpl = head[:whole].view("<u4")[words] & word_mask
        return cls(matched, idx, head[idx].copy(), words, word_mask, word_tmpl, tail,
                   head[tail].copy())

    def agrees(self, arr: np.ndarray) -> np.ndarray:
        """Per message (a row of `arr`: a whole message), whether its checked bytes match.

        Compared a 4-byte word at a time: a quarter of the byte-wise gathers.
        """
        length = arr.shape[1]
        good = np.ones(len(arr), dtype=bool)
        if len(self.words) > WIDE_CHECK:  # a C-ordered gather, masked in place
            w = np.take(arr[:, : length // 4 * 4].view("<u4"), self.words, axis=1)
            w &= self.word_mask
            good &= (w == self.word_tmpl).all(axis=1)
        elif len(self.words):
            w = arr[:, : length // 4 * 4].view("<u4")[:, self.words]
            good &= ((w & self.word_mask) == self.word_tmpl).all(axis=1)
        if len(self.tail):
            good &= (arr[:, self.tail] == self.tail_tmpl).all(axis=1)
        return good


#: checked words past which `_Plan.agrees` gathers them in row order (measured: faster for a
#: 14 kB RobotPlan's 496 words, slower for a few dozen)
WIDE_CHECK = 128

#: bytes of messages copied and read at a time on the fast path: a block stays in the CPU's
#: cache between its copy, its check and its columns (a 16 MB run of 14 kB plans does not)
BLOCK_BYTES = 1 << 20


@dataclass
class TopicDecoder:
    """Accumulates one topic's raw messages and decodes them in bounded batches.

    A batch is decoded when it holds `batch` messages or `batch_bytes` bytes, so memory stays
    bounded by the decoded columns, never by the raw messages of a long log.
    """

    store: Typestore
    msgtype: str
    cdr: bool
    specs: tuple[FieldSpec, ...]
    topic: str = ""
    batch: int = 8192
    batch_bytes: int = 16 * 1024 * 1024
    _raws: list[bytes] = field(default_factory=list)
    _queued_bytes: int = 0
    _times: list[int] = field(default_factory=list)
    _done: int = 0
    _pieces: dict[str, list[_Piece]] = field(default_factory=dict)
    _str_values: dict[str, dict[tuple[str, ...], int]] = field(default_factory=dict)
    _log_ns: list[np.ndarray] = field(default_factory=list)
    _fallback: int = 0
    _scalar: dict[str, bool] = field(default_factory=dict)
    _dtype: dict[str, np.dtype] = field(default_factory=dict)
    #: the topic's message count when known up front (an index): columns are then allocated
    #: once and filled in place, row by row where `add_block` puts them, never concatenated
    expected: int | None = None
    _out: dict[str, np.ndarray] = field(default_factory=dict)
    _plans: dict[int, _Plan] = field(default_factory=dict)  # by message length (fast path)

    def __post_init__(self) -> None:
        if self.msgtype not in self.store.fielddefs:
            raise MessageTypeError(
                f"{self.topic}: no definition for message type {self.msgtype}"
                " (embedded, standard or --msg-dir)"
            )
        for spec in self.specs:
            self._pieces[spec.key] = []
            self._str_values[spec.key] = {}
            self._scalar[spec.key] = _is_scalar(self.store, self.msgtype, spec.pattern)
            self._dtype[spec.key] = _spec_dtype(self.store, self.msgtype, spec.pattern)

    def add(self, log_ns: int, raw: bytes) -> None:
        """Queue one message; decode the queue when it is full."""
        self._raws.append(raw)
        self._times.append(log_ns)
        self._queued_bytes += len(raw)
        if len(self._raws) >= self.batch or self._queued_bytes >= self.batch_bytes:
            self._flush()

    def add_block(self, buf: np.ndarray, starts: np.ndarray, lengths: np.ndarray,
                  rows: np.ndarray) -> None:
        """Decode messages that sit in `buf` (bytes `starts`..+`lengths`) into rows `rows`.

        For a decoder with `expected` rows: the fast path's entry, a run of chunks at a time,
        with no copy of a message kept after this returns.
        """
        if self.expected is None:
            raise ValueError("add_block needs a decoder with an expected row count")
        if not len(lengths):
            return
        one = int(lengths[0])
        distinct = [one] if lengths.min() == lengths.max() == one else np.unique(lengths)
        slow: list[int] = []
        for length in distinct:
            local = (np.arange(len(starts)) if len(distinct) == 1
                     else np.flatnonzero(lengths == length))
            slow.extend(self._gathered(buf, starts, local, int(length), rows))
        if slow:
            view = memoryview(buf)  # type: ignore[arg-type]  # numpy arrays are buffers
            raws = [view[a : a + n] for a, n in zip(starts.tolist(), lengths.tolist(),
                                                    strict=True)]
            self._slow(raws, np.asarray(sorted(slow)), 0, where=rows)
        self._done += len(starts)

    def _gathered(self, buf: np.ndarray, starts: np.ndarray, local: np.ndarray, length: int,
                  where: np.ndarray, retry: bool = True) -> list[int]:
        """`_fast` for messages in `buf`; returns those that need rosbags.

        Messages `local` (all `length` bytes) go into rows `where[local]`. The length's plan is
        kept for the next block; messages it does not fit are tried once on their own plan.
        """
        plan = self._plans.get(length)
        cached = plan is not None
        if plan is None:
            first = int(starts[local[0]])
            plan = self._plan(buf[first : first + length].tobytes(), length)
            if plan is None:
                return list(local)
            self._plans[length] = plan
        check = bool(len(plan.idx)) and (len(local) > 1 or cached)
        rows_of = windows(buf, length)
        bad: list[int] = []
        step = max(1, BLOCK_BYTES // length)
        for at in range(0, len(local), step):  # a block stays in cache while it is read
            part = local[at : at + step]
            arr = rows_of[starts[part]]  # one copy per message, no join
            if check:
                good = plan.agrees(arr)
                if not good.all():
                    bad.extend(part[~good].tolist())
                    arr, part = arr[good], part[good]
            if len(part):
                self._columns(arr, plan, where[part])
        if bad and cached and retry:
            del self._plans[length]
            return self._gathered(buf, starts, np.asarray(bad), length, where, retry=False)
        return bad

    def finish_block(self, log_ns: np.ndarray) -> TopicData:
        """The columns `add_block` filled, with the rows' log times (ns)."""
        n = len(log_ns)
        fields: dict[str, np.ndarray] = {}
        strings = {}
        for spec in self.specs:
            if spec.kind == "str":
                codes = self._out.get(spec.key, np.zeros(n, dtype=np.int64))
                strings[spec.key] = (list(self._str_values[spec.key]), codes)
            else:
                fields[spec.key] = self._out.get(
                    spec.key, np.zeros((n, 0), dtype=self._dtype[spec.key]))
        self._out = {}
        return TopicData(log_ns, fields, strings, self._fallback)

    def _put(self, key: str, grows: np.ndarray | slice, values: np.ndarray,
             kind: str = "num") -> None:
        """Rows `grows` of column `key`: a piece to assemble later, or in place (`expected`).

        A slice of rows only in place.
        """
        if self.expected is None:
            assert not isinstance(grows, slice)
            self._pieces[key].append(_Piece(grows, values))
            return
        if kind == "str":
            out = self._out.get(key)
            if out is None:
                out = self._out[key] = np.zeros(self.expected, dtype=np.int64)
            out[grows] = values
            return
        if self._scalar[key]:
            self._column_out(key, 1)[grows] = values
            return
        width = values.shape[1]
        out = self._column_out(key, width)
        out[grows, :width] = values
        self._pad(out, grows, width)

    def _column_out(self, key: str, width: int) -> np.ndarray:
        """Column `key`, allocated (or widened) to hold `width` values per row (`expected`).

        Allocated zeroed, which the kernel does lazily: the pages are touched as the rows are
        written, by whichever thread writes them, instead of all at once here. Every row is
        written once; a row narrower than the column gets its padding then (`_pad`).
        """
        assert self.expected is not None
        n = self.expected
        dtype = self._dtype[key]
        out = self._out.get(key)
        if self._scalar[key]:
            if out is None:
                out = self._out[key] = np.zeros(n, dtype=dtype)
            return out
        if out is None or width > out.shape[1]:
            wider = np.zeros((n, width), dtype=dtype)
            if out is not None:  # rows written so far were narrower: padded
                wider[:, : out.shape[1]] = out
                if dtype.kind == "f":
                    wider[:, out.shape[1] :] = np.nan
            out = self._out[key] = wider
        return out

    @staticmethod
    def _pad(out: np.ndarray, grows: np.ndarray | slice, width: int) -> None:
        """The padding of rows `grows`, written `width` values wide (NaN past them)."""
        if out.ndim == 2 and width < out.shape[1] and out.dtype.kind == "f":
            out[grows, width:] = np.nan

    def finish(self) -> TopicData:
        """Decode what is queued and assemble the columns."""
        self._flush()
        fields = {}
        strings = {}
        n = self._done
        for spec in self.specs:
            if spec.kind == "str":
                pieces = self._pieces[spec.key]
                codes = np.zeros(n, dtype=np.int64)
                for p in pieces:
                    codes[p.rows] = p.values
                strings[spec.key] = (list(self._str_values[spec.key]), codes)
            else:
                fields[spec.key] = self._assemble(spec.key, n)
        log_ns = np.concatenate(self._log_ns) if self._log_ns else np.zeros(0, np.int64)
        return TopicData(log_ns, fields, strings, self._fallback)

    def _assemble(self, key: str, n: int) -> np.ndarray:
        pieces = self._pieces[key]
        dtype = self._dtype[key]
        if not pieces:
            return np.zeros((n, 0), dtype=dtype)
        if len(pieces) == 1 and len(pieces[0].rows) == n:
            return pieces[0].values
        scalar = self._scalar[key]
        width = 0 if scalar else max(p.values.shape[1] for p in pieces)
        fill: Any = np.nan if dtype.kind == "f" else 0
        out = np.full((n,) if scalar else (n, width), fill, dtype=dtype)
        for p in pieces:
            if scalar:
                out[p.rows] = p.values
            else:
                out[p.rows, : p.values.shape[1]] = p.values
        return out

    def _flush(self) -> None:
        if not self._raws:
            return
        raws, times = self._raws, self._times
        self._raws, self._times, self._queued_bytes = [], [], 0
        base = self._done
        m = len(raws)
        self._log_ns.append(np.asarray(times, dtype=np.int64))
        lengths = np.fromiter((len(r) for r in raws), dtype=np.int64, count=m)
        distinct = np.unique(lengths)
        slow: list[int] = []
        for length in distinct:
            rows = np.arange(m) if len(distinct) == 1 else np.flatnonzero(lengths == length)
            slow.extend(self._fast(raws, rows, int(length), base))
        if slow:
            self._slow(raws, np.asarray(sorted(slow)), base)
        self._done = base + m

    def _plan(self, template: Any, length: int) -> _Plan | None:
        """How to read messages laid out as `template` (None: its layout does not parse)."""
        try:
            layout = Layout(self.store, self.msgtype, template, self.cdr)
        except LayoutError:
            return None
        if layout.end != length or (self.cdr and template[1] != 1):
            return None
        matched = {spec.key: match_leaves(layout.leaves, spec.pattern) for spec in self.specs}
        check = [np.arange(p, p + 4) for p in layout.prefixes]
        if self.cdr:
            check.append(np.arange(0, 4))
        for spec in self.specs:
            if spec.kind == "str":
                check.extend(np.arange(*_string_span(lf)) for lf in matched[spec.key])
        idx = np.concatenate(check) if check else np.zeros(0, np.intp)
        head = np.frombuffer(template, dtype=np.uint8)
        plan = _Plan.build(matched, idx, head)
        self._fuse(plan)
        return plan

    def _fuse(self, plan: _Plan) -> None:
        """Which specs' values one gather takes, and from where (`_Plan.fused`).

        A number spec qualifies when its leaves share one dtype (a scalar: its one leaf); its
        values are then its leaves' bytes, viewed as that dtype.
        """
        parts: list[np.ndarray] = []
        at = 0
        for spec in self.specs:
            leaves = plan.matched[spec.key]
            if spec.kind == "str" or not leaves or len({lf.dtype for lf in leaves}) != 1:
                continue
            if self._scalar[spec.key] and (len(leaves) != 1 or leaves[0].count is not None):
                continue
            dtype = np.dtype(leaves[0].dtype)
            count = sum(1 if lf.count is None else lf.count for lf in leaves)
            parts.extend(lf.offset + np.arange(dtype.itemsize * (1 if lf.count is None
                                                                   else lf.count))
                         for lf in leaves)
            plan.fused_specs[spec.key] = (at, at + count * dtype.itemsize, dtype, count)
            at += count * dtype.itemsize
        plan.fused = (np.concatenate(parts) if parts else np.zeros(0, np.intp)).astype(np.intp)

    def _fast(self, raws: list[Any], rows: np.ndarray, length: int, base: int) -> list[int]:
        """Decode the rows of one message length into rows `base + i`.

        Returns the rows that need rosbags (their length prefixes differ from the first's).
        """
        plan = self._plan(raws[rows[0]], length)
        if plan is None:
            return list(rows)
        blob = raws[rows[0]] if len(rows) == 1 else b"".join(raws[i] for i in rows)
        arr = np.frombuffer(blob, dtype=np.uint8).reshape(len(rows), length)
        good = np.ones(len(rows), dtype=bool)
        if len(plan.idx) and len(rows) > 1:
            good = plan.agrees(arr)
        bad = list(rows[~good])
        if not good.all():
            arr = arr[good]
        grows = rows[good] + base
        if len(grows):
            self._columns(arr, plan, grows)
        return bad

    def _columns(self, arr: np.ndarray, plan: _Plan, grows: np.ndarray) -> None:
        """The specs' values of the messages `arr` (one per row, one layout) into rows `grows`."""
        if plan.fused_specs:
            raw = np.take(arr, plan.fused, axis=1)  # every fused spec's bytes, one gather
            target = _rows(grows) if self.expected is not None else grows
            for key, (a, b, dtype, _count) in plan.fused_specs.items():
                values = raw[:, a:b].view(dtype).astype(self._dtype[key], copy=False)
                self._put(key, target, values[:, 0] if self._scalar[key] else values)
        for spec in self.specs:
            if spec.key in plan.fused_specs:
                continue
            leaves = plan.matched[spec.key]
            if spec.kind == "str":
                value = tuple(
                    bytes(arr[0, slice(*_string_span(lf))]).decode("utf-8", "replace")
                    for lf in leaves
                )
                table = self._str_values[spec.key]
                code = table.setdefault(value, len(table))
                self._put(spec.key, grows, np.full(len(grows), code), "str")
                continue
            cols = [self._column(arr, lf) for lf in leaves]
            if self._scalar[spec.key]:
                values = cols[0][:, 0]
            elif cols:
                values = np.concatenate(cols, axis=1) if len(cols) > 1 else cols[0]
            else:
                values = np.zeros((len(grows), 0), dtype=self._dtype[spec.key])
            self._put(spec.key, grows, values.astype(self._dtype[spec.key], copy=False))

    @staticmethod
    def _column(arr: np.ndarray, leaf: Leaf) -> np.ndarray:
        dtype = np.dtype(leaf.dtype)
        count = 1 if leaf.count is None else leaf.count
        width = dtype.itemsize * count
        block = np.ascontiguousarray(arr[:, leaf.offset : leaf.offset + width])
        return (
            block.view(dtype).reshape(len(arr), count).astype(dtype.newbyteorder("="), copy=False)
        )

    def _slow(self, raws: list[Any], rows: np.ndarray, base: int,
              where: np.ndarray | None = None) -> None:
        """Decode rows with rosbags, one message at a time (rows as in `_fast`)."""
        decode = self.store.deserialize_cdr if self.cdr else self.store.deserialize_ros1
        parts = {spec.key: spec.pattern.split(".") for spec in self.specs}
        num: dict[str, list[np.ndarray]] = {s.key: [] for s in self.specs if s.kind == "num"}
        for i in rows:
            try:
                msg = decode(bytes(raws[i]), self.msgtype)
            except Exception as err:
                raise LogFormatError(
                    f"{self.topic}: message {base + int(i)} does not decode as {self.msgtype}: "
                    f"{err}"
                ) from None
            for spec in self.specs:
                resolved = _resolve(msg, parts[spec.key])
                if spec.kind == "str":
                    value = tuple(str(v) for v in resolved)
                    table = self._str_values[spec.key]
                    code = table.setdefault(value, len(table))
                    at = int(where[i]) if where is not None else base + int(i)
                    self._put(spec.key, np.array([at]), np.array([code]), "str")
                else:
                    dtype = self._dtype[spec.key]
                    flat = [np.atleast_1d(np.asarray(v)).astype(dtype) for v in resolved]
                    row = np.concatenate(flat) if flat else np.zeros(0, dtype=dtype)
                    num[spec.key].append(row)
        self._fallback += len(rows)
        grows = where[rows] if where is not None else rows + base
        for key, rowvals in num.items():
            dtype = self._dtype[key]
            fill: Any = np.nan if dtype.kind == "f" else 0
            if self._scalar[key]:
                values = np.array([r[0] if len(r) else fill for r in rowvals], dtype=dtype)
            else:
                width = max((len(r) for r in rowvals), default=0)
                values = np.full((len(rowvals), width), fill, dtype=dtype)
                for j, r in enumerate(rowvals):
                    values[j, : len(r)] = r
            self._put(key, grows, values)

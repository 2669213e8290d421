"""A ROS 1 bag's index read with numpy, and its chunks' message spans found without a parser.

The fast path of ingestion (`direct`) reads a whole, indexed bag this way: the connection
index records after each chunk give every message's log time and offset in the chunk, as
arrays (after one parse, the index data records are checked all at once with numpy); each
chunk is decompressed once (lz4 and bz2 in worker threads, as both release the GIL), or an
uncompressed one read from the mapped file, whose pages a pager thread faults in and drops
around its use; its message record headers are checked, all at once for a run of chunks,
against one parsed template. Anything this module does not expect (another record, another
header layout, times that disagree with the index, lengths past the chunk) is an
`UnexpectedLayoutError`, and ingestion takes the general path instead, so the result never
depends on which path ran.
"""

from __future__ import annotations

import bz2
import contextlib
import ctypes
import mmap
import struct
import sys
from collections.abc import Callable, Generator, Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from typing import TypeVar

import numpy as np

MAGIC = b"#ROSBAG V2.0\n"
OP_MSGDATA, OP_BAGHEADER, OP_INDEX, OP_CHUNK, OP_CHUNK_INFO, OP_CONNECTION = 2, 3, 4, 5, 6, 7
#: one connection index entry: log time (s, ns) and the record's offset in the chunk
ENTRY = np.dtype([("sec", "<u4"), ("nsec", "<u4"), ("offset", "<u4")])
#: chunks decompressed ahead of the one being decoded (each worker holds one)
LOOKAHEAD = 2
#: bytes of chunks decoded together (fewer, larger numpy operations; resident while decoded)
PLAIN_RUN = 16 << 20
T = TypeVar("T")


class UnexpectedLayoutError(Exception):
    """The bag is not the plain, whole, indexed kind this reader handles."""


def _fields(buf: mmap.mmap | bytes, pos: int) -> tuple[dict[str, bytes], int]:
    """A record header's fields at `pos` and where the header ends."""
    (length,) = struct.unpack_from("<I", buf, pos)
    end = pos + 4 + length
    if end > len(buf):
        raise UnexpectedLayoutError(f"record header at byte {pos} runs past the file")
    fields: dict[str, bytes] = {}
    at = pos + 4
    while at < end:
        (n,) = struct.unpack_from("<I", buf, at)
        field = bytes(buf[at + 4 : at + 4 + n])
        name, eq, value = field.partition(b"=")
        if not eq or at + 4 + n > end:
            raise UnexpectedLayoutError(f"bad header field at byte {at}")
        fields[name.decode("latin-1")] = value
        at += 4 + n
    return fields, end


def _record(buf: mmap.mmap, pos: int, op: int) -> tuple[dict[str, bytes], int, int]:
    """Header fields, data start and data length of the record of opcode `op` at `pos`."""
    fields, end = _fields(buf, pos)
    if fields.get("op") != bytes([op]):
        found = fields.get("op")
        raise UnexpectedLayoutError(f"expected record op {op} at byte {pos}, found {found!r}")
    (length,) = struct.unpack_from("<I", buf, end)
    if end + 4 + length > len(buf):
        raise UnexpectedLayoutError(f"record at byte {pos} runs past the file")
    return fields, end + 4, length


def _u32(v: bytes) -> int:
    return int(struct.unpack("<I", v)[0])


@dataclass
class Chunk:
    """One chunk: where its data is, its codec and size, and its index entries per connection."""

    number: int
    data_pos: int
    data_len: int
    compression: str
    size: int
    entries: dict[int, np.ndarray]  # connection id → (count, 3) u32: sec, nsec, offset


@dataclass
class ConnectionRecord:
    """One connection record of the index: its id, topic and data fields (type, md5sum, ...)."""

    id: int
    topic: str
    fields: dict[str, bytes]


@dataclass
class BagIndex:
    """Every chunk of a bag with its connection index entries, in the index's chunk order."""

    chunks: list[Chunk]
    connections: list[ConnectionRecord]

    def count(self, conn: int) -> int:
        """How many messages of `conn` the index lists."""
        return sum(len(c.entries[conn]) for c in self.chunks if conn in c.entries)

    def times(self, conn: int) -> np.ndarray:
        """Log times (ns) of `conn`'s messages, in index order (chunk by chunk)."""
        parts = [c.entries[conn] for c in self.chunks if conn in c.entries]
        if not parts:
            return np.zeros(0, np.int64)
        e = np.concatenate(parts)
        return e[:, 0].astype(np.int64) * 1_000_000_000 + e[:, 1].astype(np.int64)


class _RecordShape:
    """One kind of record header, parsed once; later records are checked against its bytes.

    Every record of a kind has the same header but for a few fixed-width values: an index data
    record's conn and count, a chunk record's size, a chunk info's position, times and count,
    a message record's conn and time. After one parse, another header is checked byte for byte
    outside those values (`fixed`), which are read in place: thousands of records without a
    field parser each, or all of them at once with numpy.
    """

    def __init__(self, op: int, vary: dict[str, int]) -> None:
        self.op = op
        self.vary = vary  # each varying value's name and width (4 or 8 bytes)
        self.raw = b""
        self.fields: dict[str, bytes] = {}  # the last parsed header's
        self.at: dict[str, int] = {}  # where each varying value sits in the header
        self.spans: list[tuple[int, int]] = []  # the fixed parts
        self.fixed = np.zeros(0, bool)  # per header byte: one of the fixed parts
        self._words: dict[int, tuple[np.ndarray, np.ndarray]] = {}

    def learn(self, raw: bytes, pos: int) -> None:
        """Take the header `raw` (of the record at byte `pos`) as this kind's."""
        fields, _ = _fields(len(raw).to_bytes(4, "little") + raw, 0)
        if fields.get("op") != bytes([self.op]):
            raise UnexpectedLayoutError(
                f"expected record op {self.op} at byte {pos}, found {fields.get('op')!r}")
        if self.op in (OP_INDEX, OP_CHUNK_INFO) and _u32(fields["ver"]) != 1:
            raise UnexpectedLayoutError(f"record at byte {pos}: version {fields['ver']!r}")
        if any(len(fields.get(name, b"")) != n for name, n in self.vary.items()):
            raise UnexpectedLayoutError(f"record at byte {pos}: {self.vary} not as wide")
        at, values = 0, {}
        while at < len(raw):  # where each field's value starts
            (n,) = struct.unpack_from("<I", raw, at)
            name = raw[at + 4 : at + 4 + n].partition(b"=")[0].decode("latin-1")
            values[name] = at + 4 + len(name) + 1
            at += 4 + n
        self.at = {name: values[name] for name in self.vary}
        cuts = sorted((self.at[name], n) for name, n in self.vary.items())
        self.spans = list(zip([0, *(a + n for a, n in cuts)], [a for a, _ in cuts] + [len(raw)],
                              strict=True))
        self.fixed = np.ones(len(raw), bool)
        for a, n in cuts:
            self.fixed[a : a + n] = False
        self.fields, self.raw, self._words = fields, raw, {}

    def read(self, mm: mmap.mmap, pos: int) -> tuple[tuple[int, ...], int, int]:
        """The varying values, data start and data length of the record at `pos`."""
        (length,) = struct.unpack_from("<I", mm, pos)
        raw = mm[pos + 4 : pos + 4 + length]
        if len(raw) != len(self.raw) or any(raw[a:b] != self.raw[a:b] for a, b in self.spans):
            self.learn(raw, pos)
        values = tuple(struct.unpack_from("<I" if n == 4 else "<Q", raw, self.at[name])[0]
                       for name, n in self.vary.items())
        (data_len,) = struct.unpack_from("<I", mm, pos + 4 + length)
        if pos + 8 + length + data_len > len(mm):
            raise UnexpectedLayoutError(f"record at byte {pos} runs past the file")
        return values, pos + 8 + length, data_len

    def words(self, width: int) -> tuple[np.ndarray, np.ndarray]:
        """Mask and value, as 8-byte words, of a record's first `width` bytes.

        The record starts with its header length, header and data length; the mask covers
        the header length and the header's fixed bytes.
        """
        if width not in self._words:
            mask = np.zeros(width, np.uint8)
            want = np.zeros(width, np.uint8)
            n = len(self.raw)
            mask[:4] = 0xFF
            want[:4] = np.frombuffer(n.to_bytes(4, "little"), np.uint8)
            mask[4 : 4 + n][self.fixed] = 0xFF
            want[4 : 4 + n] = np.where(self.fixed, np.frombuffer(self.raw, np.uint8), 0)
            self._words[width] = mask.view("<u8"), want.view("<u8")
        return self._words[width]


def _index_shape() -> _RecordShape:
    return _RecordShape(OP_INDEX, {"conn": 4, "count": 4})


def _index_entries(shape: _RecordShape, mm: mmap.mmap, pos: int) -> tuple[int, int, int]:
    """(conn, count, where its entries start) of the index data record at `pos`."""
    (conn, count), data_pos, data_len = shape.read(mm, pos)
    if data_len != count * ENTRY.itemsize:
        raise UnexpectedLayoutError(f"index data record at byte {pos}")
    return int(conn), int(count), data_pos


def read_index(mm: mmap.mmap) -> BagIndex:
    """The chunk list and connection index of a whole bag (`UnexpectedLayoutError` otherwise)."""
    if mm[: len(MAGIC)] != MAGIC:
        raise UnexpectedLayoutError("not a ROS 1 bag v2.0")
    try:
        head, _, _ = _record(mm, len(MAGIC), OP_BAGHEADER)
        if head.get("encryptor"):
            raise UnexpectedLayoutError("encrypted bag")
        (index_pos,) = struct.unpack("<Q", head["index_pos"])
        conn_count, chunk_count = _u32(head["conn_count"]), _u32(head["chunk_count"])
        if index_pos == 0 or index_pos >= len(mm):
            raise UnexpectedLayoutError("bag without an index")
        pos = index_pos
        connections = []
        for _ in range(conn_count):
            head, data_pos, length = _record(mm, pos, OP_CONNECTION)
            data, _ = _fields(mm[data_pos - 4 : data_pos + length], 0)
            connections.append(ConnectionRecord(_u32(head["conn"]), head["topic"].decode(), data))
            pos = data_pos + length
        infos = []
        info_shape = _RecordShape(OP_CHUNK_INFO, {"chunk_pos": 8, "start_time": 8,
                                                  "end_time": 8, "count": 4})
        for _ in range(chunk_count):
            (chunk_pos, _start, _end, n_conns), data_pos, length = info_shape.read(mm, pos)
            infos.append((chunk_pos, n_conns))
            pos = data_pos + length
        chunks = []
        chunk_shape = _RecordShape(OP_CHUNK, {"size": 4})
        for number, (chunk_pos, _) in enumerate(infos):
            (size,), data_pos, length = chunk_shape.read(mm, chunk_pos)
            compression = chunk_shape.fields["compression"].decode("latin-1")
            if compression not in ("none", "lz4", "bz2"):
                raise UnexpectedLayoutError(f"chunk compression {compression!r}")
            chunks.append(Chunk(number, data_pos, length, compression, size, {}))
        counts = [n for _, n in infos]
        if not _entries_at_once(mm, chunks, counts):
            _entries_one_by_one(mm, chunks, counts)
    except (struct.error, KeyError, UnicodeDecodeError) as err:
        raise UnexpectedLayoutError(f"index: {err}") from None
    return BagIndex(chunks, connections if chunks else [])


def _entries_one_by_one(mm: mmap.mmap, chunks: list[Chunk], counts: list[int]) -> None:
    """Each chunk's index entries, read a record at a time.

    `counts[i]` index data records follow chunk i.
    """
    shape = _index_shape()
    for chunk, n_conns in zip(chunks, counts, strict=True):
        pos = chunk.data_pos + chunk.data_len
        for _ in range(n_conns):
            conn, count, ix_pos = _index_entries(shape, mm, pos)
            arr = np.frombuffer(mm, "<u4", 3 * count, ix_pos).reshape(count, 3)
            chunk.entries[conn] = (np.concatenate([chunk.entries[conn], arr])
                                   if conn in chunk.entries else arr.copy())
            pos = ix_pos + count * ENTRY.itemsize


def _entries_at_once(mm: mmap.mmap, chunks: list[Chunk], counts: list[int]) -> bool:
    """`_entries_one_by_one`, with every index data record checked at once.

    False, with nothing filled, where any record differs: the record by record reading then
    finds out how. A bag's index data records share one header but for their conn and count
    values: after one parse, a loop only steps from record to record; the headers, data
    lengths and entries are then checked and read with numpy.
    """
    u32 = struct.Struct("<I").unpack_from
    shape = _index_shape()
    where: list[int] = []  # each index data record's start
    for chunk, n_conns in zip(chunks, counts, strict=True):
        pos = chunk.data_pos + chunk.data_len
        if n_conns and not shape.raw:
            shape.read(mm, pos)  # learn the index data records' header
        head_len, count_at = len(shape.raw), 4 + shape.at.get("count", 0)
        for _ in range(n_conns):  # only the steps here; the checks below, all at once
            if u32(mm, pos)[0] != head_len:
                return False
            where.append(pos)
            pos += 8 + head_len + ENTRY.itemsize * u32(mm, pos + count_at)[0]
    if not where:
        return True
    whole = np.frombuffer(mm, np.uint8)
    at = np.asarray(where, np.int64)
    head_len = len(shape.raw)
    if int(at[-1]) + 8 + head_len > len(whole):
        return False
    rec = rows_at(whole, at, 8 + head_len)  # header length, header, data length
    heads = rec[:, 4 : 4 + head_len]
    if ((heads != np.frombuffer(shape.raw, np.uint8)) & shape.fixed).any():
        return False
    conn = _u32_column(heads, shape.at["conn"]).astype(np.int64)
    count = _u32_column(heads, shape.at["count"]).astype(np.int64)
    if (_u32_column(rec, 4 + head_len) != count * ENTRY.itemsize).any():
        return False
    first = at + 8 + head_len
    if int((first + count * ENTRY.itemsize).max(initial=0)) > len(whole):
        return False
    # every entry of every record in one gather, in record order
    starts = np.repeat(first - np.cumsum(count) * ENTRY.itemsize + count * ENTRY.itemsize,
                       count) + np.arange(int(count.sum()), dtype=np.int64) * ENTRY.itemsize
    entries = rows_at(whole, starts, ENTRY.itemsize).view("<u4")  # (n, 3): sec, nsec, offset
    bounds = np.concatenate([[0], np.cumsum(count)]).tolist()
    conns, k = conn.tolist(), 0
    for chunk, n_conns in zip(chunks, counts, strict=True):
        for _ in range(n_conns):
            part = entries[bounds[k] : bounds[k + 1]]
            prev = chunk.entries.get(conns[k])
            chunk.entries[conns[k]] = part if prev is None else np.concatenate([prev, part])
            k += 1
    return True


def release(mm: mmap.mmap, start: int, length: int) -> None:
    """Drop the file pages of bytes `start`..+`length` from this process's resident set.

    The page cache keeps them; a later access faults them back in. Without this, reading a
    mapped file through makes all of it resident here, and the peak memory grows with the
    file, not with the JointLog.
    """
    advice = getattr(mmap, "MADV_DONTNEED", None)
    if advice is None or length <= 0:
        return
    begin = start - start % mmap.PAGESIZE
    with contextlib.suppress(OSError, ValueError):
        mm.madvise(advice, begin, min(start + length, len(mm)) - begin)


def _inflate(mm: mmap.mmap, chunk: Chunk) -> np.ndarray:
    """A chunk's records as a uint8 array (a view of the file when uncompressed)."""
    if chunk.compression == "none":
        data: bytes | np.ndarray = np.frombuffer(mm, np.uint8, chunk.data_len, chunk.data_pos)
    elif chunk.compression == "lz4":
        import lz4.frame

        data = lz4.frame.decompress(mm[chunk.data_pos : chunk.data_pos + chunk.data_len])
        release(mm, chunk.data_pos, chunk.data_len)
    else:
        data = bz2.decompress(mm[chunk.data_pos : chunk.data_pos + chunk.data_len])
        release(mm, chunk.data_pos, chunk.data_len)
    arr = np.frombuffer(data, np.uint8) if isinstance(data, bytes) else data
    if len(arr) != chunk.size:
        raise UnexpectedLayoutError(
            f"chunk {chunk.number} inflates to {len(arr)} bytes, not {chunk.size}")
    return arr


def plain(chunks: list[Chunk]) -> bool:
    """Whether no chunk is compressed: `inflated` then gives runs of the mapped file itself."""
    return all(c.compression == "none" for c in chunks)


def inflated(
    mm: mmap.mmap, chunks: list[Chunk]
) -> Generator[tuple[list[Chunk], np.ndarray, list[int]], None, None]:
    """Chunks with their records in one buffer, and where each chunk's records start in it.

    Uncompressed chunks come as runs of about `PLAIN_RUN` bytes of the mapped file itself (no
    copy: measured faster than reading them into a reused buffer, whose copy costs more than
    the page faults it saves). Each stays valid while the next is in use: a run's pages are
    faulted in when it is asked for and dropped when the one after next is (or the generator
    ends), by `_Pager`. Compressed ones come as runs of as many bytes, decompressed
    `LOOKAHEAD` ahead in worker threads and joined (`joined_runs`), each valid only until the
    next is asked for.
    """
    if plain(chunks):
        for c in chunks:
            if c.size != c.data_len:
                raise UnexpectedLayoutError(f"chunk {c.number}: size {c.size} != {c.data_len}")
        runs = [chunks[r] for r in runs_of([c.data_len for c in chunks])]
        whole = np.frombuffer(mm, np.uint8)
        ends = [run[0].data_pos + _span(run) for run in runs]
        with _Pager(mm) as pager:
            for k, run in enumerate(runs):
                pager.ahead(run[0].data_pos, _span(run))
                yield run, whole, [r.data_pos for r in run]
                if k:  # the run before last is done; with it, the records before it (hashed)
                    begin = ends[k - 2] if k > 1 else 0
                    pager.drop(begin, ends[k - 1] - begin)
        return
    yield from _joined(mm, chunks)


def _libc_madvise() -> Callable[..., int] | None:
    """Libc's madvise through ctypes, which releases the GIL (`mmap.madvise` holds it)."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        fn = ctypes.CDLL(None, use_errno=True).madvise
    except (OSError, AttributeError):
        return None
    fn.argtypes = [ctypes.c_void_p, ctypes.c_size_t, ctypes.c_int]
    fn.restype = ctypes.c_int
    return fn


class _Pager:
    """Maps a run's file pages in ahead of its decoding, and drops them after, on a thread.

    Faulting a run's pages in and dropping them again (`release`) costs about as much as
    reading the file; done here, by a thread in madvise without the GIL, it overlaps the
    decoding of the run before. The advice is taken in order, and all of it before the pager
    exits. Off Linux, pages fault in on first use and are dropped in line; on a kernel without
    MADV_POPULATE_READ (5.14), they fault in on first use.
    """

    POPULATE_READ = 22  # linux/mman.h

    def __init__(self, mm: mmap.mmap) -> None:
        self.mm = mm
        self.size = len(mm)
        self.advise = _libc_madvise()
        view = np.frombuffer(mm, np.uint8)
        self.base = int(view.ctypes.data)
        del view
        self.pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="mboreplay-pager") \
            if self.advise is not None else None

    def __enter__(self) -> _Pager:
        return self

    def __exit__(self, *exc: object) -> None:
        if self.pool is not None:  # every advice done before the mapping may close
            self.pool.shutdown(wait=True)

    def _call(self, start: int, length: int, advice: int) -> None:
        assert self.advise is not None
        begin = start - start % mmap.PAGESIZE
        end = min(start + length, self.size)
        if end > begin:
            self.advise(self.base + begin, end - begin, advice)  # a refusal only costs time

    def ahead(self, start: int, length: int) -> None:
        """Fault bytes `start`..+`length` in, in the background."""
        if self.pool is not None:
            self.pool.submit(self._call, start, length, self.POPULATE_READ)

    def drop(self, start: int, length: int) -> None:
        """`release` bytes `start`..+`length`, in the background where possible."""
        if self.pool is None:
            release(self.mm, start, length)
            return
        advice = getattr(mmap, "MADV_DONTNEED", None)
        if advice is not None:
            self.pool.submit(self._call, start, length, advice)


def _span(run: list[Chunk]) -> int:
    """Bytes from a run's first chunk data to its last one's end (index records between)."""
    return run[-1].data_pos + run[-1].data_len - run[0].data_pos


def runs_of(sizes: list[int], limit: int | None = None) -> list[slice]:
    """Consecutive items grouped until each group holds at least `limit` bytes (the last less).

    `limit` defaults to `PLAIN_RUN`, read at each call.
    """
    limit = PLAIN_RUN if limit is None else limit
    out, begin, total = [], 0, 0
    for i, size in enumerate(sizes):
        total += size
        if total >= limit:
            out.append(slice(begin, i + 1))
            begin, total = i + 1, 0
    if begin < len(sizes):
        out.append(slice(begin, len(sizes)))
    return out


def joined_runs(inflate: Callable[[T], np.ndarray], items: list[T], sizes: list[int]
                ) -> Iterator[tuple[slice, np.ndarray, list[int]]]:
    """Items inflated in threads, joined in runs: (which items, one buffer, their starts in it).

    Inflated `LOOKAHEAD` ahead in worker threads, joined into runs of about `PLAIN_RUN` bytes.
    Decoding a run at a time takes per-topic numpy operations per run instead of per chunk;
    each inflated chunk is dropped once copied into its run. The buffer is reused: a run is
    valid until the next one is asked for.
    """
    with ThreadPoolExecutor(max_workers=LOOKAHEAD) as pool:
        pending: dict[int, Future[np.ndarray]] = {}
        submitted = 0

        def top_up(upto: int) -> None:
            nonlocal submitted
            while submitted < min(len(items), upto):
                pending[submitted] = pool.submit(inflate, items[submitted])
                submitted += 1

        runs = runs_of(sizes)
        # one buffer for every run, allocated once: a large block freed and allocated again
        # raises glibc's mmap threshold, and the heap then keeps what smaller blocks leave
        whole = np.empty(max((sum(sizes[r]) for r in runs), default=0), np.uint8)
        for run in runs:
            buf = whole[: sum(sizes[run])]
            bases, at = [], 0
            for i in range(run.start, run.stop):
                top_up(i + LOOKAHEAD + 1)  # no more than LOOKAHEAD inflated chunks wait
                part = pending.pop(i).result()
                if len(part) != sizes[i]:
                    raise UnexpectedLayoutError(f"chunk {i} inflates to {len(part)} bytes, "
                                                f"not {sizes[i]}")
                buf[at : at + len(part)] = part
                bases.append(at)
                at += len(part)
                del part
            yield run, buf, bases


def _joined(mm: mmap.mmap, chunks: list[Chunk]
            ) -> Iterator[tuple[list[Chunk], np.ndarray, list[int]]]:
    for run, buf, bases in joined_runs(lambda c: _inflate(mm, c), chunks,
                                       [c.size for c in chunks]):
        yield chunks[run], buf, bases


def rows_at(buf: np.ndarray, at: np.ndarray, width: int) -> np.ndarray:
    """The `width` bytes at each offset `at` of `buf`, one row each (one copy per row)."""
    return windows(buf, width)[at]


def windows(buf: np.ndarray, width: int) -> np.ndarray:
    """Every `width`-byte window of a uint8 buffer, as rows of a view (no copy)."""
    n = max(len(buf) - width + 1, 0)
    return np.ndarray((n, width), np.uint8, buffer=buf, offset=0, strides=(1, 1))


def _u32_column(rows: np.ndarray, col: int) -> np.ndarray:
    return np.ascontiguousarray(rows[:, col : col + 4]).view("<u4").reshape(-1)


def message_spans(
    buf: np.ndarray, offsets: np.ndarray, ends: np.ndarray, conn: int | np.ndarray,
    times_ns: np.ndarray, templates: dict[int, _RecordShape] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Where each message's data starts in `buf`, and its length, for record `offsets`.

    `ends`: where each record's chunk ends in `buf` (no record may run past it). Every record
    must be a message of connection `conn` (one for all, or one per record) at the index's
    time, with the header layout of the first (checked byte for byte outside the conn and
    time values); `templates` keeps that layout per header length from one call to the next.
    """
    offsets = offsets.astype(np.int64)
    if len(offsets) == 0:
        return offsets, offsets
    if (offsets + 4 > ends).any():
        raise UnexpectedLayoutError("an index offset runs past its chunk")
    first = int(offsets[0])
    head_len = int(buf[first : first + 4].view("<u4")[0])
    if (offsets + 8 + head_len > ends).any():
        raise UnexpectedLayoutError("message headers differ in length")
    width = 8 + head_len  # header length, header, data length
    padded = -(-width // 8) * 8  # read as 8-byte words where the buffer has the bytes
    if int(offsets.max()) + padded > len(buf):
        padded = width
    rec = rows_at(buf, offsets, padded)
    heads = rec[:, 4 : 4 + head_len]
    templates = {} if templates is None else templates
    shape = templates.get(head_len)
    if shape is None:
        shape = templates[head_len] = _RecordShape(OP_MSGDATA, {"conn": 4, "time": 8})
        shape.learn(heads[0].tobytes(), first)
    if padded % 8 == 0:  # the header length and fixed header bytes, a word at a time
        mask, want = shape.words(padded)
        if ((rec.view("<u8") & mask) != want).any():
            raise UnexpectedLayoutError("message header lengths or fields differ")
    elif (_u32_column(rec, 0) != head_len).any() or (
            (heads != np.frombuffer(shape.raw, np.uint8)) & shape.fixed).any():
        raise UnexpectedLayoutError("message header lengths or fields differ")
    conns = _u32_column(heads, shape.at["conn"])
    time_at = shape.at["time"]
    stamp = np.ascontiguousarray(heads[:, time_at : time_at + 8]).view("<u4")
    ns = stamp[:, 0].astype(np.int64) * 1_000_000_000 + stamp[:, 1].astype(np.int64)
    if (conns != conn).any() or (ns != times_ns).any():
        raise UnexpectedLayoutError("message headers disagree with the index")
    lengths = _u32_column(rec, 4 + head_len).astype(np.int64)
    starts = offsets + 8 + head_len
    if (starts + lengths > ends).any():
        raise UnexpectedLayoutError("a message runs past its chunk")
    return starts, lengths

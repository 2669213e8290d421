"""A ROS 1 bag's index read with numpy, and its chunks' message spans found without a parser.

The fast path of ingestion (`direct`) reads a whole, indexed bag this way: the connection
index records after each chunk give every message's log time and offset in the chunk, as
arrays; each chunk is decompressed once (lz4 and bz2 in worker threads, as both release the
GIL) and its message record headers are checked, all at once per topic, against one parsed
template. Anything this module does not expect (another record, another header layout, times
that disagree with the index, lengths past the chunk) is an `UnexpectedLayoutError`, and
ingestion takes the general path instead, so the result never depends on which path ran.
"""

from __future__ import annotations

import bz2
import contextlib
import mmap
import struct
from collections.abc import Iterator
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

MAGIC = b"#ROSBAG V2.0\n"
OP_MSGDATA, OP_BAGHEADER, OP_INDEX, OP_CHUNK, OP_CHUNK_INFO, OP_CONNECTION = 2, 3, 4, 5, 6, 7
#: one connection index entry: log time (s, ns) and the record's offset in the chunk
ENTRY = np.dtype([("sec", "<u4"), ("nsec", "<u4"), ("offset", "<u4")])
#: chunks decompressed ahead of the one being decoded (each worker holds one)
LOOKAHEAD = 2
#: bytes of uncompressed chunks decoded together (fewer, larger numpy operations; resident)
PLAIN_RUN = 8 << 20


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
    entries: dict[int, np.ndarray]  # connection id → ENTRY array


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
        return e["sec"].astype(np.int64) * 1_000_000_000 + e["nsec"].astype(np.int64)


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
        for _ in range(chunk_count):
            info, data_pos, length = _record(mm, pos, OP_CHUNK_INFO)
            if _u32(info["ver"]) != 1:
                raise UnexpectedLayoutError("chunk info version")
            infos.append((struct.unpack("<Q", info["chunk_pos"])[0], _u32(info["count"])))
            pos = data_pos + length
        chunks = []
        for number, (chunk_pos, n_conns) in enumerate(infos):
            ch, data_pos, length = _record(mm, chunk_pos, OP_CHUNK)
            compression = ch["compression"].decode("latin-1")
            if compression not in ("none", "lz4", "bz2"):
                raise UnexpectedLayoutError(f"chunk compression {compression!r}")
            entries: dict[int, np.ndarray] = {}
            pos = data_pos + length
            for _ in range(n_conns):
                ix, ix_pos, ix_len = _record(mm, pos, OP_INDEX)
                count = _u32(ix["count"])
                if _u32(ix["ver"]) != 1 or ix_len != count * ENTRY.itemsize:
                    raise UnexpectedLayoutError(f"index data record at byte {pos}")
                conn = _u32(ix["conn"])
                arr = np.frombuffer(mm, ENTRY, count, ix_pos)
                entries[conn] = (np.concatenate([entries[conn], arr]) if conn in entries
                                 else arr.copy())
                pos = ix_pos + ix_len
            chunks.append(Chunk(number, data_pos, length, compression, _u32(ch["size"]),
                                entries))
    except (struct.error, KeyError, UnicodeDecodeError) as err:
        raise UnexpectedLayoutError(f"index: {err}") from None
    return BagIndex(chunks, connections if chunks else [])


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


def inflated(
    mm: mmap.mmap, chunks: list[Chunk]
) -> Iterator[tuple[list[Chunk], np.ndarray, list[int]]]:
    """Chunks with their records in one buffer, and where each chunk's records start in it.

    Uncompressed chunks come as runs of about `PLAIN_RUN` bytes of the file itself (no copy);
    compressed ones one by one, decompressed `LOOKAHEAD` ahead in worker threads.
    """
    if all(c.compression == "none" for c in chunks):
        whole = np.frombuffer(mm, np.uint8)
        run: list[Chunk] = []
        for c in chunks:
            if c.size != c.data_len:
                raise UnexpectedLayoutError(f"chunk {c.number}: size {c.size} != {c.data_len}")
            run.append(c)
            if sum(r.data_len for r in run) >= PLAIN_RUN:
                yield run, whole, [r.data_pos for r in run]
                release(mm, run[0].data_pos, run[-1].data_pos + run[-1].data_len
                        - run[0].data_pos)
                run = []
        if run:
            yield run, whole, [r.data_pos for r in run]
            release(mm, run[0].data_pos, run[-1].data_pos + run[-1].data_len - run[0].data_pos)
        return
    with ThreadPoolExecutor(max_workers=LOOKAHEAD) as pool:
        pending: list[Future[np.ndarray]] = []
        ahead = iter(chunks)
        queued: list[Chunk] = []
        for c in ahead:
            queued.append(c)
            pending.append(pool.submit(_inflate, mm, c))
            if len(pending) > LOOKAHEAD:
                break
        while pending:
            c, fut = queued.pop(0), pending.pop(0)
            nxt = next(ahead, None)
            if nxt is not None:
                queued.append(nxt)
                pending.append(pool.submit(_inflate, mm, nxt))
            yield [c], fut.result(), [0]


def _gather_u32(buf: np.ndarray, at: np.ndarray) -> np.ndarray:
    idx = at[:, None] + np.arange(4)[None, :]
    return np.ascontiguousarray(buf[idx]).view("<u4").reshape(-1).astype(np.int64)


def message_spans(
    buf: np.ndarray, offsets: np.ndarray, ends: np.ndarray, conn: int, times_ns: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Where each message's data starts in `buf`, and its length, for record `offsets`.

    `ends`: where each record's chunk ends in `buf` (no record may run past it). Every record
    must be a message of connection `conn` at the index's time, with the header layout of the
    first (checked byte for byte outside the conn and time values).
    """
    offsets = offsets.astype(np.int64)
    if len(offsets) == 0:
        return offsets, offsets
    if (offsets + 4 > ends).any():
        raise UnexpectedLayoutError("an index offset runs past its chunk")
    hl = _gather_u32(buf, offsets)
    first = int(offsets[0])
    head_len = int(hl[0])
    if (hl != head_len).any() or (offsets + 8 + head_len > ends).any():
        raise UnexpectedLayoutError("message headers differ in length")
    fields, _ = _fields(buf[first : first + 4 + head_len].tobytes(), 0)
    if fields.get("op") != bytes([OP_MSGDATA]) or len(fields.get("conn", b"")) != 4 or len(
            fields.get("time", b"")) != 8:
        raise UnexpectedLayoutError("not a plain message record")
    template = buf[first + 4 : first + 4 + head_len].tobytes()
    conn_at = template.index(b"conn=") + 5
    time_at = template.index(b"time=") + 5
    values = np.zeros(head_len, bool)
    values[conn_at : conn_at + 4] = True
    values[time_at : time_at + 8] = True
    idx = offsets[:, None] + 4 + np.arange(head_len)[None, :]
    heads = buf[idx]
    tmpl = np.frombuffer(template, np.uint8)
    if (heads[:, ~values] != tmpl[~values]).any():
        raise UnexpectedLayoutError("message header fields differ")
    conns = np.ascontiguousarray(heads[:, conn_at : conn_at + 4]).view("<u4").reshape(-1)
    stamp = np.ascontiguousarray(heads[:, time_at : time_at + 8]).view("<u4").reshape(-1, 2)
    ns = stamp[:, 0].astype(np.int64) * 1_000_000_000 + stamp[:, 1].astype(np.int64)
    if (conns != conn).any() or (ns != times_ns).any():
        raise UnexpectedLayoutError("message headers disagree with the index")
    lengths = _gather_u32(buf, offsets + 4 + head_len)
    starts = offsets + 8 + head_len
    if (starts + lengths > ends).any():
        raise UnexpectedLayoutError("a message runs past its chunk")
    return starts, lengths

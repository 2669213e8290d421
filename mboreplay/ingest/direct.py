"""The fast path of ingestion: the roles' columns decoded straight from a container's bytes.

Where the general path (`assemble.scan`) walks every message in Python through a reader, this
one takes the messages' offsets and log times from the container's own index (a ROS 1 bag's
connection index records, `bagindex`; an MCAP file's chunk and message indexes), allocates
each column once from the index's counts, and fills it chunk by chunk with `columnar`'s
vectorised decoding over fixed-layout fields.
No decoded message and no chunk outlives the moment its fields are taken.

It returns the same `TopicData` and counts as `assemble.scan`, row for row: the rows of a
topic are put in the order rosbags' reader yields them (by log time; ties in index order,
connection by connection). For anything it does not know, it returns None and ingestion takes
the general path, whose result is the reference (`tests/test_direct.py` compares the two).
"""

from __future__ import annotations

import contextlib
import logging
import mmap
import os
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from functools import partial
from typing import TYPE_CHECKING, Any

import numpy as np

from mboreplay.errors import LogFormatError
from mboreplay.ingest.bagindex import (
    Chunk,
    UnexpectedLayoutError,
    inflated,
    joined_runs,
    message_spans,
    plain,
    read_index,
    release,
    rows_at,
)
from mboreplay.ingest.columnar import TopicData, TopicDecoder
from mboreplay.ingest.mcapfile import McapSource
from mboreplay.ingest.rosbag1 import Bag1Source
from mboreplay.ingest.source import TopicCount, reader_faults

if TYPE_CHECKING:
    from mboreplay.cache import InlineDigest
    from mboreplay.ingest.profiles import Role
    from mboreplay.ingest.source import Source

_log = logging.getLogger(__name__)


def scan_direct(
    source: Source, roles: list[Role], digest: InlineDigest | None = None
) -> tuple[dict[str, TopicData], dict[str, TopicCount]] | None:
    """What `assemble.scan` returns, read from the index; None where this path does not apply.

    A ROS 1 bag's bytes are fed to `digest` as they are mapped, run by run.
    """
    if not isinstance(source, (Bag1Source, McapSource)) or source.partial or source.repairs:
        return None
    faults: tuple[type[Exception], ...] = (UnexpectedLayoutError, LogFormatError,
                                           *reader_faults())
    try:
        if isinstance(source, McapSource):
            return _scan_mcap(source, roles)
        return _scan_bag(source, roles, digest)
    except faults as err:
        # damaged bytes the index does not show (a chunk that does not inflate, a length
        # past its chunk): the general path finds, reports and recovers them
        _log.info("%s: the general reader takes over (%s)", source.path, err)
        return None


def _decoders(source: Source, roles: list[Role],
              log_ns: dict[str, np.ndarray]) -> dict[str, list[tuple[Role, TopicDecoder]]]:
    """Per topic, a decoder for each role read from it, sized by the index's message count."""
    decoders: dict[str, list[tuple[Role, TopicDecoder]]] = {}
    for role in roles:
        info = source.topics[role.topic]
        dec = TopicDecoder(source.store, role.msgtype, info.cdr, role.specs, topic=role.topic,
                           expected=len(log_ns[role.topic]))
        decoders.setdefault(role.topic, []).append((role, dec))
    return decoders


class _Split:
    """Runs a run's tasks in two groups at once, one group on a worker thread.

    The tasks are one per connection, and the run's hash. numpy and xxhash release the GIL in
    their copies, gathers, comparisons and hashing, which are most of the work, so the two
    groups use both cores. Each task (and so each decoder) runs on one thread only; the groups
    are balanced by each task's time on the previous run. One core: everything on the calling
    thread.
    """

    def __init__(self) -> None:
        self.cost: dict[object, float] = {}
        self.pool: ThreadPoolExecutor | None = None

    def __enter__(self) -> _Split:
        if (os.cpu_count() or 1) > 1:
            self.pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="mboreplay-decode")
        return self

    def __exit__(self, *exc: object) -> None:
        if self.pool is not None:
            self.pool.shutdown()

    def _timed(self, tasks: list[tuple[object, Callable[[], object]]]) -> None:
        for key, task in tasks:
            t0 = time.perf_counter()
            task()
            self.cost[key] = time.perf_counter() - t0

    def run(self, tasks: dict[object, Callable[[], object]]) -> None:
        """Every task, on two threads; returns when all are done."""
        if self.pool is None or len(tasks) < 2:
            self._timed(list(tasks.items()))
            return
        groups: tuple[list[tuple[object, Callable[[], object]]], ...] = ([], [])
        load = [0.0, 0.0]
        for key, task in sorted(tasks.items(), key=lambda kv: -self.cost.get(kv[0], 1.0)):
            g = 0 if load[0] <= load[1] else 1
            groups[g].append((key, task))
            load[g] += self.cost.get(key, 1.0)
        other = self.pool.submit(self._timed, groups[1])
        try:
            self._timed(groups[0])
        finally:
            other.result()  # the run's buffer must outlive the worker's use of it


def _scan_bag(
    source: Bag1Source, roles: list[Role], digest: InlineDigest | None = None
) -> tuple[dict[str, TopicData], dict[str, TopicCount]]:
    conns = list(source.reader.connections)
    with source.path.open("rb") as f:
        mm = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
    try:
        index = source.index if source.index is not None else read_index(mm)
        counters: dict[str, TopicCount] = {name: TopicCount() for name in source.topics}
        times = {c.id: index.times(c.id) for c in conns}
        for c in conns:
            t = times[c.id]
            if len(t) != c.msgcount:
                raise UnexpectedLayoutError(
                    f"connection {c.id}: {len(t)} index entries, {c.msgcount} counted")
            if len(t):
                tc = counters.setdefault(c.topic, TopicCount())
                first, last = int(t.min()), int(t.max())
                if tc.count:
                    first, last = min(first, tc.first), max(last, tc.last)
                tc.count, tc.first, tc.last = tc.count + len(t), first, last
        wanted = {r.topic for r in roles}
        rows_of: dict[int, np.ndarray] = {}  # conn id → the topic row of each index entry
        log_ns: dict[str, np.ndarray] = {}
        for topic in wanted:
            ids = [c.id for c in conns if c.topic == topic]
            orders = [np.argsort(times[i], kind="stable") for i in ids]
            merged = (np.concatenate([times[i][o] for i, o in zip(ids, orders, strict=True)])
                      if ids else np.zeros(0, np.int64))
            perm = np.argsort(merged, kind="stable")  # heapq.merge: ties in connection order
            rank = np.empty(len(merged), np.int64)
            rank[perm] = np.arange(len(merged))
            at = 0
            for i, o in zip(ids, orders, strict=True):
                rows = np.empty(len(o), np.int64)
                rows[o] = rank[at : at + len(o)]
                rows_of[i] = rows
                at += len(o)
            log_ns[topic] = merged[perm]
        decoders = _decoders(source, roles, log_ns)
        topic_of = {c.id: c.topic for c in conns if c.id in rows_of}
        done = dict.fromkeys(rows_of, 0)
        templates: dict[int, Any] = {}
        needed = [c for c in index.chunks if any(i in topic_of for i in c.entries)]
        mapped = plain(needed)
        Found = dict[int, tuple[np.ndarray, np.ndarray, slice]]
        Run = tuple[list[Chunk], np.ndarray, list[int]]

        def spans(item: Run, into: Found | None = None) -> Found:
            """Per connection of a run: its messages' starts and lengths, and its rows' range.

            `item` is an item of `inflated`; `into`, when given, gets the result too (for a
            task). Found for all the run's connections at once (their record headers share one
            layout); where they do not, connection by connection.
            """
            run, buf, bases = item
            offsets: list[np.ndarray] = []
            ends: list[np.ndarray] = []
            stamps: list[np.ndarray] = []
            counts: list[tuple[int, int, int]] = []
            for conn in sorted({i for c in run for i in c.entries if i in topic_of}):
                parts = [(c.entries[conn], b, b + c.size)
                         for c, b in zip(run, bases, strict=True) if conn in c.entries]
                n = sum(len(e) for e, _, _ in parts)
                offsets.extend(e[:, 2].astype(np.int64) + b for e, b, _ in parts)
                ends.append(np.repeat([end for _, _, end in parts],
                                      [len(e) for e, _, _ in parts]).astype(np.int64))
                k = done[conn]
                done[conn] = k + n
                stamps.append(times[conn][k : k + n])
                counts.append((conn, k, n))
            at, end, stamp = np.concatenate(offsets), np.concatenate(ends), np.concatenate(stamps)
            ids = np.repeat([conn for conn, _, _ in counts], [n for _, _, n in counts])
            try:
                starts, lengths = message_spans(buf, at, end, ids, stamp, templates)
            except UnexpectedLayoutError:
                if len(counts) == 1:
                    raise
                starts, lengths = at.copy(), at.copy()
                i = 0
                for conn, _k, n in counts:  # one header layout per connection, at least
                    sl = slice(i, i + n)
                    starts[sl], lengths[sl] = message_spans(buf, at[sl], end[sl], conn,
                                                            stamp[sl], templates)
                    i += n
            out: Found = {}
            i = 0
            for conn, k, n in counts:
                out[conn] = (starts[i : i + n], lengths[i : i + n], slice(k, k + n))
                i += n
            if into is not None:
                into.update(out)
            return out

        def decode(conn: int, buf: np.ndarray, found: tuple[np.ndarray, np.ndarray, slice]
                   ) -> None:
            """One connection's messages in a run of chunks."""
            starts, lengths, rows = found
            for _role, dec in decoders[topic_of[conn]]:
                dec.add_block(buf, starts, lengths, rows_of[conn][rows])

        def hashed(digest: InlineDigest, end: int) -> None:
            """The file's bytes up to `end` fed to the digest, from the mapped pages."""
            with memoryview(mm) as view:
                digest.feed(view[digest.upto : end], digest.upto)

        # closed before the mapping: its pager thread must be done with the mapped pages
        with _Split() as split, contextlib.closing(inflated(mm, needed)) as runs:
            cur = next(runs, None)
            found = {} if cur is None else spans(cur)
            while cur is not None:
                run, buf, _ = cur
                tasks: dict[object, Callable[[], object]] = {
                    conn: partial(decode, conn, buf, where) for conn, where in found.items()}
                end = run[-1].data_pos + run[-1].data_len
                begin = end if digest is None else digest.upto
                if digest is not None and end > begin:  # hashed beside the run's topics
                    tasks["hash"] = partial(hashed, digest, end)
                ahead: Found = {}
                if mapped:  # the next run is the same mapping: its headers found beside these
                    cur = next(runs, None)
                    if cur is not None:
                        tasks["spans"] = partial(spans, cur, ahead)
                split.run(tasks)
                del buf
                if not mapped:  # hashing mapped a compressed run's pages in again (they were
                    release(mm, begin, end - begin)  # released once inflated): drop them
                    cur = next(runs, None)  # (the buffer is reused: only now)
                    if cur is not None:
                        ahead = spans(cur)
                found = ahead
        data = {r.role: d.finish_block(log_ns[r.topic])
                for pairs in decoders.values() for r, d in pairs}
        return data, counters
    finally:
        with contextlib.suppress(BufferError):  # a view still alive: the GC closes it
            mm.close()


_MCAP_ENTRY = np.dtype([("log_time", "<u8"), ("offset", "<u8")])


def _mcap_chunk(mm: mmap.mmap, at: int) -> np.ndarray:
    """The records of the chunk record at byte `at`, decompressed, its CRC checked."""
    import struct
    import zlib

    op, _length = struct.unpack_from("<BQ", mm, at)
    if op != 0x06:
        raise UnexpectedLayoutError(f"no chunk record at byte {at}")
    _start, _end, size, crc, clen = struct.unpack_from("<QQQII", mm, at + 9)
    compression = bytes(mm[at + 41 : at + 41 + clen]).decode()
    (rlen,) = struct.unpack_from("<Q", mm, at + 41 + clen)
    begin = at + 49 + clen
    if begin + rlen > len(mm):
        raise UnexpectedLayoutError(f"chunk at byte {at} runs past the file")
    if compression == "":
        data: Any = mm[begin : begin + rlen]
        release(mm, at, begin + rlen - at)
    elif compression == "zstd":
        import zstandard

        data = zstandard.ZstdDecompressor().decompress(mm[begin : begin + rlen],
                                                       max_output_size=size)
        release(mm, at, begin + rlen - at)
    elif compression == "lz4":
        import lz4.frame

        data = lz4.frame.decompress(mm[begin : begin + rlen])
        release(mm, at, begin + rlen - at)
    else:
        raise UnexpectedLayoutError(f"chunk compression {compression!r}")
    if len(data) != size or (crc and zlib.crc32(data) != crc):
        raise UnexpectedLayoutError(f"chunk at byte {at}: size or CRC does not match")
    return np.frombuffer(data, np.uint8)


def _mcap_spans(buf: np.ndarray, offs: np.ndarray, ends: np.ndarray, cid: int,
                times: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Where the data of the message records at `offs` starts in `buf`, and its length.

    Every record must be a message of channel `cid` at the index's log time, inside its chunk
    (which ends at `ends`).
    """
    if (offs + 31 > ends).any():
        raise UnexpectedLayoutError("a message index offset runs past its chunk")
    head = rows_at(buf, offs, 31)
    op = head[:, 0]
    reclen = np.ascontiguousarray(head[:, 1:9]).view("<u8").reshape(-1).astype(np.int64)
    ch_id = np.ascontiguousarray(head[:, 9:11]).view("<u2").reshape(-1)
    stamp = np.ascontiguousarray(head[:, 15:23]).view("<u8").reshape(-1)
    if ((op != 0x05).any() or (ch_id != cid).any() or (stamp.astype(np.int64) != times).any()
            or (reclen < 22).any() or (offs + 9 + reclen > ends).any()):
        raise UnexpectedLayoutError("message records disagree with the index")
    return offs + 31, reclen - 22


def _scan_mcap(
    source: McapSource, roles: list[Role]
) -> tuple[dict[str, TopicData], dict[str, TopicCount]]:
    """`assemble.scan` of a standalone MCAP through its chunk and message indexes.

    Only where the summary accounts for every message (statistics, a chunk index per chunk,
    message indexes): the rows of a topic are then in the order `McapSource.messages` yields
    them, chunk by chunk as the summary lists them, records in chunk order.
    """
    import struct

    from mcap.reader import make_reader

    from mboreplay.ingest.mcapfile import ENCODINGS

    with source.file.open("rb") as f:
        summary = make_reader(f).get_summary()
        mm = mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
    try:
        if summary is None or summary.statistics is None or not summary.chunk_indexes:
            raise UnexpectedLayoutError("no statistics or no chunk index")
        stats = summary.statistics
        cis = summary.chunk_indexes
        if stats.chunk_count != len(cis) or any(not ci.message_index_offsets for ci in cis):
            raise UnexpectedLayoutError("the chunk or message indexes are incomplete")
        channels = {cid: ch for cid, ch in source.channels.items()
                    if ch.message_encoding in ENCODINGS and ch.topic in source.topics}
        entries: dict[int, list[tuple[int, np.ndarray]]] = {cid: [] for cid in channels}
        total = 0
        for number, ci in enumerate(cis):
            for cid, at in ci.message_index_offsets.items():
                op, _length, ch_id, rlen = struct.unpack_from("<BQHI", mm, at)
                if op != 0x07 or ch_id != cid or rlen % 16:
                    raise UnexpectedLayoutError(f"message index at byte {at}")
                arr = np.frombuffer(mm, _MCAP_ENTRY, rlen // 16, at + 15).copy()
                total += len(arr)
                if cid in entries:
                    entries[cid].append((number, arr))
        if total != stats.message_count:
            raise UnexpectedLayoutError(f"message indexes list {total} of "
                                        f"{stats.message_count} messages")
        counters: dict[str, TopicCount] = {name: TopicCount() for name in source.topics}
        for cid, parts in entries.items():
            if not parts:
                continue
            t = np.concatenate([a["log_time"] for _, a in parts]).astype(np.int64)
            tc = counters[channels[cid].topic]
            first, last = int(t.min()), int(t.max())
            if tc.count:
                first, last = min(first, tc.first), max(last, tc.last)
            tc.count, tc.first, tc.last = tc.count + len(t), first, last
        wanted = {r.topic for r in roles}
        # per topic: (chunk number, offset) of every message, sorted → its row
        where: dict[tuple[int, int], tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        log_ns: dict[str, np.ndarray] = {}
        for topic in wanted:
            ids = [cid for cid, ch in channels.items() if ch.topic == topic]
            keyed = [(cid, n, a) for cid in ids for n, a in entries[cid]]
            if not keyed:
                log_ns[topic] = np.zeros(0, np.int64)
                continue
            chunk_no = np.concatenate([np.full(len(a), n, np.int64) for _, n, a in keyed])
            offs = np.concatenate([a["offset"].astype(np.int64) for _, _, a in keyed])
            times = np.concatenate([a["log_time"].astype(np.int64) for _, _, a in keyed])
            order = np.lexsort((offs, chunk_no))
            rank = np.empty(len(order), np.int64)
            rank[order] = np.arange(len(order))
            log_ns[topic] = times[order]
            at = 0
            for cid, n, a in keyed:
                sl = slice(at, at + len(a))
                where[cid, n] = (offs[sl], times[sl], rank[sl])
                at += len(a)
        decoders = _decoders(source, roles, log_ns)
        by_chunk: dict[int, list[int]] = {}
        for cid, k in where:
            by_chunk.setdefault(k, []).append(cid)
        needed = sorted(by_chunk)
        sizes = [cis[k].uncompressed_size for k in needed]
        def decode(cid: int, buf: np.ndarray, in_run: list[tuple[int, int, int]]) -> None:
            """One channel's messages in a run of (chunk number, base, size)."""
            mine = [(where[cid, n], base, size) for n, base, size in in_run if (cid, n) in where]
            offs = np.concatenate([w[0] + base for w, base, _ in mine])
            times = np.concatenate([w[1] for w, _, _ in mine])
            rows = np.concatenate([w[2] for w, _, _ in mine])
            ends = np.repeat([base + size for _, base, size in mine],
                             [len(w[0]) for w, _, _ in mine]).astype(np.int64)
            starts, lengths = _mcap_spans(buf, offs, ends, cid, times)
            for _role, dec in decoders[channels[cid].topic]:
                dec.add_block(buf, starts, lengths, rows)

        with _Split() as split:
            for run, buf, bases in joined_runs(
                    lambda k: _mcap_chunk(mm, cis[k].chunk_start_offset), needed, sizes):
                in_run = list(zip(needed[run], bases, sizes[run], strict=True))
                split.run({cid: partial(decode, cid, buf, in_run)
                           for cid in sorted({c for n, _, _ in in_run for c in by_chunk[n]})})
                del buf
        data = {r.role: d.finish_block(log_ns[r.topic])
                for pairs in decoders.values() for r, d in pairs}
        return data, counters
    finally:
        with contextlib.suppress(BufferError):
            mm.close()

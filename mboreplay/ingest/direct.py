"""The fast path of ingestion: the roles' columns decoded straight from a container's bytes.

Where the general path (`assemble.scan`) walks every message in Python through a reader, this
one takes the messages' offsets and log times from the container's own index (a ROS 1 bag's
connection index records, `bagindex`), allocates each column once from the index's counts,
and fills it chunk by chunk with `columnar`'s vectorised decoding over fixed-layout fields.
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
from typing import TYPE_CHECKING

import numpy as np

from mboreplay.errors import LogFormatError
from mboreplay.ingest.bagindex import UnexpectedLayoutError, inflated, message_spans, read_index
from mboreplay.ingest.columnar import TopicData, TopicDecoder
from mboreplay.ingest.rosbag1 import Bag1Source
from mboreplay.ingest.source import TopicCount, reader_faults

if TYPE_CHECKING:
    from mboreplay.ingest.profiles import Role
    from mboreplay.ingest.source import Source

_log = logging.getLogger(__name__)


def scan_direct(
    source: Source, roles: list[Role]
) -> tuple[dict[str, TopicData], dict[str, TopicCount]] | None:
    """What `assemble.scan` returns, read from the index; None where this path does not apply."""
    if not isinstance(source, Bag1Source) or source.partial or source.repairs:
        return None
    faults: tuple[type[Exception], ...] = (UnexpectedLayoutError, LogFormatError,
                                           *reader_faults())
    try:
        return _scan_bag(source, roles)
    except faults as err:
        # damaged bytes the index does not show (a chunk that does not inflate, a length
        # past its chunk): the general path finds, reports and recovers them
        _log.info("%s: the general reader takes over (%s)", source.path, err)
        return None


def _scan_bag(
    source: Bag1Source, roles: list[Role]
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
        decoders: dict[str, list[tuple[Role, TopicDecoder]]] = {}
        for role in roles:
            info = source.topics[role.topic]
            dec = TopicDecoder(source.store, role.msgtype, info.cdr, role.specs, topic=role.topic,
                               expected=len(log_ns[role.topic]))
            decoders.setdefault(role.topic, []).append((role, dec))
        topic_of = {c.id: c.topic for c in conns if c.id in rows_of}
        done = dict.fromkeys(rows_of, 0)
        needed = [c for c in index.chunks if any(i in topic_of for i in c.entries)]
        for run, buf, bases in inflated(mm, needed):
            for conn in {i for c in run for i in c.entries if i in topic_of}:
                parts = [(c, b) for c, b in zip(run, bases, strict=True) if conn in c.entries]
                offsets = np.concatenate([c.entries[conn]["offset"].astype(np.int64) + b
                                          for c, b in parts])
                ends = np.concatenate([np.full(len(c.entries[conn]), b + c.size, np.int64)
                                       for c, b in parts])
                k = done[conn]
                done[conn] = k + len(offsets)
                t = times[conn][k : k + len(offsets)]
                starts, lengths = message_spans(buf, offsets, ends, conn, t)
                rows = rows_of[conn][k : k + len(offsets)]
                for _role, dec in decoders[topic_of[conn]]:
                    dec.add_block(buf, starts, lengths, rows)
            del buf
        data = {r.role: d.finish_block(log_ns[r.topic])
                for pairs in decoders.values() for r, d in pairs}
        return data, counters
    finally:
        with contextlib.suppress(BufferError):  # a view still alive: the GC closes it
            mm.close()

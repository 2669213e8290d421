"""ROS 1 bags (v2.0): opening, streaming, and the recovery scan of a cut-off bag.

A whole bag is read with rosbags' ROS 1 reader, through its index. A bag without an index
(cut off while recording) is read record by record, with rosbags' record parser
(`rosbags_internals`), up to the first record that is not whole. One of the containers behind
`Source` (see `containers`).
"""

from __future__ import annotations

import contextlib
import struct
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from mboreplay.errors import LogFormatError
from mboreplay.ingest.rosbags_internals import (
    RecordHeader,
    RecordType,
    normalize_msgtype,
    normalize_topic,
    read_header,
)
from mboreplay.ingest.source import (
    Hole,
    Message,
    Partial,
    ReaderSource,
    RecoveredSource,
    Repair,
    Source,
    TopicInfo,
    connection_topics,
    cut_off,
    hole_repairs,
    one_line,
    reader_faults,
)
from mboreplay.ingest.typestore import store_for, store_for_connections

if TYPE_CHECKING:
    from collections.abc import Iterator
    from pathlib import Path
    from typing import BinaryIO

    from rosbags.interfaces import Connection
    from rosbags.rosbag1 import Reader

    from mboreplay.ingest.bagindex import BagIndex

BAG_MAGIC = b"#ROSBAG V2.0\n"


def open_rosbag1(
    path: Path, allow_partial: bool, msg_dirs: list[Path], distro: str | None,
    *, own_index: bool = True,
) -> Source:
    """Open a ROS 1 bag; one that rosbags cannot open (no index) is scanned for whole records.

    With `own_index`, a plain indexed bag's index is read with numpy (`bagindex`), not by
    rosbags' reader, which then opens only if the messages are read through it.
    """
    from rosbags.rosbag1 import Reader, ReaderError

    if own_index:
        source = _indexed(path, allow_partial, msg_dirs, distro)
        if source is not None:
            return source
    reader = Reader(path)
    try:
        reader.open()
    except reader_faults(ReaderError) as err:
        with contextlib.suppress(*reader_faults(ReaderError)):
            reader.close()  # a reader that failed to open may hold the file
        return _scan(path, allow_partial, msg_dirs, distro, err)
    store, defs = store_for_connections("ros1", reader.connections, msg_dirs, distro)
    return Bag1Source(
        path=path,
        format="ros1-bag",
        topics=connection_topics(reader.connections, cdr=False, first_type=False),
        store=store,
        definitions=defs,
        allow_partial=allow_partial,
        size=path.stat().st_size,
        reader=reader,
    )


class _LazyReader:
    """rosbags' ROS 1 reader, opened on the first `messages` call (the index is read already)."""

    def __init__(self, path: Path, connections: list[Connection]) -> None:
        self.path = path
        self.connections = connections
        self._reader: Reader | None = None

    def messages(self) -> Iterator[tuple[Connection, int, bytes]]:
        """Every message, through rosbags' reader."""
        from rosbags.rosbag1 import Reader

        if self._reader is None:
            self._reader = Reader(self.path)
            self._reader.open()
        return self._reader.messages()

    @property
    def bio(self) -> BinaryIO | None:
        """The open reader's file (None before it opens)."""
        return self._reader.bio if self._reader is not None else None

    def close(self) -> None:
        """Close the reader if it opened."""
        if self._reader is not None:
            self._reader.close()


def _indexed(
    path: Path, allow_partial: bool, msg_dirs: list[Path], distro: str | None
) -> Bag1Source | None:
    """A plain indexed bag opened through its own index (None: anything else)."""
    import mmap

    from rosbags.interfaces import (
        Connection,
        ConnectionExtRosbag1,
        MessageDefinition,
        MessageDefinitionFormat,
    )

    from mboreplay.ingest.bagindex import UnexpectedLayoutError, read_index

    try:
        with path.open("rb") as f, mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as mm:
            index = read_index(mm)
        conns = []
        for rec in index.connections:  # as rosbags' reader builds them
            fields = {k: v.decode() for k, v in rec.fields.items()}
            latching = fields.get("latching")
            conns.append(Connection(
                rec.id, normalize_topic(rec.topic), normalize_msgtype(fields["type"]),
                MessageDefinition(MessageDefinitionFormat.MSG, fields["message_definition"]),
                fields["md5sum"], index.count(rec.id),
                ConnectionExtRosbag1(fields.get("callerid"),
                                     int(latching) if latching not in (None, "") else None),
                None))
    except (UnexpectedLayoutError, KeyError, ValueError, OSError, BufferError):
        return None
    store, defs = store_for_connections("ros1", conns, msg_dirs, distro)
    return Bag1Source(
        path=path,
        format="ros1-bag",
        topics=connection_topics(conns, cdr=False, first_type=False),
        store=store,
        definitions=defs,
        allow_partial=allow_partial,
        size=path.stat().st_size,
        reader=_LazyReader(path, conns),
        index=index,
    )


@dataclass(kw_only=True)
class Bag1Source(ReaderSource):
    """A ROS 1 bag read through its index (`index`: read with numpy; else by rosbags)."""

    reader: Reader | _LazyReader = field(repr=False)
    index: BagIndex | None = field(default=None, repr=False)

    def read_errors(self) -> tuple[type[Exception], ...]:
        """Rosbags' ReaderError, and the file and value errors of a damaged chunk."""
        from rosbags.rosbag1 import ReaderError

        return (ReaderError, OSError, ValueError)

    def offset(self) -> int:
        """Where the reader's file handle is."""
        from mboreplay.ingest.rosbags_internals import reader_offset

        if isinstance(self.reader, _LazyReader):
            bio = self.reader.bio
            return bio.tell() if bio else 0
        return reader_offset(self.reader)

    def recover(self, err: BaseException) -> Source:
        """The chunk-tolerant scan of the whole bag (see `_scan`)."""
        return _scan(self.path, self.allow_partial, [], None, err)


def _scan(
    path: Path,
    allow_partial: bool,
    msg_dirs: list[Path],
    distro: str | None,
    open_error: BaseException,
) -> Source:
    """Read a ROS 1 bag record by record, with rosbags' record parser, skipping damaged chunks.

    A chunk that does not decompress or parse costs its own messages (a `Repair` naming it,
    with the count and times from the index records after it); a record whose length runs
    past the file is skipped to the next chunk header found after it. A bag cut off while
    recording (no index) is read up to its first record that is not whole (`partial`).
    """
    scan = _BagScan(path.read_bytes())
    if not scan.data.startswith(BAG_MAGIC):
        head = scan.data[:16]
        raise LogFormatError(f"{path}: not a ROS 1 bag v2.0 (starts with {head!r})")
    scan.run()
    stop = scan.stop
    if stop is None and not scan.indexed:
        stop = (len(scan.data), f"no index at the end ({one_line(open_error)})")
    found = scan.messages()
    if stop is not None and (not allow_partial or not found):
        raise cut_off(path, stop[0], len(found), stop[1])
    topics: dict[str, TopicInfo] = {}
    for topic, msgtype, _ in scan.conns.values():
        topics.setdefault(topic, TopicInfo(topic, msgtype, None, cdr=False))
    if not topics:
        raise LogFormatError(f"{path}: no connection record of the bag is readable")
    embedded = [(t, "ros1msg", d) for _, t, d in scan.conns.values() if d]
    store, defs = store_for("ros1", embedded, len(scan.conns), msg_dirs, distro)
    partial = None
    if stop is not None:
        partial = Partial(offset=stop[0], messages_read=len(found), error=stop[1])
    return RecoveredSource(
        path=path,
        format="ros1-bag",
        topics=topics,
        store=store,
        definitions=defs,
        allow_partial=allow_partial,
        partial=partial,
        size=len(scan.data),
        found=found,
        repairs=scan.repairs(path),
    )


@dataclass
class _BagScan:
    """The state of one pass over a bag's records (see `_scan`)."""

    data: bytes
    conns: dict[int, tuple[str, str, str]] = field(default_factory=dict)
    raw: list[tuple[int, int, bytes]] = field(default_factory=list)
    holes: list[Hole] = field(default_factory=list)
    stop: tuple[int, str] | None = None
    indexed: bool = False  # the bag header points at an index inside the file
    chunks: int = 0  # chunk records seen
    chunk_count: int | None = None  # from the bag header

    def record(self, pos: int) -> tuple[RecordHeader, int, int] | str:
        """The header, data start and data end of the record at `pos`, or what is wrong."""
        import io

        from rosbags.rosbag1 import ReaderError

        size = len(self.data)
        if pos + 4 > size:
            return "record header ends early"
        (hlen,) = struct.unpack_from("<I", self.data, pos)
        if pos + 8 + hlen > size:
            return f"record header length {hlen} runs past the end of the file"
        try:
            header = read_header(io.BytesIO(self.data[pos : pos + 4 + hlen]))
            header.get_uint8("op")
        except reader_faults(ReaderError) as err:
            return f"bad record header ({one_line(err)})"
        (dlen,) = struct.unpack_from("<I", self.data, pos + 4 + hlen)
        start = pos + 8 + hlen
        return header, start, start + dlen

    def next_chunk(self, after: int) -> int | None:
        """The start of the first whole, well-formed chunk record after byte `after`."""
        size = len(self.data)
        at = after
        while True:
            i = self.data.find(b"op=\x05", at)
            if i < 0:
                return None
            for p in range(max(after, i - 4 - 256), i - 7):
                (hlen,) = struct.unpack_from("<I", self.data, p)
                if not (i + 4 <= p + 4 + hlen <= p + 4 + 512):
                    continue
                rec = self.record(p)
                if (not isinstance(rec, str) and rec[2] <= size
                        and rec[0].get_uint8("op") == RecordType.CHUNK):
                    return p
            at = i + 1

    def run(self) -> None:
        """Every record from the magic on (see `_scan`)."""
        from rosbags.rosbag1 import ReaderError

        size = len(self.data)
        pos = len(BAG_MAGIC)
        hole: Hole | None = None  # the damaged chunk the next index records describe
        while pos < size:
            rec = self.record(pos)
            if not isinstance(rec, str) and rec[2] > size:
                cut = self.cut_chunk(pos)
                if cut is not None:
                    self.stop = cut
                    return
                rec = f"record data ends at byte {rec[2]}, past the end of the file ({size})"
            if isinstance(rec, str):
                nxt = self.next_chunk(pos + 1)
                if nxt is None:
                    self.stop = (pos, rec)
                    return
                hole = Hole(None, pos, rec)
                self.holes.append(hole)
                pos = nxt
                continue
            header, start, end = rec
            body = self.data[start:end]
            try:
                op = header.get_uint8("op")
                if op == RecordType.CHUNK:
                    self.chunks += 1
                    hole = None
                    try:
                        self.chunk(header, body)
                    except reader_faults(ReaderError) as err:
                        hole = Hole(self.chunks, pos, one_line(err) or type(err).__name__)
                        self.holes.append(hole)
                elif op == RecordType.IDXDATA and hole is not None:
                    count = header.get_uint32("count")
                    for k in range(min(count, len(body) // 12)):
                        sec, nsec = struct.unpack_from("<II", body, 12 * k)
                        hole.add(sec * 1_000_000_000 + nsec)
                elif op == RecordType.BAGHEADER:
                    index_pos = header.get_uint64("index_pos")
                    self.indexed = 0 < index_pos <= size
                    self.chunk_count = header.get_uint32("chunk_count")
                else:
                    self.plain(header, body)
            except reader_faults(ReaderError):
                pass  # a damaged index or connection record outside a chunk: skipped
            pos = end

    def cut_chunk(self, pos: int) -> tuple[int, str] | None:
        """Where and why a chunk that the end of the file cuts short stops being whole.

        Its whole records are read. None: no chunk at `pos`, or more chunks follow it (its
        length is damaged, the file is not cut off).
        """
        from rosbags.rosbag1 import ReaderError

        rec = self.record_header_only(pos)
        if rec is None or rec[0].get_uint8("op") != RecordType.CHUNK:
            return None
        header, start = rec
        if self.next_chunk(pos + 1) is not None:
            return None
        body = self.data[start:]
        compression = header.get_string("compression")
        if compression != "none":
            # the whole records before the cut are kept; the cut is at the chunk
            with contextlib.suppress(*reader_faults(ReaderError)):
                self.records(_unchunk(compression, body))
            return (pos, "chunk data ends early")
        try:
            cut = self.records(body)
        except reader_faults(ReaderError) as err:
            return (pos, one_line(err))
        if cut is None:
            return (start + len(body), "chunk data ends early")
        return (start + cut[0], cut[1])

    def record_header_only(self, pos: int) -> tuple[RecordHeader, int] | None:
        """The header and data start of the record at `pos` when its header is whole."""
        rec = self.record(pos)
        if isinstance(rec, str):
            return None
        return rec[0], rec[1]

    def chunk(self, header: RecordHeader, body: bytes) -> None:
        """The records of one whole chunk; any damage raises (the chunk is then a hole)."""
        found = len(self.raw)
        cut = self.records(_unchunk(header.get_string("compression"), body))
        if cut is not None:
            del self.raw[found:]
            raise ValueError(f"{cut[1]} at byte {cut[0]} of its records")

    def records(self, buf: bytes) -> tuple[int, str] | None:
        """Read the records in `buf` (a chunk's) up to the first that is not whole.

        Returns where in `buf` that record starts and what is wrong, or None at its end.
        """
        import io

        pos = 0
        while pos < len(buf):
            if len(buf) - pos < 8:
                return (pos, "record header ends early")
            (hlen,) = struct.unpack_from("<I", buf, pos)
            if pos + 8 + hlen > len(buf):
                return (pos, "record header ends early")
            header = read_header(io.BytesIO(buf[pos : pos + 4 + hlen]))
            (dlen,) = struct.unpack_from("<I", buf, pos + 4 + hlen)
            start = pos + 8 + hlen
            if start + dlen > len(buf):
                return (pos, "record data ends early")
            self.plain(header, buf[start : start + dlen])
            pos = start + dlen
        return None

    def plain(self, header: RecordHeader, body: bytes) -> None:
        """A connection or message record."""
        import io

        op = header.get_uint8("op")
        if op == RecordType.CONNECTION:
            # The data of a connection record is a second header (topic, type, ...).
            hdr = read_header(io.BytesIO(struct.pack("<I", len(body)) + body))
            self.conns[header.get_uint32("conn")] = (
                normalize_topic(header.get_string("topic")),
                normalize_msgtype(hdr.get_string("type")),
                hdr.get_string("message_definition"),
            )
        elif op == RecordType.MSGDATA:
            self.raw.append((header.get_uint32("conn"), header.get_time("time"), body))

    def messages(self) -> list[Message]:
        """The messages read, in file order (those of connections never described dropped)."""
        return [(self.conns[c][0], t, d) for c, t, d in self.raw if c in self.conns]

    def repairs(self, path: Path) -> list[Repair]:
        """One repair per hole, its times from the log's first message."""
        return hole_repairs(path, self.holes, self.chunk_count, [t for _, t, _ in self.raw])


def _unchunk(compression: str, data: bytes) -> bytes:
    """A chunk's records, decompressed (bz2, lz4 or none)."""
    import bz2

    from lz4.frame import LZ4FrameDecompressor

    if compression == "bz2":
        return bz2.BZ2Decompressor().decompress(data)
    if compression == "lz4":
        return bytes(LZ4FrameDecompressor().decompress(data))
    if compression == "none":
        return data
    raise ValueError(f"unknown chunk compression {compression!r}")

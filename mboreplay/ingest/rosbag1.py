"""ROS 1 bags (v2.0): opening, streaming, and the recovery scan of a cut-off bag.

A whole bag is read with rosbags' ROS 1 reader, through its index. A bag without an index
(cut off while recording) is read record by record, with rosbags' record parser
(`rosbags_internals`), up to the first record that is not whole. One of the containers behind
`Source` (see `containers`).
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from mboreplay.errors import LogFormatError
from mboreplay.ingest.source import (
    Message,
    ReaderSource,
    RecoveredSource,
    Source,
    TopicInfo,
    connection_topics,
    cut_off,
)
from mboreplay.ingest.typestore import store_for, store_for_connections

if TYPE_CHECKING:
    from pathlib import Path

    from rosbags.rosbag1 import Reader

BAG_MAGIC = b"#ROSBAG V2.0\n"


def open_rosbag1(
    path: Path, allow_partial: bool, msg_dirs: list[Path], distro: str | None
) -> Source:
    """Open a ROS 1 bag; one that rosbags cannot open (no index) is scanned for whole records."""
    from rosbags.rosbag1 import Reader, ReaderError

    reader = Reader(path)
    try:
        reader.open()
    except ReaderError as err:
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


@dataclass(kw_only=True)
class Bag1Source(ReaderSource):
    """A ROS 1 bag that rosbags' reader opened, through its index."""

    reader: Reader = field(repr=False)

    def read_errors(self) -> tuple[type[Exception], ...]:
        """Rosbags' ReaderError, and the file and value errors of a damaged chunk."""
        from rosbags.rosbag1 import ReaderError

        return (ReaderError, OSError, ValueError)

    def offset(self) -> int:
        """Where the reader's file handle is."""
        from mboreplay.ingest.rosbags_internals import reader_offset

        return reader_offset(self.reader)


def _scan(
    path: Path,
    allow_partial: bool,
    msg_dirs: list[Path],
    distro: str | None,
    open_error: Exception,
) -> Source:
    """Read an unindexed (cut-off) ROS 1 bag record by record, with rosbags' record parser."""
    import bz2
    import io

    from lz4.frame import LZ4FrameDecompressor
    from rosbags.rosbag1 import ReaderError

    from mboreplay.ingest.rosbags_internals import (
        RecordType,
        normalize_msgtype,
        normalize_topic,
        read_header,
    )

    size = path.stat().st_size
    conns: dict[int, tuple[str, str, str]] = {}
    found: list[Message] = []
    stop: tuple[int, str] | None = None

    def unchunk(compression: str, data: bytes) -> bytes:
        if compression == "bz2":
            return bz2.BZ2Decompressor().decompress(data)
        if compression == "lz4":
            return LZ4FrameDecompressor().decompress(data)
        return data

    def parse_records(buf: io.BytesIO, base: int, exact: bool = True) -> tuple[int, str] | None:
        # `exact`: offsets in `buf` map to file offsets (base + pos); else report `base`, the
        # start of the compressed chunk that holds the records.
        while True:
            pos = buf.tell()
            where = base + pos if exact else base
            if not buf.read(1):
                return None
            buf.seek(pos)
            try:
                header = read_header(buf)
                (dlen,) = struct.unpack("<I", buf.read(4))
                start = buf.tell()
                data = buf.read(dlen)
                op = header.get_uint8("op")
                if op == RecordType.CHUNK:
                    # A chunk cut short still holds whole records before the cut.
                    compression = header.get_string("compression")
                    plain = compression == "none" and exact
                    try:
                        inner = unchunk(compression, data)
                    except (OSError, ValueError, RuntimeError, EOFError) as err:
                        return (where, f"chunk cannot be decompressed: {err}")
                    cut = parse_records(io.BytesIO(inner), base + start if plain else where, plain)
                    if cut is None and len(data) < dlen:
                        cut = (
                            base + start + len(data) if plain else where,
                            "chunk data ends early",
                        )
                    if cut is not None:
                        return cut
                    continue
                if len(data) < dlen:
                    return (where, "record data ends early")
                if op == RecordType.CONNECTION:
                    # The data of a connection record is a second header (topic, type, ...).
                    hdr = read_header(io.BytesIO(struct.pack("<I", dlen) + data))
                    conns[header.get_uint32("conn")] = (
                        normalize_topic(header.get_string("topic")),
                        normalize_msgtype(hdr.get_string("type")),
                        hdr.get_string("message_definition"),
                    )
                elif op == RecordType.MSGDATA:
                    conn = conns.get(header.get_uint32("conn"))
                    if conn is not None:
                        found.append((conn[0], header.get_time("time"), data))
            except (ReaderError, struct.error) as err:
                return (where, str(err))

    with path.open("rb") as f:
        magic = f.readline()
        if magic != BAG_MAGIC:
            raise LogFormatError(f"{path}: not a ROS 1 bag v2.0 (starts with {magic[:16]!r})")
        stop = parse_records(io.BytesIO(f.read()), len(magic))
    if stop is None:  # every record is whole: the file ends before its index
        stop = (size, f"no index at the end ({open_error})")
    if not allow_partial or not found:
        raise cut_off(path, stop[0], len(found), stop[1])
    topics: dict[str, TopicInfo] = {}
    for topic, msgtype, _ in conns.values():
        topics.setdefault(topic, TopicInfo(topic, msgtype, None, cdr=False))
    embedded = [(t, "ros1msg", d) for _, t, d in conns.values() if d]
    store, defs = store_for("ros1", embedded, len(conns), msg_dirs, distro)
    return RecoveredSource(
        path=path,
        format="ros1-bag",
        topics=topics,
        store=store,
        definitions=defs,
        allow_partial=allow_partial,
        partial={"offset": stop[0], "messages_read": len(found), "error": stop[1]},
        size=size,
        found=found,
    )

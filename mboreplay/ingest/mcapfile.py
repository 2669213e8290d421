"""MCAP files (ros1 and cdr message encodings): opening, streaming, and the recovery scan.

A whole file is read with the mcap reader, through its summary. A file without a summary (cut
off while recording) is read record by record, into a chunk that the file cuts short, up to the
first record that is not whole. Standalone `.mcap` logs open here; so does the data file of a
rosbag2 bag with MCAP storage when rosbags cannot open the bag (`rosbag2`). One of the
containers behind `Source` (see `containers`).
"""

from __future__ import annotations

import logging
import struct
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from mboreplay.errors import LogFormatError, MessageTypeError
from mboreplay.ingest.source import (
    Hole,
    Message,
    Partial,
    RecoveredSource,
    Repair,
    Source,
    TopicInfo,
    cut_off,
    hole_repairs,
    index_mismatch,
    one_line,
    reader_faults,
    unseen,
)
from mboreplay.ingest.typestore import ros2_name, store_for

if TYPE_CHECKING:
    from collections.abc import Iterator
    from pathlib import Path

_log = logging.getLogger(__name__)

MCAP_MAGIC = b"\x89MCAP0\r\n"
#: The message encodings read: ROS 1 and CDR (ROS 2). Channels in others are skipped.
ENCODINGS = ("ros1", "cdr")


def open_mcap(
    path: Path,
    allow_partial: bool,
    msg_dirs: list[Path],
    distro: str | None,
    fmt: str | None,
) -> Source:
    """Open an MCAP file; one without a summary (cut off) is scanned for whole records.

    `fmt` names the format in the Source (default "mcap-ros1" or "mcap-ros2").
    """
    from mcap.exceptions import McapError
    from mcap.reader import make_reader

    size = path.stat().st_size
    summary = None
    with path.open("rb") as f:
        f.seek(max(size - len(MCAP_MAGIC), 0))
        whole = f.read() == MCAP_MAGIC  # a cut-off file lacks the closing magic
        f.seek(0)
        try:
            summary = make_reader(f).get_summary() if whole else None
        except reader_faults(McapError):
            summary = None
    found: list[Message] = []
    stop: tuple[int, str] | None = None
    repairs: list[Repair] = []
    if summary is not None:
        channels = summary.channels
        schemas = summary.schemas
        counts = summary.statistics.channel_message_counts if summary.statistics else {}
    else:
        channels, schemas, found, stop, repairs = _scan(path)
        counts = {}
        if stop is not None and (not allow_partial or not found):
            raise cut_off(path, stop[0], len(found), stop[1])
    if summary is not None and (not channels or any(
            c.schema_id and c.schema_id not in schemas for c in channels.values())):
        # Every summary record is optional: the definitions are then in the data section.
        channels, schemas = _definitions(path, channels, schemas)
        summary.channels.update(channels)
        summary.schemas.update(schemas)
        _log.info("%s: the summary lacks channels or schemas; read them from the data section"
                  " (a pass over every chunk)", path)
    encodings = {c.message_encoding for c in channels.values()}
    ros1 = "ros1" in encodings
    topics: dict[str, TopicInfo] = {}
    undecodable: dict[str, TopicInfo] = {}
    embedded = []
    for cid, ch in channels.items():
        schema = schemas.get(ch.schema_id)
        if ch.message_encoding not in ENCODINGS:
            name = schema.name if schema else "unknown"
            other = undecodable.setdefault(ch.topic, TopicInfo(
                ch.topic, name, 0, cdr=False, encoding=ch.message_encoding))
            other.count = None if not counts else (other.count or 0) + counts.get(cid, 0)
            continue
        msgtype = ros2_name(schema.name) if schema else "unknown"
        ti = topics.setdefault(ch.topic, TopicInfo(ch.topic, msgtype, 0, cdr=not ros1,
                                                   encoding=ch.message_encoding))
        ti.count = None if summary is None else (ti.count or 0) + counts.get(cid, 0)
        if schema is not None and schema.data:
            embedded.append((msgtype, schema.encoding, schema.data.decode("utf-8", "replace")))
    store, defs = store_for("ros1" if ros1 else "ros2", embedded, len(topics), msg_dirs, distro)
    name = fmt or ("mcap-ros1" if ros1 else "mcap-ros2")
    if summary is None:
        partial: Partial | None = None
        if stop is not None:
            partial = {"offset": stop[0], "messages_read": len(found), "error": stop[1]}
        return RecoveredSource(
            path=path,
            format=name,
            topics=topics,
            store=store,
            definitions=defs,
            allow_partial=allow_partial,
            partial=partial,
            size=size,
            found=found,
            repairs=repairs,
            undecodable=undecodable,
        )
    return McapSource(
        path=path,
        format=name,
        topics=topics,
        store=store,
        definitions=defs,
        allow_partial=allow_partial,
        size=size,
        file=path,
        expected=sum(t.count or 0 for t in topics.values()) if summary.statistics else None,
        undecodable=undecodable,
        channels=dict(channels),
        schemas=dict(schemas),
    )


def refuse_undecodable(source: Source) -> None:
    """Raise for an MCAP whose channels are all in encodings no reader here decodes, or none.

    Listing such a file's topics (`containers.survey`) is fine; ingesting it is not.
    """
    if source.topics:
        return
    if source.undecodable:
        encodings = sorted({t.encoding for t in source.undecodable.values()})
        raise LogFormatError(
            f"{source.path}: MCAP with message encoding {', '.join(encodings)};"
            " only ros1 and cdr (ROS 2) are supported"
        )
    raise MessageTypeError(f"{source.path}: the MCAP file has no channels")


def _definitions(
    path: Path, channels: dict[int, Any], schemas: dict[int, Any]
) -> tuple[dict[int, Any], dict[int, Any]]:
    """`channels` and `schemas` completed from the data section's records (chunks included).

    For a whole file whose summary omits them; messages are skipped by their length, never
    decoded. A record that does not parse ends the walk (the message pass then reports it).
    """
    import io
    import mmap

    import lz4.frame
    import zstandard
    from mcap.data_stream import ReadDataStream
    from mcap.opcode import Opcode
    from mcap.records import Channel, Schema

    found_channels = dict(channels)
    found_schemas = dict(schemas)

    def records(buf: Any, pos: int, end: int, top: bool) -> None:
        while pos + 9 <= end:
            op, length = struct.unpack_from("<BQ", buf, pos)
            body_at = pos + 9
            if body_at + length > end or (top and op == Opcode.FOOTER):
                return
            if op == Opcode.SCHEMA:
                schema = Schema.read(ReadDataStream(io.BytesIO(buf[body_at:body_at + length])))
                found_schemas.setdefault(schema.id, schema)
            elif op == Opcode.CHANNEL:
                channel = Channel.read(ReadDataStream(io.BytesIO(buf[body_at:body_at + length])))
                found_channels.setdefault(channel.id, channel)
            elif op == Opcode.CHUNK and top:
                (clen,) = struct.unpack_from("<I", buf, body_at + 28)
                compression = bytes(buf[body_at + 32:body_at + 32 + clen]).decode()
                (rlen,) = struct.unpack_from("<Q", buf, body_at + 32 + clen)
                start = body_at + 40 + clen
                data = buf[start:start + rlen]
                if compression == "zstd":
                    data = zstandard.ZstdDecompressor().decompressobj().decompress(data)
                elif compression == "lz4":
                    data = lz4.frame.decompress(data)
                elif compression:
                    return
                records(data, 0, len(data), False)
            elif op == Opcode.DATA_END and top:
                return
            pos = body_at + length

    with path.open("rb") as f, mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as mm:
        try:
            records(mm, len(MCAP_MAGIC), len(mm), True)
        except reader_faults() as err:
            _log.info("%s: reading definitions from the data section stopped: %s", path, err)
    return found_channels, found_schemas


@dataclass(kw_only=True)
class McapSource(Source):
    """An MCAP file with a summary; streams its ros1/cdr messages in file order.

    `file` is the MCAP file; `path` is what was opened (the file, or a rosbag2 bag holding it).
    """

    file: Path
    expected: int | None = None  # the ros1/cdr messages the summary's statistics count
    #: every channel and schema, from the summary or, where it omits them, the data section
    channels: dict[int, Any] = field(default_factory=dict, repr=False)
    schemas: dict[int, Any] = field(default_factory=dict, repr=False)

    def messages(self) -> Iterator[Message]:
        """Every message; a reader that fails part-way hands over to the recovery scan.

        The scan yields the messages the reader had not yet yielded (matched by topic and
        time); a cut it finds is reported as `Source.stopped` does.
        """
        from collections import Counter

        from mcap.exceptions import McapError
        from mcap.reader import make_reader

        count = 0
        failed = False
        seen: Counter[tuple[str, int]] = Counter()
        with self.file.open("rb") as f:
            reader = make_reader(f, validate_crcs=True)  # a damaged chunk fails its CRC
            try:
                summary = reader.get_summary()
                if summary is not None:  # what the summary omits, from the data section
                    summary.channels.update(self.channels)
                    summary.schemas.update(self.schemas)
                for _schema, channel, message in reader.iter_messages(log_time_order=False):
                    if channel.message_encoding not in ENCODINGS:
                        continue
                    count += 1
                    seen[channel.topic, message.log_time] += 1
                    yield channel.topic, message.log_time, message.data
            except reader_faults(McapError):
                failed = True
        mismatch = not failed and self.expected is not None and count != self.expected
        if failed or mismatch:
            # The summary was whole but a chunk is not: the chunk-tolerant scan reads the rest.
            _, _, found, stop, self.repairs = _scan(self.file)
            if mismatch and self.expected is not None:
                text = index_mismatch(self.file, count, self.expected)
                self.repairs.insert(0, Repair(text=text, start_ns=None, end_ns=None))
            yield from unseen(found, seen)
            if stop is not None:
                self.stopped(stop[0], len(found), stop[1], file=self.file)


def _next_chunk(buf: Any, after: int) -> int | None:
    """The start of the first whole, well-formed chunk record after byte `after`."""
    size = len(buf)
    at = after
    while True:
        p = buf.find(b"\x06", at)
        if p < 0 or p + 9 + 40 > size:
            return None
        at = p + 1
        (length,) = struct.unpack_from("<Q", buf, p + 1)
        if p + 9 + length > size or length < 40:
            continue
        (clen,) = struct.unpack_from("<I", buf, p + 9 + 28)
        if clen > 8 or p + 9 + 40 + clen > size:
            continue
        if bytes(buf[p + 9 + 32 : p + 9 + 32 + clen]) not in (b"", b"zstd", b"lz4"):
            continue
        (rlen,) = struct.unpack_from("<Q", buf, p + 9 + 32 + clen)
        if 40 + clen + rlen == length:
            return p


def _scan(
    path: Path,
) -> tuple[
    dict[int, Any], dict[int, Any], list[Message], tuple[int, str] | None, list[Repair]
]:
    """Channels, schemas and messages of an MCAP file, record by record, past damaged chunks.

    Reads into a chunk that the file cuts short. A chunk that does not decompress or parse
    costs its own messages (a `Repair` with the chunk's times and the count of its message
    indexes); a record whose length runs past the file is skipped to the next chunk found.
    Returns also where and why reading stopped (the file is cut off), or None when the
    records end with the footer and the magic.
    """
    import io
    import mmap
    import zlib

    import lz4.frame
    import zstandard
    from mcap.data_stream import ReadDataStream
    from mcap.exceptions import McapError
    from mcap.opcode import Opcode
    from mcap.records import Channel, Schema
    from mcap.records import Message as McapMessage

    channels: dict[int, Any] = {}
    schemas: dict[int, Any] = {}
    raw: list[tuple[int, int, bytes]] = []  # channel id, log time (ns), data
    holes: list[Hole] = []
    ended: int | None = None  # where the footer record ends
    chunks = 0
    chunk_count: int | None = None
    faults = reader_faults(McapError, UnicodeDecodeError, zstandard.ZstdError)

    def chunk(
        body: Any, length: int, base: int, where: int, exact: bool
    ) -> tuple[int, str] | None:
        # message start/end time, uncompressed size, crc, compression, records length, records
        try:
            (clen,) = struct.unpack_from("<I", body, 28)
            compression = bytes(body[32 : 32 + clen]).decode()
            (rlen,) = struct.unpack_from("<Q", body, 32 + clen)
        except (struct.error, UnicodeDecodeError):
            return (where, "chunk header ends early")
        if rlen > length:
            return (where, f"chunk records length {rlen} runs past the chunk")
        records = body[40 + clen : 40 + clen + rlen]
        plain = compression == "" and exact
        try:
            if compression == "":
                inner = records
            elif compression == "zstd":
                inner = zstandard.ZstdDecompressor().decompressobj().decompress(records)
            elif compression == "lz4":
                inner = lz4.frame.LZ4FrameDecompressor().decompress(records)
            else:
                return (where, f"unsupported chunk compression {compression!r}")
        except faults as err:
            return (where, f"chunk cannot be decompressed: {one_line(err)}")
        (crc,) = struct.unpack_from("<I", body, 24)
        if crc and len(body) == length and zlib.crc32(inner) != crc:
            return (where, "the chunk's CRC does not match its records")
        cut = parse(inner, 0, base + 40 + clen if plain else where, plain)
        if cut is None and len(body) < length:
            cut = (base + len(body) if plain else where, "chunk ends early")
        return cut

    def kind(op: int) -> str:
        try:
            return Opcode(op).name.lower()
        except ValueError:
            return f"opcode {op:#04x}"

    def read(op: int, body: Any, length: int) -> None:
        stream = ReadDataStream(io.BytesIO(body))
        if op == Opcode.SCHEMA:
            schema = Schema.read(stream)
            schemas[schema.id] = schema
        elif op == Opcode.CHANNEL:
            channel = Channel.read(stream)
            channels[channel.id] = channel
        else:
            msg = McapMessage.read(stream, length)
            # resolved at the end: a channel may be described after its first message when
            # chunks are out of order, or only in the summary
            raw.append((msg.channel_id, msg.log_time, msg.data))

    def parse(buf: Any, pos: int, base: int, exact: bool) -> tuple[int, str] | None:
        # `exact`: offsets in `buf` are file offsets minus `base`; else report `base`, the
        # start of the compressed chunk that holds the records.
        nonlocal ended
        while pos < len(buf):
            where = base + pos if exact else base
            if len(buf) - pos < 9:
                return (where, "record header ends early")
            op, length = struct.unpack_from("<BQ", buf, pos)
            body = buf[pos + 9 : pos + 9 + length]
            if op == Opcode.CHUNK:
                cut = chunk(body, length, base + pos + 9, where, exact)
                if cut is not None:
                    return cut
            elif len(body) < length:
                return (where, f"{kind(op)} record ends early")
            elif op == Opcode.FOOTER:
                ended = base + pos + 9 + length
                return None
            elif op in (Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE):
                try:
                    read(op, body, length)
                except faults as err:
                    return (where, f"bad {kind(op)} record: {one_line(err)}")
            pos += 9 + length
        return None

    def top(buf: Any) -> tuple[int, str] | None:
        # The records of the file: a damaged chunk or record that fits in the file is a hole,
        # one that runs past the end a cut unless a whole chunk follows it.
        nonlocal ended, chunks, chunk_count
        pos = len(MCAP_MAGIC)
        size = len(buf)
        hole: Hole | None = None  # the damaged chunk the next message indexes describe
        while pos < size:
            if size - pos < 9:
                return (pos, "record header ends early")
            op, length = struct.unpack_from("<BQ", buf, pos)
            end = pos + 9 + length
            if end > size:
                nxt = _next_chunk(buf, pos + 1)
                if nxt is None:
                    if op == Opcode.CHUNK:
                        return chunk(buf[pos + 9 : end], length, pos + 9, pos, True)
                    return (pos, f"{kind(op)} record ends early")
                hole = Hole(None, pos, f"{kind(op)} record length {length} runs past the file")
                holes.append(hole)
                pos = nxt
                continue
            body = buf[pos + 9 : end]
            if op == Opcode.CHUNK:
                chunks += 1
                before = len(raw)
                hole = None
                cut = chunk(body, length, pos + 9, pos, True)
                if cut is not None:
                    del raw[before:]
                    hole = Hole(chunks, pos, cut[1])
                    if length >= 16:
                        hole.start_ns, hole.end_ns = struct.unpack_from("<QQ", body, 0)
                    holes.append(hole)
            elif op == Opcode.MESSAGE_INDEX and hole is not None and length >= 6:
                (rlen,) = struct.unpack_from("<I", body, 2)
                hole.count = (hole.count or 0) + min(rlen, length - 6) // 16
            elif op == Opcode.FOOTER:
                ended = end
                return None
            elif op == Opcode.STATISTICS and length >= 26:
                (chunk_count,) = struct.unpack_from("<I", body, 22)
            elif op in (Opcode.SCHEMA, Opcode.CHANNEL, Opcode.MESSAGE):
                try:
                    read(op, body, length)
                except faults as err:
                    holes.append(Hole(None, pos, f"bad {kind(op)} record: {one_line(err)}",
                                       count=1 if op == Opcode.MESSAGE else 0))
            pos = end
        return None

    with path.open("rb") as f, mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as mm:
        if mm[: len(MCAP_MAGIC)] != MCAP_MAGIC:
            raise LogFormatError(f"{path}: not an MCAP file; it starts with {mm[:12]!r}")
        stop = top(mm)
        footer_end: int | None = ended  # set by `top`
        if stop is None and footer_end is None:
            stop = (len(mm), "the file ends before the MCAP footer")
        elif (
            stop is None
            and footer_end is not None
            and mm[footer_end : footer_end + len(MCAP_MAGIC)] != MCAP_MAGIC
        ):
            stop = (footer_end, "the file ends without the closing MCAP magic")
    found: list[Message] = [
        (channels[c].topic, t, d) for c, t, d in raw
        if c in channels and channels[c].message_encoding in ENCODINGS
    ]
    times = [t for _, t, _ in found]
    repairs = hole_repairs(path, holes, chunk_count, times)
    return channels, schemas, found, stop, repairs

"""Raw message sources: one class per container format, all yielding (topic, log_ns, raw).

Parsing is left to rosbags (ROS 1 bags, rosbag2 directories), mcap (standalone MCAP) and the
standard library's sqlite3. A cut-off file is reported with where reading stopped and how many
whole messages came before; with `allow_partial` those messages are yielded and the cut is
recorded in `Source.partial`.
"""

from __future__ import annotations

import sqlite3
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import yaml

from mboreplay.errors import LogFormatError, MessageTypeError, TruncatedLogError
from mboreplay.ingest.typestore import make_store, ros2_name

if TYPE_CHECKING:
    from collections.abc import Iterable, Iterator

    from rosbags.typesys.store import Typestore

MCAP_MAGIC = b"\x89MCAP0\r\n"
BAG_MAGIC = b"#ROSBAG V2.0\n"
SQLITE_MAGIC = b"SQLite format 3\x00"


@dataclass
class TopicInfo:
    """One topic as the container describes it."""

    name: str
    msgtype: str
    count: int | None  # from the container's index; None where it keeps none
    cdr: bool


@dataclass
class Source:
    """An open log: its topics, a type store that decodes them, and a raw message stream."""

    path: Path
    format: str
    topics: dict[str, TopicInfo]
    store: Typestore
    definitions: str  # "embedded", "fallback" or "mixed"
    allow_partial: bool = False
    partial: dict[str, Any] | None = None
    size: int = 0
    _messages: Any = field(default=None, repr=False)

    def messages(self) -> Iterator[tuple[str, int, bytes]]:
        """Every message, as (topic, log time ns, serialized bytes), in file order."""
        return self._messages()


def _line(err: object) -> str:
    """An error's text on one line (YAML and SQLite errors span several)."""
    return " ".join(str(err).split())


def _cut(path: Path, offset: int, count: int, err: object) -> TruncatedLogError:
    hint = "--allow-partial reads those messages" if count else "nothing before it is readable"
    return TruncatedLogError(
        f"{path}: the log is cut off or corrupt at byte {offset} after {count} whole messages"
        f" ({_line(err)}); {hint}",
        offset=offset,
        messages_read=count,
    )


def _store(
    flavor: str,
    embedded: list[tuple[str, str, str]],
    n_topics: int,
    msg_dirs: Iterable[Path],
    distro: str | None,
) -> tuple[Typestore, str]:
    store = make_store(flavor, distro=distro, msg_dirs=msg_dirs, embedded=embedded)  # type: ignore[arg-type]
    if not embedded:
        return store, "fallback"
    return store, "embedded" if len(embedded) >= n_topics else "mixed"


def _rosbags_msgdef(conn: Any, flavor: str) -> tuple[str, str, str] | None:
    from rosbags.interfaces import MessageDefinitionFormat

    fmt = conn.msgdef.format
    if fmt == MessageDefinitionFormat.MSG and conn.msgdef.data:
        return (conn.msgtype, "ros1msg" if flavor == "ros1" else "ros2msg", conn.msgdef.data)
    if fmt == MessageDefinitionFormat.IDL and conn.msgdef.data:
        return (conn.msgtype, "ros2idl", conn.msgdef.data)
    return None


def detect(path: Path) -> str:
    """The container format of `path`, or a LogFormatError that says what it is instead."""
    if not path.exists():
        raise LogFormatError(f"{path}: no such file or directory")
    if path.is_dir():
        if (path / "metadata.yaml").is_file():
            return "rosbag2"
        entries = sorted(p.name for p in path.iterdir())[:8]
        raise LogFormatError(
            f"{path}: a directory that is not a rosbag2 bag (no metadata.yaml); it holds "
            + (", ".join(entries) if entries else "nothing")
        )
    size = path.stat().st_size
    if size == 0:
        raise LogFormatError(f"{path}: the file is empty (0 bytes)")
    with path.open("rb") as f:
        head = f.read(16)
    if head.startswith(BAG_MAGIC[:9]):
        return "bag"
    if head.startswith(MCAP_MAGIC):
        return "mcap"
    if head.startswith(SQLITE_MAGIC):
        raise LogFormatError(
            f"{path}: an SQLite file, not a bag; open the rosbag2 directory that holds it"
            " and its metadata.yaml"
        )
    if path.suffix.lower() in (".csv", ".txt", ".tsv"):
        return "csv"
    raise LogFormatError(
        f"{path}: not a log (not a ROS 1 bag, rosbag2 directory, MCAP or CSV file);"
        f" it starts with {head[:12]!r} ({size} bytes)"
    )


def open_source(
    path: Path,
    *,
    allow_partial: bool = False,
    msg_dirs: Iterable[Path] = (),
    distro: str | None = None,
) -> Source:
    """Open a bag, rosbag2 directory or MCAP file for raw reading."""
    kind = detect(path)
    msg_dirs = list(msg_dirs)
    if kind == "bag":
        return _open_bag1(path, allow_partial, msg_dirs, distro)
    if kind == "rosbag2":
        return _open_bag2(path, allow_partial, msg_dirs, distro)
    if kind == "mcap":
        return _open_mcap(path, allow_partial, msg_dirs, distro, fmt=None)
    raise LogFormatError(f"{path}: a {kind} file has no topics")


# --- ROS 1 bags -------------------------------------------------------------------------


def _open_bag1(path: Path, allow_partial: bool, msg_dirs: list[Path], distro: str | None) -> Source:
    from rosbags.rosbag1 import Reader, ReaderError

    reader = Reader(path)
    try:
        reader.open()
    except ReaderError as err:
        return _scan_bag1(path, allow_partial, msg_dirs, distro, err)
    conns = reader.connections
    topics = {c.topic: TopicInfo(c.topic, c.msgtype, 0, cdr=False) for c in conns}
    for c in conns:
        topics[c.topic].count = (topics[c.topic].count or 0) + c.msgcount
    embedded = [d for c in conns if (d := _rosbags_msgdef(c, "ros1"))]
    store, defs = _store("ros1", embedded, len(conns), msg_dirs, distro)
    source = Source(path, "ros1-bag", topics, store, defs, allow_partial, size=path.stat().st_size)

    def messages() -> Iterator[tuple[str, int, bytes]]:
        count = 0
        try:
            for conn, t_ns, raw in reader.messages():
                count += 1
                yield conn.topic, t_ns, raw
        except (ReaderError, OSError, ValueError) as err:
            offset = reader.bio.tell() if reader.bio else 0
            if not allow_partial:
                raise _cut(path, offset, count, err) from None
            source.partial = {"offset": offset, "messages_read": count, "error": str(err)}
        finally:
            reader.close()

    source._messages = messages
    return source


def _scan_bag1(
    path: Path,
    allow_partial: bool,
    msg_dirs: list[Path],
    distro: str | None,
    open_error: Exception,
) -> Source:
    """Read an unindexed (cut-off) ROS 1 bag record by record, with rosbags' record parser."""
    import bz2
    import io
    import struct

    from lz4.frame import LZ4FrameDecompressor
    from rosbags.rosbag1.reader import Header, ReaderError, RecordType, normalize
    from rosbags.typesys.msg import normalize_msgtype

    size = path.stat().st_size
    conns: dict[int, tuple[str, str, str]] = {}
    found: list[tuple[str, int, bytes]] = []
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
                header = Header.read(buf)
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
                    hdr = Header.read(io.BytesIO(struct.pack("<I", dlen) + data))
                    conns[header.get_uint32("conn")] = (
                        normalize(header.get_string("topic")),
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
        raise _cut(path, stop[0], len(found), stop[1])
    topics: dict[str, TopicInfo] = {}
    for topic, msgtype, _ in conns.values():
        topics.setdefault(topic, TopicInfo(topic, msgtype, None, cdr=False))
    embedded = [(t, "ros1msg", d) for _, t, d in conns.values() if d]
    store, defs = _store("ros1", embedded, len(conns), msg_dirs, distro)
    source = Source(path, "ros1-bag", topics, store, defs, allow_partial, size=size)
    source.partial = {"offset": stop[0], "messages_read": len(found), "error": stop[1]}
    source._messages = lambda: iter(found)
    return source


# --- rosbag2 ----------------------------------------------------------------------------


def _open_bag2(path: Path, allow_partial: bool, msg_dirs: list[Path], distro: str | None) -> Source:
    from rosbags.rosbag2 import Reader, ReaderError

    try:
        meta = yaml.safe_load((path / "metadata.yaml").read_text(encoding="utf-8"))
        info = meta["rosbag2_bagfile_information"]
        storage = info.get("storage_identifier", "sqlite3")
        files = [path / p for p in info.get("relative_file_paths", [])]
    except (yaml.YAMLError, KeyError, TypeError) as err:
        raise LogFormatError(
            f"{path}/metadata.yaml: not a rosbag2 metadata file ({_line(err)})"
        ) from None
    reader = Reader(path)
    try:
        if storage == "sqlite3" and len(files) == 1 and files[0].is_file():
            _check_sqlite_size(files[0])
        reader.open()
    except ReaderError as err:
        source = None
        if storage == "mcap" and len(files) == 1 and files[0].is_file():
            source = _open_mcap(files[0], allow_partial, msg_dirs, distro, fmt="rosbag2-mcap")
            source.path = path
        if storage == "sqlite3" and len(files) == 1 and files[0].is_file():
            source = _scan_sqlite(path, files[0], allow_partial, msg_dirs, distro, err)
        if source is None:
            raise LogFormatError(f"{path}: rosbag2 bag cannot be read: {_line(err)}") from None
        if str(info.get("compression_mode") or "").lower() == "message":
            _decompress_messages(source)
        return source
    conns = reader.connections
    topics: dict[str, TopicInfo] = {}
    for c in conns:
        ti = topics.setdefault(c.topic, TopicInfo(c.topic, c.msgtype, 0, cdr=True))
        ti.count = (ti.count or 0) + c.msgcount
    embedded = [d for c in conns if (d := _rosbags_msgdef(c, "ros2"))]
    store, defs = _store("ros2", embedded, len(conns), msg_dirs, distro)
    size = sum(p.stat().st_size for p in files if p.is_file())
    source = Source(path, f"rosbag2-{storage}", topics, store, defs, allow_partial, size=size)

    def messages() -> Iterator[tuple[str, int, bytes]]:
        count = 0
        try:
            for conn, t_ns, raw in reader.messages():
                count += 1
                yield conn.topic, t_ns, raw
        except (ReaderError, sqlite3.DatabaseError, OSError, ValueError) as err:
            if not allow_partial:
                raise _cut(path, 0, count, err) from None
            source.partial = {"offset": None, "messages_read": count, "error": str(err)}
        finally:
            reader.close()

    source._messages = messages
    return source


def _decompress_messages(source: Source) -> None:
    """Undo rosbag2's per-message zstd compression, as rosbags' reader does."""
    import zstandard

    raw_messages = source._messages

    def messages() -> Iterator[tuple[str, int, bytes]]:
        for topic, t_ns, raw in raw_messages():
            yield topic, t_ns, zstandard.ZstdDecompressor().decompressobj().decompress(raw)

    source._messages = messages


def _check_sqlite_size(db: Path) -> None:
    """Raise ReaderError when the database file is shorter than its header says.

    SQLite itself reads a last page that the file cuts short as if its end were zeros.
    """
    from rosbags.rosbag2 import ReaderError

    size = db.stat().st_size
    with db.open("rb") as f:
        head = f.read(100)
    if len(head) < 100 or not head.startswith(SQLITE_MAGIC):
        return
    page = int.from_bytes(head[16:18], "big")
    page = 65536 if page == 1 else page
    pages = int.from_bytes(head[28:32], "big")
    counted = head[24:28] == head[92:96] and pages > 0  # the header's page count is valid
    if page and (size % page or (counted and pages * page > size)):
        raise ReaderError(
            f"the database ends at byte {size}, inside page {size // page + 1} of"
            f" {pages if counted else '?'} ({page}-byte pages)"
        )


def _scan_sqlite(
    path: Path,
    db: Path,
    allow_partial: bool,
    msg_dirs: list[Path],
    distro: str | None,
    open_error: Exception,
) -> Source:
    """Read what sqlite3 can still read of a damaged rosbag2 database, in id order.

    Only the database's whole pages are read (from a copy in memory): SQLite fills a page
    that the file cuts short with zeros, and rows on it would decode as wrong data.
    """
    found: list[tuple[str, int, bytes]] = []
    topics: dict[str, TopicInfo] = {}
    embedded: list[tuple[str, str, str]] = []
    error = str(open_error)
    size = db.stat().st_size
    data = db.read_bytes()
    if not data.startswith(SQLITE_MAGIC):
        raise LogFormatError(
            f"{db}: not an SQLite database; it starts with {data[:12]!r} ({size} bytes)"
        )
    page = int.from_bytes(data[16:18], "big")
    page = 65536 if page == 1 else page
    whole = data[: size // page * page] if page else b""
    if not whole:
        raise _cut(db, size, 0, "the file ends inside its first page")
    con = sqlite3.connect(":memory:")
    try:
        con.deserialize(whole)
        # The header of a cut-off database still counts the lost pages, and SQLite calls such
        # a file malformed unless it may trust the file size; on a copy in memory this pragma
        # changes nothing but that.
        con.execute("PRAGMA writable_schema=ON")
        ids = {}
        for tid, name, msgtype in con.execute("SELECT id, name, type FROM topics"):
            ids[tid] = name
            topics[name] = TopicInfo(name, ros2_name(msgtype), None, cdr=True)
        tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master")}
        if "message_definitions" in tables:
            for name, encoding, text in con.execute(
                "SELECT topic_type, encoding, encoded_message_definition FROM message_definitions"
            ):
                if text and encoding in ("ros2msg", "ros2idl"):
                    embedded.append((name, encoding, text))
        for tid, t_ns, raw in con.execute(
            "SELECT topic_id, timestamp, data FROM messages ORDER BY id"
        ):
            found.append((ids[tid], int(t_ns), bytes(raw)))
    except (sqlite3.Error, KeyError, TypeError) as err:
        error = str(err) or type(err).__name__
    finally:
        con.close()
    if not allow_partial or not found:
        raise _cut(db, size, len(found), error)
    store, defs = _store("ros2", embedded, len(topics), msg_dirs, distro)
    source = Source(path, "rosbag2-sqlite3", topics, store, defs, allow_partial, size=size)
    source.partial = {"offset": size, "messages_read": len(found), "error": error}
    source._messages = lambda: iter(found)
    return source


# --- MCAP -------------------------------------------------------------------------------


def _open_mcap(
    path: Path,
    allow_partial: bool,
    msg_dirs: list[Path],
    distro: str | None,
    fmt: str | None,
) -> Source:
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
        except (McapError, EOFError, ValueError, OSError, struct.error):
            summary = None
    found: list[tuple[str, int, bytes]] = []
    stop: tuple[int, str] | None = None
    if summary is not None:
        channels = summary.channels
        schemas = summary.schemas
        counts = summary.statistics.channel_message_counts if summary.statistics else {}
    else:
        channels, schemas, found, stop = _scan_mcap(path)
        counts = {}
        if stop is not None and (not allow_partial or not found):
            raise _cut(path, stop[0], len(found), stop[1])
    encodings = {c.message_encoding for c in channels.values()}
    unsupported = encodings - {"ros1", "cdr"}
    if unsupported and not (encodings - unsupported):
        raise LogFormatError(
            f"{path}: MCAP with message encoding {', '.join(sorted(unsupported))};"
            " only ros1 and cdr (ROS 2) are supported"
        )
    if not channels:
        raise MessageTypeError(f"{path}: the MCAP file has no channels")
    ros1 = "ros1" in encodings
    topics: dict[str, TopicInfo] = {}
    embedded = []
    for cid, ch in channels.items():
        if ch.message_encoding not in ("ros1", "cdr"):
            continue
        schema = schemas.get(ch.schema_id)
        msgtype = ros2_name(schema.name) if schema else "unknown"
        ti = topics.setdefault(ch.topic, TopicInfo(ch.topic, msgtype, 0, cdr=not ros1))
        ti.count = None if summary is None else (ti.count or 0) + counts.get(cid, 0)
        if schema is not None and schema.data:
            embedded.append((msgtype, schema.encoding, schema.data.decode("utf-8", "replace")))
    store, defs = _store("ros1" if ros1 else "ros2", embedded, len(topics), msg_dirs, distro)
    name = fmt or ("mcap-ros1" if ros1 else "mcap-ros2")
    source = Source(path, name, topics, store, defs, allow_partial, size=size)
    if summary is None:
        if stop is not None:
            source.partial = {"offset": stop[0], "messages_read": len(found), "error": stop[1]}
        source._messages = lambda: iter(found)
        return source

    def messages() -> Iterator[tuple[str, int, bytes]]:
        count = 0
        with path.open("rb") as f:
            reader = make_reader(f)
            try:
                for _schema, channel, message in reader.iter_messages(log_time_order=False):
                    if channel.message_encoding not in ("ros1", "cdr"):
                        continue
                    count += 1
                    yield channel.topic, message.log_time, message.data
            except (McapError, EOFError, ValueError, OSError, struct.error) as err:
                offset = f.tell()
                if not allow_partial:
                    raise _cut(path, offset, count, err or type(err).__name__) from None
                source.partial = {"offset": offset, "messages_read": count, "error": str(err)}

    source._messages = messages
    return source


def _scan_mcap(
    path: Path,
) -> tuple[dict, dict, list[tuple[str, int, bytes]], tuple[int, str] | None]:
    """Channels, schemas and messages of an MCAP without a summary (cut off), record by record.

    Reads into a chunk that the file cuts short. Returns also where and why reading stopped,
    or None when the records end with the footer and the magic (a whole file, no summary).
    """
    import io
    import mmap

    import lz4.frame
    import zstandard
    from mcap.data_stream import ReadDataStream
    from mcap.exceptions import McapError
    from mcap.opcode import Opcode
    from mcap.records import Channel, Message, Schema

    channels: dict[int, Any] = {}
    schemas: dict[int, Any] = {}
    found: list[tuple[str, int, bytes]] = []
    ended: int | None = None  # where the footer record ends

    def chunk(
        body: bytes, length: int, base: int, where: int, exact: bool
    ) -> tuple[int, str] | None:
        # message start/end time, uncompressed size, crc, compression, records length, records
        try:
            (clen,) = struct.unpack_from("<I", body, 28)
            compression = bytes(body[32 : 32 + clen]).decode()
            (rlen,) = struct.unpack_from("<Q", body, 32 + clen)
        except (struct.error, UnicodeDecodeError):
            return (where, "chunk header ends early")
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
        except (zstandard.ZstdError, RuntimeError, ValueError) as err:
            return (where, f"chunk cannot be decompressed: {err}")
        cut = parse(inner, 0, base + 40 + clen if plain else where, plain)
        if cut is None and len(body) < length:
            cut = (base + len(body) if plain else where, "chunk ends early")
        return cut

    def kind(op: int) -> str:
        return Opcode(op).name.lower() if op in iter(Opcode) else f"opcode {op:#04x}"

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
                stream = ReadDataStream(io.BytesIO(body))
                try:
                    if op == Opcode.SCHEMA:
                        schema = Schema.read(stream)
                        schemas[schema.id] = schema
                    elif op == Opcode.CHANNEL:
                        channel = Channel.read(stream)
                        channels[channel.id] = channel
                    else:
                        msg = Message.read(stream, length)
                        ch = channels.get(msg.channel_id)
                        if ch is not None and ch.message_encoding in ("ros1", "cdr"):
                            found.append((ch.topic, msg.log_time, msg.data))
                except (McapError, struct.error, UnicodeDecodeError) as err:
                    return (where, f"bad {kind(op)} record: {err}")
            pos += 9 + length
        return None

    with path.open("rb") as f, mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as mm:
        if mm[: len(MCAP_MAGIC)] != MCAP_MAGIC:
            raise LogFormatError(f"{path}: not an MCAP file; it starts with {mm[:12]!r}")
        stop = parse(mm, len(MCAP_MAGIC), 0, True)
        if stop is None and ended is None:
            stop = (len(mm), "the file ends before the MCAP footer")
        elif stop is None and mm[ended : ended + len(MCAP_MAGIC)] != MCAP_MAGIC:
            stop = (ended, "the file ends without the closing MCAP magic")
    return channels, schemas, found, stop

"""rosbag2 bags (sqlite3 or MCAP storage): opening, streaming, and recovery of a damaged bag.

A whole bag is read with rosbags' rosbag2 reader. When rosbags cannot open it, the one data
file is read as far as it is whole: an MCAP file with `mcapfile`, an SQLite database from its
whole pages with the standard library's sqlite3; messages that the bag compresses one by one
are then decompressed here, as rosbags' reader would. One of the containers behind `Source`
(see `containers`).
"""

from __future__ import annotations

import sqlite3
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import yaml

from mboreplay.errors import LogFormatError
from mboreplay.ingest.mcapfile import open_mcap
from mboreplay.ingest.source import (
    Message,
    ReaderSource,
    RecoveredSource,
    Source,
    TopicInfo,
    connection_topics,
    cut_off,
    one_line,
    reader_faults,
)
from mboreplay.ingest.typestore import ros2_name, store_for, store_for_connections

if TYPE_CHECKING:
    from collections.abc import Iterator
    from pathlib import Path

    from rosbags.rosbag2 import Reader

SQLITE_MAGIC = b"SQLite format 3\x00"


def open_rosbag2(
    path: Path, allow_partial: bool, msg_dirs: list[Path], distro: str | None
) -> Source:
    """Open a rosbag2 directory; one that rosbags cannot open is recovered from its data file."""
    from rosbags.rosbag2 import Reader, ReaderError

    try:
        meta = yaml.safe_load((path / "metadata.yaml").read_text(encoding="utf-8"))
        info = meta["rosbag2_bagfile_information"]
        storage = info.get("storage_identifier", "sqlite3")
        files = [path / p for p in info.get("relative_file_paths", [])]
    except (yaml.YAMLError, KeyError, TypeError) as err:
        raise LogFormatError(
            f"{path}/metadata.yaml: not a rosbag2 metadata file ({one_line(err)})"
        ) from None
    one_file = len(files) == 1 and files[0].is_file()
    reader = Reader(path)
    try:
        if storage == "sqlite3" and one_file:
            _check_sqlite_size(files[0])
        reader.open()
    except reader_faults(ReaderError) as err:
        source: Source | None = None
        if storage == "mcap" and one_file:
            source = open_mcap(files[0], allow_partial, msg_dirs, distro, fmt="rosbag2-mcap")
            source.path = path
        if storage == "sqlite3" and one_file:
            source = _scan_sqlite(path, files[0], allow_partial, msg_dirs, distro, err)
        if source is None:
            raise LogFormatError(f"{path}: rosbag2 bag cannot be read: {one_line(err)}") from None
        if str(info.get("compression_mode") or "").lower() == "message":
            return ZstdMessages.around(source)
        return source
    store, defs = store_for_connections("ros2", reader.connections, msg_dirs, distro)
    return Bag2Source(
        path=path,
        format=f"rosbag2-{storage}",
        topics=connection_topics(reader.connections, cdr=True, first_type=True),
        store=store,
        definitions=defs,
        allow_partial=allow_partial,
        size=sum(p.stat().st_size for p in files if p.is_file()),
        reader=reader,
        data_file=files[0] if storage == "mcap" and one_file else None,
        per_message=str(info.get("compression_mode") or "").lower() == "message",
    )


@dataclass(kw_only=True)
class Bag2Source(ReaderSource):
    """A rosbag2 bag that rosbags' reader opened (either storage)."""

    reader: Reader = field(repr=False)
    data_file: Path | None = None  # the one MCAP file of a bag with MCAP storage
    per_message: bool = False  # the bag compresses its messages one by one

    def read_errors(self) -> tuple[type[Exception], ...]:
        """Rosbags' ReaderError, and the database, file and value errors of damaged storage."""
        from rosbags.rosbag2 import ReaderError

        return (ReaderError, sqlite3.DatabaseError, OSError, ValueError)

    def expected(self) -> int | None:
        """The messages metadata.yaml counts, for MCAP storage (whose index may not match)."""
        if self.data_file is None:
            return None
        return sum(t.count or 0 for t in self.topics.values())

    def recover(self, err: BaseException) -> Source | None:
        """The MCAP data file read past its damaged chunks (None for SQLite storage)."""
        if self.data_file is None:
            return None
        source = open_mcap(self.data_file, self.allow_partial, [], None, fmt=self.format)
        return ZstdMessages.around(source) if self.per_message else source


@dataclass(kw_only=True)
class ZstdMessages(Source):
    """A recovered bag whose messages are zstd-compressed one by one, decompressed on reading.

    rosbags' reader undoes rosbag2's per-message compression itself; a recovered data file
    is read without it, so this undoes it the same way.
    """

    inner: Source = field(repr=False)

    @classmethod
    def around(cls, inner: Source) -> ZstdMessages:
        """`inner`, with its messages decompressed."""
        return cls(
            path=inner.path,
            format=inner.format,
            topics=inner.topics,
            store=inner.store,
            definitions=inner.definitions,
            allow_partial=inner.allow_partial,
            partial=inner.partial,
            size=inner.size,
            inner=inner,
        )

    def messages(self) -> Iterator[Message]:
        """The inner source's messages, decompressed; its cut, if any, becomes this one's."""
        import zstandard

        try:
            for topic, t_ns, raw in self.inner.messages():
                yield topic, t_ns, zstandard.ZstdDecompressor().decompressobj().decompress(raw)
        finally:
            self.partial = self.inner.partial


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
    found: list[Message] = []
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
        raise cut_off(db, size, 0, "the file ends inside its first page")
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
        raise cut_off(db, size, len(found), error)
    store, defs = store_for("ros2", embedded, len(topics), msg_dirs, distro)
    return RecoveredSource(
        path=path,
        format="rosbag2-sqlite3",
        topics=topics,
        store=store,
        definitions=defs,
        allow_partial=allow_partial,
        partial={"offset": size, "messages_read": len(found), "error": error},
        size=size,
        found=found,
    )

"""The interface every container reader gives: topics, a type store and a raw message stream.

Ingestion's first stage. One module per container opens a file as a `Source` (`rosbag1`,
`rosbag2`, `mcapfile`); `containers` says which container a path is and dispatches to it; the
assembly (`assemble`) sees only this interface, never a container's reader. A cut-off file is
reported with where reading stopped and how many whole messages came before; with
`allow_partial` those messages are yielded and the cut is recorded in `Source.partial`.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections import Counter
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Protocol, TypedDict

from mboreplay.errors import LogFormatError, TruncatedLogError

if TYPE_CHECKING:
    from collections.abc import Iterable, Iterator
    from pathlib import Path

    from rosbags.interfaces import Connection
    from rosbags.typesys.store import Typestore

#: One raw message: (topic, log time ns, serialized bytes).
Message = tuple[str, int, bytes]


class Partial(TypedDict):
    """Where reading a cut-off log stopped (a byte offset, None where unknown) and why."""

    offset: int | None
    messages_read: int
    error: str


class Repair(TypedDict):
    """A damaged part of a log that reading skipped: what, and the log times it spans (ns)."""

    text: str
    start_ns: int | None
    end_ns: int | None


def reader_faults(*extra: type[Exception]) -> tuple[type[Exception], ...]:
    """The exceptions a third-party reader raises from inside on damaged bytes, and `extra`.

    Asserts, missing ids, short buffers, huge length fields and failed decompression: each
    reader's boundary turns them into the project's errors or into a recovery scan.
    """
    import struct

    faults: list[type[Exception]] = [*extra,
        AssertionError, KeyError, IndexError, struct.error, OverflowError, MemoryError,
        ValueError, RuntimeError, EOFError, OSError, TypeError, UnicodeDecodeError,
    ]
    try:
        import zstandard

        faults.append(zstandard.ZstdError)
    except ImportError:  # pragma: no cover - an optional backend
        pass
    try:
        from backports import zstd  # type: ignore[import-not-found,unused-ignore]

        faults.append(zstd.ZstdError)
    except ImportError:  # pragma: no cover - an optional backend
        pass
    try:
        import apsw  # rosbags' SQLite storage

        faults.append(apsw.Error)
    except ImportError:  # pragma: no cover - an optional backend
        pass
    return tuple(faults)


@dataclass
class Hole:
    """A damaged chunk (or span) of a file: where, why, and the messages its index says it held."""

    chunk: int | None  # its number among the file's chunks (None: not a whole chunk)
    offset: int  # bytes
    error: str
    count: int | None = None
    start_ns: int | None = None
    end_ns: int | None = None

    def add(self, t_ns: int) -> None:
        """One more message at log time `t_ns` (ns) was in the hole."""
        self.count = (self.count or 0) + 1
        self.start_ns = t_ns if self.start_ns is None else min(self.start_ns, t_ns)
        self.end_ns = t_ns if self.end_ns is None else max(self.end_ns, t_ns)


def hole_repairs(
    path: Path, holes: list[Hole], chunk_count: int | None, times_ns: list[int]
) -> list[Repair]:
    """One repair per hole, its times (s) from the first of `times_ns` and the holes.

    E.g. 'chunk 12 of 40 at byte N is corrupt (why): 1,820 messages between 3.200 s and
    4.100 s skipped'.
    """
    starts = [h.start_ns for h in holes if h.start_ns is not None]
    origin = min(times_ns + starts) if times_ns or starts else 0
    of = f" of {chunk_count}" if chunk_count else ""
    out: list[Repair] = []
    for h in holes:
        what = (f"chunk {h.chunk}{of} at byte {h.offset} is corrupt" if h.chunk
                else f"bytes from {h.offset} are corrupt")
        n = "an unknown number of" if h.count is None else f"{h.count:,}"
        span = ""
        if h.start_ns is not None and h.end_ns is not None:
            a, b = (h.start_ns - origin) * 1e-9, (h.end_ns - origin) * 1e-9
            span = f" between {a:.3f} s and {b:.3f} s"
        text = f"{path}: {what} ({h.error}): {n} messages{span} skipped"
        out.append(Repair(text=text, start_ns=h.start_ns, end_ns=h.end_ns))
    return out


def unseen(messages: Iterable[Message], seen: Counter[tuple[str, int]]) -> Iterator[Message]:
    """The `messages` not counted in `seen` (topic, log time ns), which this consumes.

    A recovery scan re-reads the whole file after a reader failed part-way; the messages the
    reader already yielded are not yielded twice.
    """
    for topic, t_ns, raw in messages:
        if seen[topic, t_ns] > 0:
            seen[topic, t_ns] -= 1
            continue
        yield topic, t_ns, raw


class IndexMismatchError(ValueError):
    """A reader that read through a file's index yielded another count than the index says."""


def index_mismatch(path: Path, count: int, expected: int) -> str:
    """The warning for an index that does not match the file (chunks moved or damaged)."""
    return (f"{path}: the index is damaged or does not match the file ({count:,} of"
            f" {expected:,} messages read through it); the rest recovered record by record")


@dataclass
class TopicInfo:
    """One topic as the container describes it."""

    name: str
    msgtype: str
    count: int | None  # from the container's index; None where it keeps none
    cdr: bool
    encoding: str = ""  # the container's message encoding ("ros1", "cdr", "json", ...)


@dataclass
class TopicCount:
    """How many messages of one topic a pass over a Source saw, earliest and latest log time (ns).

    Earliest and latest, not first and last in file order: chunks out of order (a damaged
    or a rewritten file) do not change the rate.
    """

    count: int = 0
    first: int = 0
    last: int = 0

    def see(self, t_ns: int) -> None:
        """One more message, at log time `t_ns`."""
        if self.count == 0:
            self.first = self.last = t_ns
        else:
            self.first, self.last = min(self.first, t_ns), max(self.last, t_ns)
        self.count += 1

    @property
    def rate_hz(self) -> float:
        """Messages per second from the first to the last (0 when they are at one time)."""
        span_s = (self.last - self.first) * 1e-9
        return round((self.count - 1) / span_s, 3) if span_s > 0 else 0.0


@dataclass(kw_only=True)
class Source(ABC):
    """An open log: its topics, a type store that decodes them, and a raw message stream."""

    path: Path
    format: str
    topics: dict[str, TopicInfo]
    store: Typestore
    definitions: str  # "embedded", "fallback" or "mixed"
    allow_partial: bool = False
    partial: Partial | None = None
    size: int = 0  # bytes of the container's data files
    repairs: list[Repair] = field(default_factory=list)  # damaged parts skipped
    #: topics in message encodings this tool does not decode (MCAP json, protobuf, ...)
    undecodable: dict[str, TopicInfo] = field(default_factory=dict)

    @abstractmethod
    def messages(self) -> Iterator[Message]:
        """Every message, as (topic, log time ns, serialized bytes), in file order."""

    def close(self) -> None:  # noqa: B027 - most sources hold no open file
        """Release the file when the messages were read another way (`direct`)."""

    def refuse_repairs(self) -> None:
        """Raise a LogFormatError naming the first damaged part read past (`--strict`)."""
        if self.repairs:
            more = len(self.repairs) - 1
            and_more = f" (and {more} more damaged parts)" if more else ""
            raise LogFormatError(
                f"{self.repairs[0]['text']}{and_more}; --strict refuses a repaired log"
            )

    def stopped(
        self, offset: int | None, count: int, err: object, *, file: Path | None = None
    ) -> None:
        """Reading stopped at `offset` after `count` messages: raise, or record the cut.

        Called from a container's stream when its reader fails part-way; without
        `allow_partial` the cut is a TruncatedLogError that names `file` (default `path`).
        """
        if not self.allow_partial:
            raise cut_off(file or self.path, offset or 0, count, err) from None
        self.partial = Partial(offset=offset, messages_read=count, error=str(err))


class ConnectionReader(Protocol):
    """An open reader that streams (connection, log time ns, raw) and then closes.

    rosbags' ROS 1 and rosbag2 readers are such readers.
    """

    def messages(self) -> Iterator[tuple[Connection, int, bytes]]:
        """Every message with its connection, in file order."""
        ...

    def close(self) -> None:
        """Release the file."""
        ...


@dataclass(kw_only=True)
class ReaderSource(Source):
    """A container that a third-party reader opened; streams through it in file order.

    Each container names the reader's errors that mean the file is cut off or damaged
    (`read_errors`) and where its reader stopped (`offset`).
    """

    reader: ConnectionReader = field(repr=False)

    def close(self) -> None:
        """Close the reader (`messages` closes it itself when it has run)."""
        self.reader.close()

    @abstractmethod
    def read_errors(self) -> tuple[type[Exception], ...]:
        """The reader's exceptions that mean the file ends or is damaged where it stopped."""

    def offset(self) -> int | None:
        """Where the reader stopped, in bytes of the file; None where it cannot tell."""
        return None

    def recover(self, err: BaseException) -> Source | None:
        """The container's recovery scan of the whole file (None: the container has none)."""
        return None

    def expected(self) -> int | None:
        """How many messages the index says a whole pass yields (None: not checked)."""
        return None

    def messages(self) -> Iterator[Message]:
        """Every message; a reader that fails part-way hands over to the recovery scan.

        The scan yields the messages the reader had not yet yielded (matched by topic and
        time); without a scan, the failure is a cut (see `stopped`).
        """
        errors = reader_faults(*self.read_errors(), IndexMismatchError)
        count = 0
        seen: Counter[tuple[str, int]] = Counter()
        is_open = True
        try:
            for conn, t_ns, raw in self.reader.messages():
                count += 1
                seen[conn.topic, t_ns] += 1
                yield conn.topic, t_ns, raw
            expected = self.expected()
            if expected is not None and count != expected:
                raise IndexMismatchError(index_mismatch(self.path, count, expected))
        except errors as err:
            at = self.offset()
            is_open = False
            self.reader.close()
            scanned = self.recover(err)
            if scanned is None:
                self.stopped(at, count, err)
                return
            yield from unseen(scanned.messages(), seen)
            self.partial = scanned.partial
            self.repairs = scanned.repairs
            if isinstance(err, IndexMismatchError):
                self.repairs = [Repair(text=str(err), start_ns=None, end_ns=None), *self.repairs]
        finally:
            if is_open:
                self.reader.close()


@dataclass(kw_only=True)
class RecoveredSource(Source):
    """The whole messages a recovery scan read from a damaged file, held in memory."""

    found: list[Message] = field(default_factory=list, repr=False)

    def messages(self) -> Iterator[Message]:
        """The recovered messages, in file order."""
        return iter(self.found)


def connection_topics(
    conns: Iterable[Connection], *, cdr: bool, first_type: bool
) -> dict[str, TopicInfo]:
    """The topics of a log that rosbags' reader opened, with counts summed over connections.

    A topic recorded under several connections takes the type of its first connection
    (`first_type`, as rosbag2 bags are read) or of its last (as ROS 1 bags are read).
    """
    topics: dict[str, TopicInfo] = {}
    for c in conns:
        ti = topics.setdefault(c.topic, TopicInfo(c.topic, c.msgtype, 0, cdr=cdr))
        if not first_type:
            ti.msgtype = c.msgtype
        ti.count = (ti.count or 0) + c.msgcount
    return topics


def one_line(err: object) -> str:
    """An error's text on one line (YAML and SQLite errors span several)."""
    return " ".join(str(err).split())


def cut_off(path: Path, offset: int, count: int, err: object) -> TruncatedLogError:
    """The error for a log that is cut off or corrupt at byte `offset` after `count` messages."""
    hint = "--allow-partial reads those messages" if count else "nothing before it is readable"
    return TruncatedLogError(
        f"{path}: the log is cut off or corrupt at byte {offset} after {count} whole messages"
        f" ({one_line(err)}); {hint}",
        offset=offset,
        messages_read=count,
    )

"""Writing logs in every supported format, with the rosbags and mcap writers.

Used by the simulation bench, the sample-log script and the tests. A log is written to a
temporary path beside the target and renamed into place when it is closed, so a crash never
leaves a half-written log.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from mboreplay.errors import MboreplayError, MessageTypeError
from mboreplay.ingest.typestore import make_store
from mboreplay.msglayout import Layout, LayoutError, match_leaves

if TYPE_CHECKING:
    from types import TracebackType

    from rosbags.typesys.store import Typestore

Format = Literal["bag", "rosbag2-sqlite3", "rosbag2-mcap", "mcap-ros1", "mcap-ros2"]
FORMATS: tuple[Format, ...] = (
    "bag",
    "rosbag2-sqlite3",
    "rosbag2-mcap",
    "mcap-ros1",
    "mcap-ros2",
)


@dataclass(frozen=True)
class Topic:
    """A topic opened for writing."""

    name: str
    msgtype: str
    handle: Any


class LogWriter:
    """Writes messages (rosbags message objects from `self.store`) to one log file."""

    def __init__(
        self,
        path: str | Path,
        fmt: Format = "bag",
        *,
        legacy_body_force: bool = False,
        compression: str | None = None,
    ) -> None:
        if fmt not in FORMATS:
            raise MboreplayError(f"unknown log format {fmt!r}; choose one of {', '.join(FORMATS)}")
        self.path = Path(path)
        self.fmt = fmt
        self.ros1 = fmt in ("bag", "mcap-ros1")
        self.store: Typestore = make_store(
            "ros1" if self.ros1 else "ros2", legacy_body_force=legacy_body_force
        )
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._tmpdir = Path(tempfile.mkdtemp(prefix=".tmp-", dir=self.path.parent))
        self._tmp = self._tmpdir / self.path.name
        self._topics: dict[str, Topic] = {}
        self._schemas: dict[str, int] = {}
        self._file: Any = None
        try:
            self._writer: Any = self._open_writer(compression)
        except BaseException:
            if self._file is not None:
                self._file.close()
            shutil.rmtree(self._tmpdir, ignore_errors=True)
            raise

    def _open_writer(self, compression: str | None) -> Any:
        if self.fmt == "bag":
            from rosbags.rosbag1 import Writer as Bag1Writer

            writer: Any = Bag1Writer(self._tmp)
            if compression:
                writer.set_compression(Bag1Writer.CompressionFormat[compression.upper()])
            writer.open()
            return writer
        if self.fmt.startswith("rosbag2"):
            from rosbags.rosbag2 import StoragePlugin
            from rosbags.rosbag2 import Writer as Bag2Writer
            from rosbags.rosbag2.enums import CompressionFormat, CompressionMode

            plugin = StoragePlugin.MCAP if self.fmt.endswith("mcap") else StoragePlugin.SQLITE3
            writer = Bag2Writer(self._tmp, version=9, storage_plugin=plugin)
            if compression:
                # MCAP storage compresses whole chunks (much smaller); sqlite3 per message.
                mcap = plugin == StoragePlugin.MCAP
                mode = CompressionMode.STORAGE if mcap else CompressionMode.MESSAGE
                writer.set_compression(mode, CompressionFormat[compression.upper()])
            writer.open()
            return writer
        from mcap.writer import CompressionType
        from mcap.writer import Writer as McapWriter

        self._file = self._tmp.open("wb")
        kind = CompressionType[compression.upper()] if compression else CompressionType.NONE
        writer = McapWriter(self._file, compression=kind)
        writer.start(profile="ros1" if self.ros1 else "ros2", library="mboreplay")
        return writer

    def topic(self, name: str, msgtype: str) -> Topic:
        """Open (or return) a topic of type `msgtype`, e.g. `quad_msgs/msg/RobotState`."""
        if name in self._topics:
            return self._topics[name]
        if self.fmt in ("bag",) or self.fmt.startswith("rosbag2"):
            handle = self._writer.add_connection(name, msgtype, typestore=self.store)
        else:
            if msgtype not in self._schemas:
                text, _ = self.store.generate_msgdef(msgtype, ros_version=1 if self.ros1 else 2)
                short = msgtype.replace("/msg/", "/") if self.ros1 else msgtype
                self._schemas[msgtype] = self._writer.register_schema(
                    name=short,
                    encoding="ros1msg" if self.ros1 else "ros2msg",
                    data=text.encode(),
                )
            handle = self._writer.register_channel(
                topic=name,
                message_encoding="ros1" if self.ros1 else "cdr",
                schema_id=self._schemas[msgtype],
            )
        topic = Topic(name, msgtype, handle)
        self._topics[name] = topic
        return topic

    def serialize(self, msg: object, msgtype: str) -> bytes:
        """The message in this log's encoding (ROS 1 or CDR)."""
        if self.ros1:
            return bytes(self.store.serialize_ros1(msg, msgtype))
        return bytes(self.store.serialize_cdr(msg, msgtype))

    def write(self, topic: Topic, log_ns: int, msg: object) -> None:
        """Write one message received at `log_ns`."""
        self.write_raw(topic, log_ns, self.serialize(msg, topic.msgtype))

    def write_raw(self, topic: Topic, log_ns: int, raw: bytes) -> None:
        """Write one already serialized message."""
        if self._file is None:
            self._writer.write(topic.handle, log_ns, raw)
        else:
            self._writer.add_message(
                channel_id=topic.handle, log_time=log_ns, publish_time=log_ns, data=raw
            )

    def close(self) -> Path:
        """Finish the log and move it into place."""
        if self._file is None:
            self._writer.close()
        else:
            self._writer.finish()
            self._file.close()
        if self.path.is_dir():
            shutil.rmtree(self.path)
        os.replace(self._tmp, self.path)
        shutil.rmtree(self._tmpdir, ignore_errors=True)
        return self.path

    def abort(self) -> None:
        """Drop a partly written log."""
        try:
            if self._file is None:
                self._writer.close()
            else:
                self._file.close()
        finally:
            shutil.rmtree(self._tmpdir, ignore_errors=True)

    def __enter__(self) -> LogWriter:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


class Template:
    """Fast serialization of messages that differ from an example only in numbers.

    The inverse of the batch decoder: the example's byte layout gives the offset of every
    numeric field, so a new message is the example's bytes with those fields overwritten, one
    numpy assignment per pattern (`fill`), or per pattern for a whole batch of messages
    (`fill_batch`). Strings and array lengths stay the example's.
    """

    def __init__(self, store: Typestore, msgtype: str, example: bytes, cdr: bool) -> None:
        self.raw = np.frombuffer(bytes(example), dtype=np.uint8)
        try:
            layout = Layout(store, msgtype, bytes(example), cdr)
        except LayoutError as err:
            raise MessageTypeError(f"{msgtype}: example does not parse ({err})") from None
        self.leaves = layout.leaves
        self._plans: dict[str, tuple[np.dtype, np.ndarray]] = {}
        self._stamps = [p[: -len(".sec")] for p in self.leaves if p.endswith("header.stamp.sec")]

    def _plan(self, pattern: str) -> tuple[np.dtype, np.ndarray]:
        """The fields' dtype and byte index (fields × itemsize) of a pattern, found once."""
        plan = self._plans.get(pattern)
        if plan is not None:
            return plan
        leaves = match_leaves(self.leaves, pattern)
        if not leaves or len({lf.dtype for lf in leaves}) != 1 or leaves[0].dtype == "str":
            raise ValueError(f"{pattern}: no numeric fields of one type in the template")
        dtype = np.dtype(leaves[0].dtype)
        starts = [lf.offset + k * dtype.itemsize for lf in leaves
                  for k in range(1 if lf.count is None else lf.count)]
        index = np.asarray(starts)[:, None] + np.arange(dtype.itemsize)[None, :]
        self._plans[pattern] = dtype, index
        return dtype, index

    def _with_stamps(self, values: dict[str, Any], sec: Any, nanosec: Any) -> dict[str, Any]:
        """`values` and every header stamp of the message set to (sec, nanosec)."""
        return {**values, **{f"{p}.sec": sec for p in self._stamps},
                **{f"{p}.nanosec": nanosec for p in self._stamps}}

    def fill(self, values: dict[str, Any], stamp_ns: int | None = None) -> bytes:
        """The example with each pattern's fields set, in order, to the given values.

        With `stamp_ns`, every header stamp in the message is set too.
        """
        if stamp_ns is not None:
            values = self._with_stamps(values, stamp_ns // 1_000_000_000,
                                       stamp_ns % 1_000_000_000)
        buf = self.raw.copy()
        for pattern, value in values.items():
            dtype, index = self._plan(pattern)
            flat = np.ascontiguousarray(np.ravel(value), dtype=dtype)
            if len(flat) != len(index):
                raise ValueError(f"{pattern}: {len(flat)} values for {len(index)} fields")
            buf[index] = flat.view(np.uint8).reshape(index.shape)
        return buf.tobytes()

    def fill_batch(self, values: dict[str, Any], stamps_ns: np.ndarray | None = None) -> np.ndarray:
        """Many messages at once, as the (n, size) uint8 rows of their bytes.

        Row i is `fill({pattern: v[i] for pattern, v in values.items()}, stamps_ns[i])`: each
        pattern's values are an (n, fields) array, or (n,) for one field. One assignment per
        pattern for the whole batch, so that millions of messages cost numpy time only.
        """
        if stamps_ns is not None:
            stamps = np.asarray(stamps_ns, dtype=np.int64)
            values = self._with_stamps(values, stamps // 1_000_000_000, stamps % 1_000_000_000)
        if not values:
            raise ValueError("fill_batch: no values and no stamps: how many messages?")
        n = len(next(iter(values.values())))
        rows = np.tile(self.raw, (n, 1))
        for pattern, value in values.items():
            dtype, index = self._plan(pattern)
            block = np.ascontiguousarray(value, dtype=dtype)
            if block.shape[:1] != (n,) or block.size != n * len(index):
                raise ValueError(f"{pattern}: values of shape {block.shape} for {n} messages "
                                 f"of {len(index)} fields")
            cols = index.ravel()
            where: slice | np.ndarray = cols
            if cols[-1] - cols[0] == len(cols) - 1 and np.all(np.diff(cols) == 1):
                where = slice(int(cols[0]), int(cols[-1]) + 1)  # one run of bytes: a slice
            rows[:, where] = block.reshape(n, len(index)).view(np.uint8)
        return rows

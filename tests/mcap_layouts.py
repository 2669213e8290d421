"""Every MCAP record layout of ten ROS 1 JointState messages, generated at test time.

Two generators, no corpus shipped:
- `raw_variants`: records written byte by byte from the MCAP spec, one file per combination of
  the features MCAP's own conformance generator combines for a file of schemas, channels and
  messages (chunks `ch`, message indexes `mx`, statistics `st`, repeated schemas `rsh` and
  channels `rch` in the summary, chunk indexes `chx`, summary offsets `sum`, padding `pad`),
  with its rules (`mx` and `chx` need `ch`; `sum` needs a summary group to point to): 154 files.
  On top of the conformance set, chunked files also come split over several chunks, compressed
  with zstd or lz4 (`split-zstd`, `split-lz4`), and with the schema and channel records repeated
  in the data section (`dup`).
- `writer_variants`: mcap's Python writer with every combination of its options (compression,
  chunking, index types, repeated channels and schemas, statistics, summary offsets).

Each file holds the same ten `sensor_msgs/JointState` messages (`MESSAGES`), so every reader
must return exactly `POSITIONS` for it.
"""

from __future__ import annotations

import functools
import itertools
import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

MAGIC = b"\x89MCAP0\r\n"
TOPIC = "/joint_states"
SCHEMA_NAME = "sensor_msgs/JointState"
JOINTS = ("fl_abad", "fl_hip", "fl_knee")
N_MESSAGES = 10
T0_NS = 1_700_000_000_000_000_000
PERIOD_NS = 2_000_000
#: joint positions of message k, joint j: k + j / 10; readers must return these bit for bit
POSITIONS = np.arange(N_MESSAGES)[:, None] + np.arange(len(JOINTS))[None, :] / 10.0
CONFORMANCE_FEATURES = ("ch", "mx", "st", "rsh", "rch", "chx", "sum", "pad")


@functools.cache
def _ros1_store():  # type: ignore[no-untyped-def]
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS1_NOETIC)


@functools.cache
def schema_text() -> str:
    """The JointState definition as `rosbag record` embeds it (with its dependencies)."""
    text, _ = _ros1_store().generate_msgdef("sensor_msgs/msg/JointState", ros_version=1)
    return str(text)


@functools.cache
def messages() -> list[tuple[int, bytes]]:
    """The ten messages: (log time ns, ROS 1 serialized JointState)."""
    ts = _ros1_store()
    joint_state = ts.types["sensor_msgs/msg/JointState"]
    header = ts.types["std_msgs/msg/Header"]
    stamp = ts.types["builtin_interfaces/msg/Time"]
    out = []
    for k in range(N_MESSAGES):
        t_ns = T0_NS + k * PERIOD_NS
        msg = joint_state(
            header=header(seq=k, stamp=stamp(sec=t_ns // 10**9, nanosec=t_ns % 10**9),
                          frame_id=""),
            name=list(JOINTS),
            position=POSITIONS[k].copy(),
            velocity=-POSITIONS[k],
            effort=2 * POSITIONS[k],
        )
        out.append((t_ns, bytes(ts.serialize_ros1(msg, "sensor_msgs/msg/JointState"))))
    return out


def _str(s: str) -> bytes:
    b = s.encode()
    return struct.pack("<I", len(b)) + b


def _bytes4(b: bytes) -> bytes:
    return struct.pack("<I", len(b)) + b


class _Records:
    """A growing MCAP byte string, record by record; `pad` adds 3 bytes to each record body
    that may have them (not messages and not the footer, as the spec allows)."""

    def __init__(self, pad: bool) -> None:
        self.buf = bytearray()
        self.pad = pad

    def record(self, op: int, body: bytes, paddable: bool = True) -> int:
        """Append one record; returns its start offset."""
        if self.pad and paddable:
            body += b"\x01\xff\xff"
        at = len(self.buf)
        self.buf += struct.pack("<BQ", op, len(body)) + body
        return at


def _schema(sid: int, text: str) -> bytes:
    return struct.pack("<H", sid) + _str(SCHEMA_NAME) + _str("ros1msg") + _bytes4(text.encode())


def _channel(cid: int, sid: int) -> bytes:
    meta = _str("callerid") + _str("/rec")
    return struct.pack("<HH", cid, sid) + _str(TOPIC) + _str("ros1") + _bytes4(meta)


def _message(cid: int, seq: int, t_ns: int, data: bytes) -> bytes:
    return struct.pack("<HIQQ", cid, seq, t_ns, t_ns) + data


@dataclass(frozen=True)
class Variant:
    """One generated file: its name (features joined by '-') and its bytes."""

    name: str
    data: bytes


def _compress(codec: str, data: bytes) -> bytes:
    if codec == "zstd":
        import zstandard

        return zstandard.ZstdCompressor().compress(data)
    if codec == "lz4":
        import lz4.frame

        return bytes(lz4.frame.compress(data))
    return data


def raw_file(features: frozenset[str], split: str | None = None, dup: bool = False) -> bytes:
    """One MCAP file with the conformance `features`, written record by record.

    `split`: chunked messages go into 4 chunks compressed with this codec ("" for none);
    `dup`: the data section repeats the schema and channel records (allowed: same content).
    """
    msgs = messages()
    text = schema_text()
    w = _Records("pad" in features)
    w.buf += MAGIC
    w.record(0x01, _str("") + _str(""))
    chunked = "ch" in features
    chunk_indexes: list[bytes] = []
    defs = [(0x03, _schema(1, text)), (0x04, _channel(1, 1))]
    groups = [list(range(N_MESSAGES))]
    codec = ""
    if chunked and split is not None:
        groups = [list(g) for g in np.array_split(np.arange(N_MESSAGES), 4)]
        codec = split
    if not chunked:
        for op, body in defs * (2 if dup else 1):
            w.record(op, body)
        for k, (t_ns, data) in enumerate(msgs):
            w.record(0x05, _message(1, k, t_ns, data), paddable=False)
    for g, rows in enumerate(groups if chunked else []):
        inner = _Records(False)
        if g == 0 or dup:
            for op, body in defs:
                inner.record(op, body)
        index: list[tuple[int, int]] = []
        for k in rows:
            t_ns, data = msgs[k]
            index.append((t_ns, inner.record(0x05, _message(1, k, t_ns, data), False)))
        plain = bytes(inner.buf)
        packed = _compress(codec, plain)
        start, end = msgs[rows[0]][0], msgs[rows[-1]][0]
        body = (struct.pack("<QQQI", start, end, len(plain), zlib.crc32(plain)) + _str(codec)
                + struct.pack("<Q", len(packed)) + packed)
        chunk_at = w.record(0x06, body)
        chunk_len = len(w.buf) - chunk_at
        index_at = len(w.buf)
        offsets = b""
        if "mx" in features:
            entries = b"".join(struct.pack("<QQ", t, o) for t, o in index)
            mx_at = w.record(0x07, struct.pack("<H", 1) + _bytes4(entries))
            offsets = struct.pack("<HQ", 1, mx_at)
        index_len = len(w.buf) - index_at
        chunk_indexes.append(
            struct.pack("<QQQQ", start, end, chunk_at, chunk_len) + _bytes4(offsets)
            + struct.pack("<Q", index_len) + _str(codec)
            + struct.pack("<QQ", len(packed), len(plain)))
    w.record(0x0F, struct.pack("<I", zlib.crc32(bytes(w.buf))))
    summary_start = len(w.buf)
    groups_at: list[tuple[int, int, int]] = []  # opcode, start, length

    def group(op: int, bodies: list[bytes]) -> None:
        if bodies:
            at = len(w.buf)
            for body in bodies:
                w.record(op, body)
            groups_at.append((op, at, len(w.buf) - at))

    group(0x03, [defs[0][1]] if "rsh" in features else [])
    group(0x04, [defs[1][1]] if "rch" in features else [])
    if "st" in features:
        counts = struct.pack("<HQ", 1, N_MESSAGES)
        group(0x0B, [struct.pack("<QHIIII", N_MESSAGES, 1, 1, 0, 0, len(chunk_indexes))
                     + struct.pack("<QQ", msgs[0][0], msgs[-1][0]) + _bytes4(counts)])
    group(0x08, chunk_indexes if "chx" in features else [])
    has_summary = len(w.buf) != summary_start
    offsets_start = 0
    if "sum" in features:
        offsets_start = len(w.buf)
        for op, at, length in groups_at:
            w.record(0x0E, struct.pack("<BQQ", op, at, length))
    footer_head = struct.pack("<BQQQ", 0x02, 20, summary_start if has_summary else 0,
                              offsets_start)
    crc = zlib.crc32(bytes(w.buf[summary_start:]) + footer_head) if has_summary else 0
    w.buf += footer_head + struct.pack("<I", crc)
    w.buf += MAGIC
    return bytes(w.buf)


def conformance_sets() -> Iterator[frozenset[str]]:
    """The feature sets MCAP's conformance generator makes for schemas, channels, messages."""
    for picks in itertools.product((False, True), repeat=len(CONFORMANCE_FEATURES)):
        f = frozenset(n for n, on in zip(CONFORMANCE_FEATURES, picks, strict=True) if on)
        if ("mx" in f or "chx" in f) and "ch" not in f:
            continue
        if "sum" in f and not f & {"chx", "rsh", "rch", "st"}:
            continue
        yield f


def raw_variants(extended: bool = True) -> Iterator[Variant]:
    """The conformance set (154 files) and, with `extended`, split, compressed and dup ones."""
    for f in conformance_sets():
        name = "-".join(["ros1", *sorted(f)])
        yield Variant(name, raw_file(f))
        if extended and "ch" in f:
            for codec in ("zstd", "lz4"):
                yield Variant(f"{name}-split-{codec}", raw_file(f, split=codec))
            yield Variant(f"{name}-dup", raw_file(f, dup=True))


def writer_variants() -> Iterator[Variant]:
    """mcap's Python writer with every combination of its options."""
    import io

    from mcap.writer import CompressionType, IndexType, Writer

    msgs = messages()
    text = schema_text().encode()
    index_types = {"all": IndexType.ALL, "none": IndexType.NONE, "chx": IndexType.CHUNK,
                   "mx": IndexType.MESSAGE}
    for comp, chunking, (ix_name, ix), rch, rsh, st, so in itertools.product(
        ("zstd", "lz4", "none"), (True, False), index_types.items(),
        (True, False), (True, False), (True, False), (True, False),
    ):
        if not chunking and (comp != "none" or ix_name != "all"):
            continue  # neither applies without chunks
        buf = io.BytesIO()
        w = Writer(buf, chunk_size=3000, compression=CompressionType[comp.upper()],
                   index_types=ix, repeat_channels=rch, repeat_schemas=rsh,
                   use_chunking=chunking, use_statistics=st, use_summary_offsets=so)
        w.start(profile="ros1", library="mboreplay-tests")
        sid = w.register_schema(SCHEMA_NAME, "ros1msg", text)
        cid = w.register_channel(TOPIC, "ros1", sid)
        for k, (t_ns, data) in enumerate(msgs):
            w.add_message(cid, log_time=t_ns, data=data, publish_time=t_ns, sequence=k)
        w.finish()
        name = "-".join(["writer", comp, "chunked" if chunking else "unchunked", f"ix-{ix_name}",
                         *(["rch"] if rch else []), *(["rsh"] if rsh else []),
                         *(["st"] if st else []), *(["sum"] if so else [])])
        yield Variant(name, buf.getvalue())


def write_all(folder: Path, variants: Iterator[Variant]) -> list[Path]:
    """Write each variant to `folder`/<name>.mcap."""
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for v in variants:
        p = folder / f"{v.name}.mcap"
        p.write_bytes(v.data)
        paths.append(p)
    return paths

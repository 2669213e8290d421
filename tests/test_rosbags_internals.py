"""rosbags' non-public names that mboreplay relies on still exist and behave as it uses them.

`mboreplay.ingest.rosbags_internals` is the one module that imports them (the recovery scan of a
cut-off ROS 1 bag parses records with them). rosbags may change them in any release: these
tests fail with a message that names what changed, so an upgrade is caught here rather than as
a wrong or failed recovery. The truth is a bag written by rosbags' own Writer and the ROS bag
2.0 format specification (record opcodes, `name=value` header fields, little-endian lengths).
"""

from __future__ import annotations

import importlib
import io
import struct
from importlib.metadata import version
from pathlib import Path
from typing import TYPE_CHECKING

import pytest
from rosbags.rosbag1 import Reader, ReaderError, Writer
from rosbags.typesys import Stores, get_typestore

if TYPE_CHECKING:
    from mboreplay.ingest.rosbags_internals import RecordHeader

ROSBAGS = version("rosbags")
#: Every non-public rosbags name that mboreplay imports (all through rosbags_internals).
USED = {
    "rosbags.rosbag1.reader": ("Header", "RecordType", "normalize"),
    "rosbags.typesys.msg": ("normalize_msgtype",),
}
TOPIC = "/robot_1/state"
TIMES_NS = (1_700_000_000_123_456_789, 1_700_000_000_223_456_789)


def changed(what: str) -> str:
    """The failure message: what changed in rosbags, and where mboreplay must adapt."""
    return (
        f"rosbags {ROSBAGS}: {what}. mboreplay/ingest/rosbags_internals.py relies on it"
        " (the recovery scan of cut-off ROS 1 bags); adapt it, or bound rosbags below this"
        " version in pyproject.toml"
    )


def test_the_names_exist() -> None:
    for module, names in USED.items():
        mod = importlib.import_module(module)
        for name in names:
            assert hasattr(mod, name), changed(f"{module}.{name} is gone")
    importlib.import_module("mboreplay.ingest.rosbags_internals")


@pytest.fixture(scope="module")
def bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Two std_msgs/Int8 messages on one topic, written by rosbags (uncompressed chunks)."""
    store = get_typestore(Stores.ROS1_NOETIC)
    path = tmp_path_factory.mktemp("internals") / "two.bag"
    Int8 = store.types["std_msgs/msg/Int8"]
    with Writer(path) as w:
        conn = w.add_connection(TOPIC, "std_msgs/msg/Int8", typestore=store)
        for k, t_ns in enumerate(TIMES_NS):
            w.write(conn, t_ns, store.serialize_ros1(Int8(data=k + 5), "std_msgs/msg/Int8"))
    return path


def records(buf: io.BytesIO) -> list[tuple[RecordHeader, bytes]]:
    """(header, data) of every record in `buf`, parsed with the adapter's header reader."""
    from mboreplay.ingest.rosbags_internals import read_header

    out: list[tuple[RecordHeader, bytes]] = []
    while buf.read(1):
        buf.seek(-1, io.SEEK_CUR)
        header = read_header(buf)
        (dlen,) = struct.unpack("<I", buf.read(4))
        out.append((header, buf.read(dlen)))
    return out


def test_record_types_are_the_format_opcodes() -> None:
    from mboreplay.ingest.rosbags_internals import RecordType

    spec = {"MSGDATA": 2, "BAGHEADER": 3, "IDXDATA": 4, "CHUNK": 5, "CHUNK_INFO": 6}
    spec["CONNECTION"] = 7
    for name, op in spec.items():
        assert getattr(RecordType, name, None) == op, changed(f"RecordType.{name} is not {op}")


def test_record_headers_parse_as_the_scan_reads_them(bag: Path) -> None:
    from mboreplay.ingest.rosbags_internals import RecordHeader, RecordType, read_header

    data = bag.read_bytes()
    assert data.startswith(b"#ROSBAG V2.0\n")
    top = records(io.BytesIO(data[13:]))
    for header, _ in top:
        assert isinstance(header, RecordHeader), changed("Header.read returns another type")
    ops = [h.get_uint8("op") for h, _ in top]
    assert ops[:2] == [RecordType.BAGHEADER, RecordType.CHUNK], changed(f"record ops {ops}")
    chunk, body = top[1]
    assert chunk.get_string("compression") == "none", changed("get_string on a chunk header")
    inner = records(io.BytesIO(body))
    kinds = [h.get_uint8("op") for h, _ in inner]
    assert kinds == [RecordType.CONNECTION, RecordType.MSGDATA, RecordType.MSGDATA], changed(
        f"chunk record ops {kinds}"
    )
    conn, conn_data = inner[0]
    assert conn.get_uint32("conn") == 0, changed("get_uint32 on a connection header")
    assert conn.get_string("topic") == TOPIC, changed("get_string on a connection header")
    # The data of a connection record is a second header, read as the scan reads it.
    second = read_header(io.BytesIO(struct.pack("<I", len(conn_data)) + conn_data))
    assert second.get_string("type") == "std_msgs/Int8", changed("connection data header")
    assert "int8 data" in second.get_string("message_definition"), changed("message_definition")
    for (msg, raw), t_ns, value in zip(inner[1:], TIMES_NS, (5, 6), strict=True):
        assert msg.get_uint32("conn") == 0, changed("get_uint32 on a message header")
        assert msg.get_time("time") == t_ns, changed("get_time is not the stamp in ns")
        assert raw == bytes([value]), changed("message data")


def test_damaged_headers_raise_reader_error() -> None:
    """The scan finds a cut where the header parser raises ReaderError (or struct.error)."""
    from mboreplay.ingest.rosbags_internals import read_header

    whole = b"op=\x02"
    framed = struct.pack("<I", 4 + len(whole)) + struct.pack("<I", len(whole)) + whole
    assert read_header(io.BytesIO(framed)).get_uint8("op") == 2, changed("Header.read")
    for cut in (framed[:2], framed[:-1]):
        with pytest.raises(ReaderError):
            read_header(io.BytesIO(cut))
    with pytest.raises(ReaderError):
        read_header(io.BytesIO(framed)).get_uint32("conn")  # a field that is not there


def test_name_normalisers() -> None:
    from mboreplay.ingest.rosbags_internals import normalize_msgtype, normalize_topic

    assert normalize_topic("//robot_1//state/") == "/robot_1/state", changed("normalize")
    assert normalize_topic("robot_1/state") == "robot_1/state", changed("normalize")
    assert normalize_msgtype("std_msgs/Int8") == "std_msgs/msg/Int8", changed("normalize_msgtype")
    assert normalize_msgtype("std_msgs/msg/Int8") == "std_msgs/msg/Int8", changed(
        "normalize_msgtype"
    )


def test_reader_offset_follows_streaming(bag: Path) -> None:
    from mboreplay.ingest.rosbags_internals import reader_offset

    reader = Reader(bag)
    reader.open()
    assert hasattr(reader, "bio"), changed("Reader.bio (the open file) is gone")
    stream = reader.messages()
    next(stream)
    assert 13 < reader_offset(reader) <= bag.stat().st_size, changed("Reader.bio position")
    reader.close()
    assert reader_offset(reader) == 0, changed("Reader.bio is not None once closed")

"""The non-public parts of rosbags that ingestion relies on, behind this one adapter.

rosbags' ROS 1 reader needs a bag's index; the recovery scan of a cut-off bag (`rosbag1`)
parses the records itself with rosbags' record-header parser, record opcodes and name
normalisers, which rosbags does not export. The reader's file handle gives where streaming
stopped. No other module imports these; `tests/test_rosbags_internals.py` checks that they
still exist and behave as used here, so a rosbags upgrade that changes them fails loudly.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from rosbags.rosbag1.reader import Header, RecordType, normalize
from rosbags.typesys.msg import normalize_msgtype

if TYPE_CHECKING:
    from typing import BinaryIO

    from rosbags.rosbag1 import Reader

__all__ = [
    "RecordHeader",
    "RecordType",
    "normalize_msgtype",
    "normalize_topic",
    "read_header",
    "reader_offset",
]

#: A ROS 1 record header: a dict of field name → bytes, with typed getters (`get_uint8`,
#: `get_uint32`, `get_string`, `get_time` in ns) that raise rosbags' ReaderError.
RecordHeader = Header


def read_header(src: BinaryIO) -> RecordHeader:
    """The record header at the position of `src` (length-prefixed `name=value` fields).

    Raises rosbags' ReaderError when the header is cut short or malformed.
    """
    return Header.read(src)


def normalize_topic(name: str) -> str:
    """A topic name as rosbags' ROS 1 reader spells it (duplicate and trailing `/` removed)."""
    return normalize(name)


def reader_offset(reader: Reader) -> int:
    """Where an open rosbags ROS 1 reader's file handle is (bytes), 0 once closed."""
    return reader.bio.tell() if reader.bio else 0

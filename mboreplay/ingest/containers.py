"""The supported containers: which one a path is, opening it as a Source, and what it holds.

`detect` tells a ROS 1 bag, a rosbag2 directory, an MCAP file and a CSV file apart (or says
what the path is instead); `open_source` hands a message container to its module (`rosbag1`,
`rosbag2`, `mcapfile`); `survey` lists what a container holds without a profile (`info`
without joint data). CSV is no message container: `csvlog` reads it straight into a JointLog.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from mboreplay.errors import LogFormatError
from mboreplay.ingest.mcapfile import MCAP_MAGIC, open_mcap
from mboreplay.ingest.rosbag1 import BAG_MAGIC, open_rosbag1
from mboreplay.ingest.rosbag2 import SQLITE_MAGIC, open_rosbag2
from mboreplay.ingest.source import Source, TopicCount

if TYPE_CHECKING:
    from collections.abc import Iterable
    from pathlib import Path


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
    own_index: bool = True,
) -> Source:
    """Open a bag, rosbag2 directory or MCAP file for raw reading.

    `own_index`: read a ROS 1 bag's index with numpy (`bagindex`), not through rosbags.
    """
    kind = detect(path)
    dirs = list(msg_dirs)
    if kind == "bag":
        return open_rosbag1(path, allow_partial, dirs, distro, own_index=own_index)
    if kind == "rosbag2":
        return open_rosbag2(path, allow_partial, dirs, distro)
    if kind == "mcap":
        return open_mcap(path, allow_partial, dirs, distro, fmt=None)
    raise LogFormatError(f"{path}: a {kind} file has no topics")


def survey(
    path: Path,
    *,
    allow_partial: bool = False,
    msg_dirs: Iterable[Path] = (),
    distro: str | None = None,
    strict: bool = False,
) -> dict[str, Any]:
    """What a container holds, without a profile.

    Topics, types, counts, rates, and whether each topic's first message decodes with the type
    store (embedded or fallback); the damaged parts read past as warnings (`strict`: an error).
    """
    source = open_source(path, allow_partial=allow_partial, msg_dirs=msg_dirs, distro=distro)
    counters: dict[str, TopicCount] = {}
    first: dict[str, bytes] = {}
    for topic, t_ns, raw in source.messages():
        counters.setdefault(topic, TopicCount()).see(t_ns)
        first.setdefault(topic, raw)
    if strict:
        source.refuse_repairs()
    topics = []
    for name, info in source.topics.items():
        c = counters.get(name, TopicCount())
        decodes = None
        if name in first:
            decode = source.store.deserialize_cdr if info.cdr else source.store.deserialize_ros1
            try:
                decode(first[name], info.msgtype)
                decodes = True
            except Exception:  # any decoder failure means "not decodable"; reported, not raised
                decodes = False
        topics.append(
            {
                "name": name,
                "type": info.msgtype,
                "encoding": info.encoding or ("cdr" if info.cdr else "ros1"),
                "count": c.count,
                "rate_hz": c.rate_hz,
                "decodes": decodes,
            }
        )
    for name, info in source.undecodable.items():
        if name not in source.topics:  # a topic in another encoding: listed, never decoded
            topics.append({"name": name, "type": info.msgtype, "encoding": info.encoding,
                           "count": info.count, "rate_hz": 0.0, "decodes": False})
    return {
        "path": str(path),
        "format": source.format,
        "definitions": source.definitions,
        "topics": topics,
        "partial": source.partial,
        "warnings": [r["text"] for r in source.repairs],
    }

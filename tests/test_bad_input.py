"""Bad input through the real CLI (DESIGN.md, "Errors the user will meet").

Every bad input gets exit code 2 and exactly one line on stderr that names the file, says what
was wrong and what was found, and no traceback (`--debug` shows one). Inputs are never
modified, and no half-written cache file is left behind. Repairs of stamps and values are
always reported in `warnings`.

The truth for cut-off logs is independent of the reader under test: for ROS 1 bags and MCAP
(uncompressed chunks), where each ground-truth message's bytes end in the whole file; for
rosbag2 sqlite3, which pages of the whole database SQLite's own `dbstat` table puts each row on.
"""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import sqlite3
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rosbags.typesys import get_types_from_msg

from mboreplay.errors import ProfileError, TruncatedLogError
from mboreplay.ingest import ingest
from mboreplay.ingest.containers import open_source
from mboreplay.log import JointLog
from mboreplay.quadsdk import Builders
from mboreplay.record import FORMATS, LogWriter
from mboreplay.sim.synthetic import Written, write_synthetic_log

SHARED = Path(__file__).resolve().parents[2] / "shared" / "thirdparty"
needs_shared = pytest.mark.skipif(
    not SHARED.is_dir(), reason=f"{SHARED} is absent (only CI and developers have it)"
)

DURATION_S = 0.3  # 150 samples at 500 Hz: one chunk in every format, written in ~0.3 s
RATE_HZ = 500.0
GROUND_TRUTH = "/robot_1/state/ground_truth"
SUFFIX = {"bag": ".bag", "mcap-ros1": ".mcap", "mcap-ros2": ".mcap"}
JOINTS_MSG = (
    "std_msgs/Header header\nstring[] name\nfloat64[] position\nfloat64[] velocity\n"
    "float64[] effort\n"
)
ERROR_PREFIX = "mboreplay: error: "
Row = tuple[int, np.ndarray, np.ndarray, np.ndarray]  # header stamp ns, q, qd, tau


# ----------------------------------------------------------------------------- helpers
@pytest.fixture(autouse=True)
def _cache_in_tmp(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    cache = tmp_path / "cache"
    monkeypatch.setenv("MBOREPLAY_CACHE_DIR", str(cache))
    return cache


def run_cli(args: list[Any], cwd: Path) -> subprocess.CompletedProcess[str]:
    """`python -m mboreplay ARGS` with the cache under `cwd` (never the user's)."""
    env = {**os.environ, "MBOREPLAY_CACHE_DIR": str(cwd / "cache")}
    return subprocess.run(
        [sys.executable, "-m", "mboreplay", *map(str, args)],
        capture_output=True,
        text=True,
        env=env,
        cwd=cwd,
        timeout=300,
        check=False,
    )


def one_line_error(result: subprocess.CompletedProcess[str], path: Path, *found: str) -> str:
    """The single stderr line of a bad-input failure; it names `path` and each of `found`."""
    assert result.returncode == 2, (result.returncode, result.stderr)
    assert "Traceback" not in result.stderr, result.stderr
    lines = result.stderr.splitlines()
    assert len(lines) == 1, result.stderr
    line = lines[0]
    assert line.startswith(ERROR_PREFIX), line
    assert str(path) in line, line
    for text in found:
        assert text in line, (text, line)
    assert result.stdout == ""
    return line


def debug_shows_traceback(args: list[Any], cwd: Path, error: str) -> None:
    result = run_cli(["--debug", *args], cwd)
    assert result.returncode != 0
    assert "Traceback (most recent call last)" in result.stderr, result.stderr
    assert error in result.stderr


def digest(path: Path) -> dict[str, str]:
    """SHA-256 of a file, or of every file under a directory."""
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    return {str(f): hashlib.sha256(f.read_bytes()).hexdigest() for f in files}


def assert_cache_clean(cache: Path, entries: int | None = None) -> None:
    """No temporary or half-written file in the cache; every entry loads.

    The `seen` markers (empty files: which logs, by path and stat, to hash before decoding)
    are not entries.
    """
    files = [p for p in cache.rglob("*") if p.is_file()] if cache.exists() else []
    markers = [p for p in files if p.parent.name == "seen" and p.parent.parent == cache]
    assert all(p.stat().st_size == 0 for p in markers), markers
    files = [p for p in files if p not in markers]
    assert all(p.suffix == ".npz" and not p.name.startswith(".") for p in files), files
    for p in files:
        JointLog.load(p)
    if entries is not None:
        assert len(files) == entries, files


def copy_log(src: Path, dst: Path) -> Path:
    if src.is_dir():
        shutil.copytree(src, dst)
    else:
        shutil.copyfile(src, dst)
    return dst


def data_file(log: Path) -> Path:
    """The file that holds the messages (inside a rosbag2 directory)."""
    if not log.is_dir():
        return log
    return next(p for p in sorted(log.iterdir()) if p.suffix in (".db3", ".mcap"))


def write_joint_state_log(
    path: Path,
    fmt: str,
    names: list[str],
    rows: list[Row],
    topic: str = "/joint_states",
) -> Path:
    """A sensor_msgs/JointState log: (header stamp ns, q, qd, tau) per message, received in
    order 1 ms after the previous one (the receive times always increase)."""
    with LogWriter(path, fmt) as w:
        b = Builders(w.store)
        t = w.topic(topic, "sensor_msgs/msg/JointState")
        for k, (stamp, q, qd, tau) in enumerate(rows):
            w.write(
                t,
                1_700_000_000_000_000_000 + k * 1_000_000,
                b.joint_state(stamp, names, q, qd, tau),
            )
    return path


# ----------------------------------------------------------------------- truncated logs
@pytest.fixture(scope="module")
def whole_logs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[Path, Written]]:
    base = tmp_path_factory.mktemp("whole")
    return {
        fmt: (path, write_synthetic_log(path, fmt, duration_s=DURATION_S, rate_hz=RATE_HZ))
        for fmt in FORMATS
        for path in [base / f"{fmt}{SUFFIX.get(fmt, '')}"]
    }


def header_end(fmt: str, blob: bytes) -> int:
    """Where the container's header ends (for sqlite3: its first page, which holds it)."""
    if fmt == "bag":  # magic line, then the bag header record: header and data, each sized
        pos = len(b"#ROSBAG V2.0\n")
        pos += 4 + int.from_bytes(blob[pos : pos + 4], "little")
        return pos + 4 + int.from_bytes(blob[pos : pos + 4], "little")
    if fmt == "rosbag2-sqlite3":
        page = int.from_bytes(blob[16:18], "big")
        return 65536 if page == 1 else page
    return 8 + 9 + int.from_bytes(blob[9:17], "little")  # MCAP magic, Header record


def payload_ends(log: Path, blob: bytes) -> list[int]:
    """File offset where each ground-truth message's serialized bytes end, in order."""
    ends, pos = [], 0
    for topic, _, raw in open_source(log).messages():
        if topic == GROUND_TRUTH:
            at = blob.find(raw, pos)
            assert at >= 0
            pos = at + len(raw)
            ends.append(pos)
    return ends


def sqlite_rows_before(db: Path, cut: int) -> int | None:
    """How many message rows, in id order, lie on whole pages below `cut` (None: no dbstat)."""
    con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
    try:
        page = con.execute("PRAGMA page_size").fetchone()[0]
        pages = con.execute(
            "SELECT path, pageno, pagetype, ncell FROM dbstat WHERE name = 'messages' ORDER BY path"
        ).fetchall()
    except sqlite3.OperationalError:
        return None
    finally:
        con.close()
    readable = cut // page  # pages 1..readable are whole
    count = leaf_start = 0
    for path, pageno, kind, ncell in pages:  # in key order: a parent, then its children
        if kind == "internal":
            if pageno > readable:
                break
        elif kind == "leaf":
            if pageno > readable:
                break
            leaf_start, count = count, count + ncell
        elif pageno > readable:  # an overflow page of cell N of the last leaf: '/00a/N+k'
            count = leaf_start + int(path.rsplit("/", 1)[1].split("+")[0], 16)
            break
    return count


def expected_whole(fmt: str, log: Path, cut: int) -> int | None:
    """Ground-truth messages wholly before `cut`, from the whole log (None: unknown)."""
    blob = data_file(log).read_bytes()
    if fmt != "rosbag2-sqlite3":
        return sum(end <= cut for end in payload_ends(log, blob))
    rows = sqlite_rows_before(data_file(log), cut)
    if rows is None:
        return None
    con = sqlite3.connect(f"file:{data_file(log)}?mode=ro", uri=True)
    try:
        (k,) = con.execute(
            "SELECT count(*) FROM (SELECT topic_id FROM messages ORDER BY id LIMIT ?)"
            " WHERE topic_id = (SELECT id FROM topics WHERE name = ?)",
            (rows, GROUND_TRUTH),
        ).fetchone()
    finally:
        con.close()
    return k


CUTS = {
    # a fraction of the data file, or a named point
    "after-header": None,
    "first-chunk-10%": 0.10,  # the 0.3 s logs hold one chunk: this cuts inside it
    "60%": 0.60,
    "last-byte": "last",
}


def cut_point(fmt: str, blob: bytes, where: str) -> int:
    spec = CUTS[where]
    if spec is None:
        return header_end(fmt, blob)
    if spec == "last":
        return len(blob) - 1
    return int(len(blob) * spec)


def make_cut(whole: Path, tmp: Path, fmt: str, where: str) -> tuple[Path, int]:
    log = copy_log(whole, tmp / f"cut{SUFFIX.get(fmt, '')}")
    target = data_file(log)
    cut = cut_point(fmt, target.read_bytes(), where)
    with target.open("r+b") as f:
        f.truncate(cut)
    return log, cut


@pytest.mark.parametrize("where", list(CUTS))
@pytest.mark.parametrize("fmt", FORMATS)
def test_truncated_log(
    fmt: str, where: str, whole_logs: dict[str, tuple[Path, Written]], tmp_path: Path
) -> None:
    whole, written = whole_logs[fmt]
    log, cut = make_cut(whole, tmp_path, fmt, where)
    before = digest(log)
    expected = expected_whole(fmt, whole, cut)

    with pytest.raises(TruncatedLogError) as exc:
        ingest(log, use_cache=False)
    offset, read = exc.value.offset, exc.value.messages_read
    assert offset <= cut  # reading stops at or before the end of what is left
    if fmt != "rosbag2-sqlite3":  # the first record it could not read starts after the last
        ends = payload_ends(whole, data_file(whole).read_bytes())  # whole message
        assert offset >= max([0, *(e for e in ends if e <= cut)])

    one_line_error(
        run_cli(["info", log, "--json"], tmp_path),
        log,
        "cut off",
        f"byte {offset}",
        f"after {read} whole messages",
    )

    if where == "after-header":
        assert read == 0
    if expected == 0 or where == "after-header":
        # Nothing whole before the cut: --allow-partial cannot help, and says so.
        with pytest.raises((TruncatedLogError, ProfileError)):
            ingest(log, use_cache=False, allow_partial=True)
        one_line_error(run_cli(["info", log, "--json", "--allow-partial"], tmp_path), log)
    else:
        part = ingest(log, use_cache=False, allow_partial=True)
        k = len(part)
        assert k > 0
        if expected is not None:
            assert k == expected, (k, expected)
        else:  # no dbstat in this SQLite: at least a prefix, and fewer than all
            assert k <= len(written.q)
        assert np.array_equal(part.q, written.q[:k])
        assert np.array_equal(part.qd, written.qd[:k])
        assert np.array_equal(part.tau, written.tau[:k])
        assert part.meta.partial == {
            "offset": offset,
            "messages_read": read,
            "error": part.meta.partial["error"],
        }
        assert any(
            f"cut off at byte {offset}" in w and f"{read} whole messages" in w
            for w in part.meta.warnings
        )
        if where == "60%":
            result = run_cli(["info", log, "--json", "--allow-partial"], tmp_path)
            assert result.returncode == 0, result.stderr
            rec = json.loads(result.stdout)
            assert rec["streams"]["joints"]["count"] == k
            assert any(f"cut off at byte {offset}" in w for w in rec["warnings"])
            assert_cache_clean(tmp_path / "cache", entries=1)
    if where == "60%":
        debug_shows_traceback(["info", log], tmp_path, "TruncatedLogError")
    assert digest(log) == before
    assert_cache_clean(tmp_path / "cache", entries=None)


def test_truncated_log_leaves_no_cache_entry(
    whole_logs: dict[str, tuple[Path, Written]], tmp_path: Path
) -> None:
    log, _ = make_cut(whole_logs["bag"][0], tmp_path, "bag", "60%")
    one_line_error(run_cli(["info", log], tmp_path), log, "cut off")
    assert_cache_clean(tmp_path / "cache", entries=0)


# ---------------------------------------------------------------------- no joint data
def _assert_no_joints(log: Path, tmp_path: Path) -> None:
    before = digest(log)
    source = open_source(log)
    assert source.topics
    line = one_line_error(
        run_cli(["info", log, "--json"], tmp_path),
        log,
        "no joint data",
        "profiles tried",
        "quad-sdk",
        "joint-state",
    )
    for topic in source.topics.values():
        assert f"{topic.name} ({topic.msgtype})" in line
    debug_shows_traceback(["info", log], tmp_path, "ProfileError")
    assert digest(log) == before
    assert_cache_clean(tmp_path / "cache", entries=0)


def test_no_joint_data_written(tmp_path: Path) -> None:
    log = tmp_path / "chatter.mcap"
    with LogWriter(log, "mcap-ros2") as w:
        b = Builders(w.store)
        chatter = w.topic("/chatter", "std_msgs/msg/String")
        mode = w.topic("/mode", "std_msgs/msg/UInt8")
        for k in range(20):
            w.write(chatter, 1_000_000_000 + k * 2_000_000, b.string(f"hello {k}"))
            w.write(mode, 1_000_000_000 + k * 2_000_000, b.uint8(1))
    _assert_no_joints(log, tmp_path)


@needs_shared
@pytest.mark.parametrize("name", ["evo/nav2_turtlebot.mcap", "plotjuggler/rosbag2_test"])
def test_no_joint_data_real(name: str, tmp_path: Path) -> None:
    _assert_no_joints(SHARED / name, tmp_path)


# ----------------------------------------------------------- bags without definitions
def _assert_fallback_decodes(log: Path) -> set[str]:
    source = open_source(log)
    assert source.definitions == "fallback"
    first: dict[str, bytes] = {}
    for topic, _, raw in source.messages():
        first.setdefault(topic, raw)
    assert first
    for topic, raw in first.items():
        info = source.topics[topic]
        decode = source.store.deserialize_cdr if info.cdr else source.store.deserialize_ros1
        msg = decode(raw, info.msgtype)
        assert type(msg).__name__ == info.msgtype.replace("/", "__")
    return set(first)


def _strip_definitions(bag: Path) -> None:
    """Drop the type definitions rosbags stores in a rosbag2 sqlite3 bag (its
    message_definitions table), as older recorders and some tools write bags."""
    con = sqlite3.connect(data_file(bag))
    try:
        assert con.execute("SELECT count(*) FROM message_definitions").fetchone()[0] > 0
        con.execute("DELETE FROM message_definitions")
        con.commit()
    finally:
        con.close()


def test_fallback_definitions_written(tmp_path: Path) -> None:
    names = [f"joint_{i}" for i in range(3)]
    rows = [
        (1_000_000_000 + k * 2_000_000, np.full(3, k * 0.1), np.zeros(3), np.ones(3))
        for k in range(50)
    ]
    log = write_joint_state_log(tmp_path / "nodefs", "rosbag2-sqlite3", names, rows)
    _strip_definitions(log)
    assert _assert_fallback_decodes(log) == {"/joint_states"}
    result = run_cli(["info", log, "--json"], tmp_path)
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout)["joints"] == names


@needs_shared
def test_fallback_definitions_real() -> None:
    log = SHARED / "plotjuggler" / "rosbag2_test"
    decoded = _assert_fallback_decodes(log)
    counted = {t.name for t in open_source(log).topics.values() if t.count}
    assert decoded == counted  # every topic that has messages decodes


# ------------------------------------------------------------------- unknown types
@pytest.fixture
def custom_type_bag(tmp_path: Path) -> tuple[Path, Path, Path, np.ndarray]:
    """A rosbag2 sqlite3 bag of my_msgs/msg/Joints on /my_joints (definitions embedded),
    a TOML profile that reads it, and a --msg-dir with the definition."""
    bag = tmp_path / "custom"
    q = np.arange(100 * 3, dtype=np.float64).reshape(100, 3) * 1e-3
    with LogWriter(bag, "rosbag2-sqlite3") as w:
        w.store.register(get_types_from_msg(JOINTS_MSG, "my_msgs/msg/Joints"))
        b = Builders(w.store)
        joints = w.store.types["my_msgs/msg/Joints"]
        topic = w.topic("/my_joints", "my_msgs/msg/Joints")
        for k in range(len(q)):
            stamp = 1_000_000_000 + k * 2_000_000
            w.write(
                topic,
                stamp,
                joints(
                    header=b.header(stamp),
                    name=["a", "b", "c"],
                    position=q[k],
                    velocity=-q[k],
                    effort=2 * q[k],
                ),
            )
    profile = tmp_path / "my.toml"
    profile.write_text(
        '[profile]\nbase = "joint-state"\n\n[topics]\njoints = "/my_joints"\n', encoding="utf-8"
    )
    msg_dir = tmp_path / "msgs"
    (msg_dir / "my_msgs" / "msg").mkdir(parents=True)
    (msg_dir / "my_msgs" / "msg" / "Joints.msg").write_text(JOINTS_MSG, encoding="utf-8")
    return bag, profile, msg_dir, q


def test_custom_type_embedded_definition(
    custom_type_bag: tuple[Path, Path, Path, np.ndarray], tmp_path: Path
) -> None:
    bag, profile, _, q = custom_type_bag
    result = run_cli(["info", bag, "--json", "--profile", profile], tmp_path)
    assert result.returncode == 0, result.stderr
    assert json.loads(result.stdout)["joints"] == ["a", "b", "c"]
    assert np.array_equal(ingest(bag, profile, use_cache=False).q, q)


def test_unknown_type_then_msg_dir(
    custom_type_bag: tuple[Path, Path, Path, np.ndarray], tmp_path: Path
) -> None:
    bag, profile, msg_dir, q = custom_type_bag
    _strip_definitions(bag)
    before = digest(bag)
    line = one_line_error(
        run_cli(["info", bag, "--json", "--profile", profile], tmp_path),
        bag,
        "my_msgs/msg/Joints",
        "/my_joints",
        "no definition",
    )
    assert "--msg-dir" in line
    debug_shows_traceback(["info", bag, "--profile", profile], tmp_path, "ProfileError")
    assert_cache_clean(tmp_path / "cache", entries=0)

    result = run_cli(["info", bag, "--json", "--profile", profile, "--msg-dir", msg_dir], tmp_path)
    assert result.returncode == 0, result.stderr
    rec = json.loads(result.stdout)
    assert rec["joints"] == ["a", "b", "c"]
    assert rec["streams"]["joints"]["count"] == len(q)
    log = ingest(bag, profile, msg_dirs=[msg_dir], use_cache=False)
    assert np.array_equal(log.q, q)
    assert np.array_equal(log.qd, -q)
    assert digest(bag) == before
    assert_cache_clean(tmp_path / "cache", entries=1)


# ----------------------------------------------------------- joint names vs the model
SPIRIT_JOINTS = {str(i) for i in range(12)}  # the Quad-SDK Spirit URDF names its joints 0..11


def _listed(line: str) -> set[str]:
    """The quoted names inside the [...] lists of a message."""
    return {
        name
        for group in re.findall(r"\[([^\]]*)\]", line)
        for name in re.findall(r"['\"]([^'\"]*)['\"]", group)
    }


@pytest.fixture
def six_joint_log(tmp_path: Path) -> Path:
    names = [f"joint_{i}" for i in range(6)]
    rows = [
        (1_000_000_000 + k * 2_000_000, np.full(6, 0.01 * k), np.zeros(6), np.zeros(6))
        for k in range(100)
    ]
    return write_joint_state_log(tmp_path / "six.bag", "bag", names, rows)


def _assert_mismatch(log: Path, tmp_path: Path) -> str:
    before = digest(log)
    result = run_cli(["info", log, "--model", "spirit", "--json"], tmp_path)
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr
    lines = result.stderr.splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith(ERROR_PREFIX)
    names = _listed(lines[0])
    assert {f"joint_{i}" for i in range(6)} <= names, lines[0]
    assert names >= SPIRIT_JOINTS, lines[0]
    debug_shows_traceback(["info", log, "--model", "spirit"], tmp_path, "ModelMismatchError")
    assert digest(log) == before
    assert_cache_clean(tmp_path / "cache")
    return lines[0]


def test_model_mismatch_lists_both_sets(six_joint_log: Path, tmp_path: Path) -> None:
    _assert_mismatch(six_joint_log, tmp_path)


@needs_shared
def test_model_mismatch_real(tmp_path: Path) -> None:
    _assert_mismatch(SHARED / "plotjuggler" / "fake_joint_state.bag", tmp_path)


def test_model_mismatch_names_the_log(six_joint_log: Path, tmp_path: Path) -> None:
    assert str(six_joint_log) in _assert_mismatch(six_joint_log, tmp_path)


# ------------------------------------------------------------ not a log at all
def _bad_dir(tmp: Path) -> tuple[Path, tuple[str, ...]]:
    d = tmp / "holiday"
    d.mkdir()
    (d / "notes.txt").write_text("not a bag\n", encoding="utf-8")
    return d, ("not a rosbag2", "no metadata.yaml", "notes.txt")


def _empty(tmp: Path) -> tuple[Path, tuple[str, ...]]:
    p = tmp / "empty.bag"
    p.write_bytes(b"")
    return p, ("empty", "0 bytes")


def _png(tmp: Path) -> tuple[Path, tuple[str, ...]]:
    p = tmp / "picture.bag"
    p.write_bytes(b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR" + bytes(64))
    return p, ("not a log", "PNG", f"({p.stat().st_size} bytes)")


def _random(tmp: Path) -> tuple[Path, tuple[str, ...]]:
    p = tmp / "noise.bag"
    p.write_bytes(np.random.default_rng(7).integers(0, 256, 4096, dtype=np.uint8).tobytes())
    return p, ("not a log", "(4096 bytes)")


def _random_mcap(tmp: Path) -> tuple[Path, tuple[str, ...]]:
    p = tmp / "noise.mcap"
    p.write_bytes(np.random.default_rng(8).integers(0, 256, 4096, dtype=np.uint8).tobytes())
    return p, ("not a log", "(4096 bytes)")


def _readme(tmp: Path) -> tuple[Path, tuple[str, ...]]:
    p = tmp / "README.md"
    p.write_text("# A robot\n\nSome notes.\n", encoding="utf-8")
    return p, ("not a log", "# A robot")


def _missing(tmp: Path) -> tuple[Path, tuple[str, ...]]:
    return tmp / "nowhere" / "run.bag", ("no such file",)


def _bad_metadata(tmp: Path) -> tuple[Path, tuple[str, ...]]:
    d = tmp / "badmeta"
    d.mkdir()
    (d / "metadata.yaml").write_text("rosbag2_bagfile_information: [\n", encoding="utf-8")
    return d, ("metadata.yaml", "not a rosbag2 metadata file")


def _not_sqlite(tmp: Path) -> tuple[Path, tuple[str, ...]]:
    names = ["a"]
    rows = [
        (1_000_000_000 + k * 2_000_000, np.zeros(1), np.zeros(1), np.zeros(1)) for k in range(5)
    ]
    bag = write_joint_state_log(tmp / "swapped", "rosbag2-sqlite3", names, rows)
    data_file(bag).write_bytes(b"PK\x03\x04" + bytes(4092))  # a zip where the db should be
    return bag, ("not an SQLite database", "PK")


NOT_LOGS = {
    "directory": _bad_dir,
    "empty-file": _empty,
    "png-as-bag": _png,
    "random-bytes-bag": _random,
    "random-bytes-mcap": _random_mcap,
    "readme": _readme,
    "nonexistent": _missing,
    "bad-metadata-yaml": _bad_metadata,
    "rosbag2-without-database": _not_sqlite,
}


@pytest.mark.parametrize("case", list(NOT_LOGS))
def test_not_a_log(case: str, tmp_path: Path) -> None:
    inputs = tmp_path / "inputs"
    inputs.mkdir()
    path, found = NOT_LOGS[case](inputs)
    before = digest(path) if path.exists() else {}
    one_line_error(run_cli(["info", path, "--json"], tmp_path), path, *found)
    debug_shows_traceback(["info", path], tmp_path, "LogFormatError")
    assert (digest(path) if path.exists() else {}) == before
    assert not (inputs / "nowhere").exists()
    assert_cache_clean(tmp_path / "cache", entries=0)


# ------------------------------------------------ stamps and values that need repair
N_SAMPLES = 200  # 0.4 s at 500 Hz
NAN_ROWS = (30, 60, 90)  # single rows apart: masking them leaves no gap
GAP_AFTER = 120  # 50 ms without samples after this one
GAP_NS = 50_000_000


def _repair_case() -> tuple[list[Row], np.ndarray, np.ndarray]:
    """Messages whose header stamps go backwards once, repeat once and stop for 50 ms, and
    three of which hold NaN or inf; with the stamps and positions a repaired log must hold."""
    stamps = 2_000_000_000 + np.arange(N_SAMPLES, dtype=np.int64) * 2_000_000
    stamps[GAP_AFTER + 1 :] += GAP_NS
    q = np.arange(N_SAMPLES, dtype=np.float64)[:, None] * 1e-3 + np.arange(4)[None, :]
    bad = dict(
        zip(NAN_ROWS, [("q", 2, np.nan), ("qd", 0, np.inf), ("tau", 3, -np.inf)], strict=True)
    )

    def row(k: int, q_k: np.ndarray | None = None) -> Row:
        values = {"q": (q[k] if q_k is None else q_k).copy(), "qd": np.zeros(4), "tau": np.ones(4)}
        if k in bad:
            name, col, value = bad[k]
            values[name][col] = value
        return int(stamps[k]), values["q"], values["qd"], values["tau"]

    order = list(range(N_SAMPLES))
    order[10], order[11] = 11, 10  # received out of order: the stamp goes backwards once
    rows = []
    for k in order:
        if k == 20:  # sent twice with the same stamp; the second one is the good one
            rows.append(row(k, q_k=q[k] + 100.0))
        rows.append(row(k))
    keep = [k for k in range(N_SAMPLES) if k not in NAN_ROWS]
    return rows, stamps[keep], q[keep]


@pytest.mark.parametrize("fmt", FORMATS)
def test_stamps_and_values_repaired_and_reported(fmt: str, tmp_path: Path) -> None:
    rows, stamps, q = _repair_case()
    log = write_joint_state_log(
        tmp_path / f"repair{SUFFIX.get(fmt, '')}", fmt, ["j0", "j1", "j2", "j3"], rows
    )
    before = digest(log)

    result = run_cli(["info", log, "--json"], tmp_path)
    assert result.returncode == 0, result.stderr
    warnings = json.loads(result.stdout)["warnings"]
    joined = " | ".join(warnings)
    assert re.search(r"\b1 stamps went backwards", joined), joined
    assert re.search(r"\b1 samples with a duplicate stamp", joined), joined
    assert re.search(r"\b3 samples with NaN or inf dropped", joined), joined
    assert re.search(r"\b1 gaps in the samples", joined), joined
    assert all(w.startswith("/joint_states: ") for w in warnings), warnings

    log_in = ingest(log, use_cache=False)
    assert log_in.meta.warnings == warnings
    assert log_in.meta.time_base == "header"
    assert np.all(np.diff(log_in.t) > 0)  # sorted, no duplicates
    assert np.isfinite(log_in.q).all() and np.isfinite(log_in.qd).all()
    assert np.isfinite(log_in.tau).all()
    assert log_in.start_ns == stamps[0]
    # Stamps are exact integers in ns; t is (ns - start) * 1e-9, so only rounding differs.
    np.testing.assert_allclose(log_in.t, (stamps - stamps[0]) * 1e-9, rtol=0, atol=1e-12)
    assert np.array_equal(log_in.q, q)  # the last of the duplicated pair was kept
    t_before = (2_000_000_000 + GAP_AFTER * 2_000_000 - stamps[0]) * 1e-9
    t_after = t_before + (2_000_000 + GAP_NS) * 1e-9
    assert len(log_in.meta.gaps) == 1
    np.testing.assert_allclose(log_in.meta.gaps[0], (t_before, t_after), atol=1e-12)
    assert digest(log) == before
    assert_cache_clean(tmp_path / "cache", entries=1)


def test_a_terminated_simulation_leaves_no_partial_output(tmp_path: Path) -> None:
    """`kill` (SIGTERM) while `simulate` writes its log: the command unwinds as from Ctrl-C,
    says so, and the half-written log (a `.tmp-*` directory beside the output) is removed;
    no output appears. SIGTERM used to kill it where it stood, leaving the `.tmp-*`."""
    import signal
    import time

    out = tmp_path / "runs" / "x.bag"
    out.parent.mkdir()
    env = {**os.environ, "MBOREPLAY_CACHE_DIR": str(tmp_path / "cache")}
    proc = subprocess.Popen(
        [sys.executable, "-m", "mboreplay", "simulate", "mixed", "--duration", "60",
         "--out", str(out)], cwd=tmp_path, env=env, stdout=subprocess.PIPE,
        stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 120
        while not list(out.parent.glob(".tmp-*")):  # writing has begun
            assert proc.poll() is None and time.monotonic() < deadline, proc.poll()
            time.sleep(0.05)
        proc.send_signal(signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 128 + signal.SIGTERM, (proc.returncode, err)
    assert err.strip().splitlines()[-1] == "mboreplay: terminated", err
    assert "Traceback" not in err, err
    assert list(out.parent.iterdir()) == []

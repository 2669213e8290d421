"""Ingestion gives back exactly what was written, in every format and schema.

The logs are written with the rosbags and mcap writers (mboreplay.record), so the truth is the
arrays handed to the writer; comparisons are exact (bitwise) because nothing in between may
change a float64.
"""

from __future__ import annotations

import hashlib
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import xxhash
from rosbags.highlevel import AnyReader

from mboreplay.errors import ModelMismatchError
from mboreplay.ingest import ingest
from mboreplay.log import JointLog
from mboreplay.quadsdk import COMMAND_FIELDS, JOINT_NAMES, LEGS, Builders, legs_of
from mboreplay.record import FORMATS, LogWriter
from mboreplay.sim.synthetic import planned_contact, write_synthetic_log
from tests.conftest import log_path

INFO_KEYS = {
    "path",
    "format",
    "profile",
    "duration_s",
    "start_ns",
    "topics",
    "joints",
    "legs",
    "streams",
    "time_base",
    "written_by",
    "warnings",
}



def _xxh3(path: Path) -> str:
    """The content hash by xxHash's one-shot function, not the cache's streaming one."""
    return "xxh3-128:" + xxhash.xxh3_128_hexdigest(path.read_bytes())

def _sha(path: Path) -> str:
    files = sorted(path.rglob("*")) if path.is_dir() else [path]
    h = hashlib.sha256()
    for f in files:
        if f.is_file():
            h.update(f.read_bytes())
    return h.hexdigest()


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "mboreplay", *args], capture_output=True, text=True, check=False
    )


@pytest.mark.parametrize("legacy", [False, True], ids=["joint_torques", "body_wrenches"])
@pytest.mark.parametrize("fmt", FORMATS)
def test_roundtrip_exact(synthetic_logs, fmt: str, legacy: bool) -> None:
    path, w = synthetic_logs[(fmt, legacy)]
    before = _sha(path)
    log = ingest(path, use_cache=False)
    assert _sha(path) == before, "ingestion modified its input"
    assert log.meta.profile == "quad-sdk"
    assert log.meta.time_base == "header"
    assert log.joints == JOINT_NAMES
    assert log.start_ns == w.stamps_ns[0]
    np.testing.assert_array_equal(log.t, (w.stamps_ns - w.stamps_ns[0]) * 1e-9)
    for name, arr in (("q", w.q), ("qd", w.qd), ("tau", w.tau)):
        np.testing.assert_array_equal(getattr(log, name), arr, err_msg=name)
    s = log.streams
    np.testing.assert_array_equal(s["contact_grfs"].fields["contact"], w.contact)
    assert s["contact_grfs"].columns == LEGS == s["contact_plan"].columns
    assert s["contact_plan"].source.endswith("local_plan")
    obs = w.streams["observer_logged"]
    np.testing.assert_array_equal(s["observer_logged"].fields["tau"], obs["tau"])
    np.testing.assert_array_equal(s["observer_logged"].t, (obs["t_ns"] - w.stamps_ns[0]) * 1e-9)
    assert s["observer_logged"].columns == JOINT_NAMES
    for f in COMMAND_FIELDS:
        np.testing.assert_array_equal(s["command"].fields[f], w.streams["command"][f], err_msg=f)
    for f, arr in w.streams["body"].items():
        np.testing.assert_array_equal(s["body"].fields[f], arr, err_msg=f)
    np.testing.assert_array_equal(
        s["truth_tau_ext"].fields["tau"], w.streams["truth_tau_ext"]["tau"]
    )
    tc = w.streams["truth_contact"]
    np.testing.assert_array_equal(s["truth_contact"].fields["contact"], tc["contact"])
    np.testing.assert_array_equal(s["truth_contact"].fields["force"], tc["force"])
    # std_msgs/UInt8 has no header: its time is the log time, 150 µs after the stamp.
    assert s["mode"].time_base == "log"
    np.testing.assert_array_equal(
        s["mode"].t, (w.streams["mode"]["t_ns"] + 150_000 - w.stamps_ns[0]) * 1e-9
    )
    assert log.meta.truth_params == w.params
    counts = {t["name"].rsplit("robot_1/", 1)[1]: t["count"] for t in log.meta.topics}
    assert counts["state/ground_truth"] == len(w.q)
    assert counts["body_force/joint_torques"] == len(obs["tau"])
    rates = {t["name"].rsplit("robot_1/", 1)[1]: t["rate_hz"] for t in log.meta.topics}
    # 500 Hz logging and 250 Hz observer, as written (DOMAIN.md §2), on the log (receive) times.
    assert rates["state/ground_truth"] == pytest.approx(500.0, rel=1e-6)
    assert rates["body_force/joint_torques"] == pytest.approx(250.0, rel=1e-6)
    assert log.meta.warnings == []
    assert log.meta.decoded_by_rosbags == 0  # the column-wise path decoded everything


def test_planned_contact_from_local_plan(tmp_path: Path) -> None:
    path = tmp_path / "plan_only.bag"
    w = write_synthetic_log(path, "bag", duration_s=1.0, control_grfs=False)
    log = ingest(path, use_cache=False)
    plan = log.streams["contact_plan"]
    assert plan.source.endswith("local_plan")
    plan_ns = w.streams["local_plan"]["t_ns"]
    # A plan arrives every 10 ms with states 30 ms apart, so each plan's first state holds until
    # the next plan: the stream is states[0] of every plan, at the plan's stamp; the last plan
    # has no successor, so all its states (at +30, +60, +90 ms) follow.
    states = w.streams["local_plan"]["states"]
    t_plan = (plan_ns - w.stamps_ns[0]) * 1e-9
    np.testing.assert_allclose(
        plan.t, np.concatenate([t_plan, t_plan[-1] + [0.03, 0.06, 0.09]]), rtol=0, atol=1e-12
    )
    np.testing.assert_array_equal(
        plan.fields["contact"], np.concatenate([states[:, 0], states[-1, 1:]])
    )
    np.testing.assert_array_equal(plan.fields["contact"][: len(t_plan)], planned_contact(t_plan))


def test_slow_plan_uses_later_states(tmp_path: Path) -> None:
    """When plans come slower than their timestep, later states take over in between."""
    path = tmp_path / "slow_plan.mcap"
    start = 10**18
    with LogWriter(path, "mcap-ros2") as w:
        b = Builders(w.store)
        gt = w.topic("/robot_1/state/ground_truth", "quad_msgs/msg/RobotState")
        plan = w.topic("/robot_1/local_plan", "quad_msgs/msg/RobotPlan")
        z = np.zeros(12)
        for k in range(100):
            s = start + k * 2_000_000
            w.write(gt, s, b.robot_state(s, JOINT_NAMES, z, z, z))
        contacts = np.array([[1, 0, 0, 1], [0, 1, 1, 0], [1, 1, 1, 1]], dtype=bool)
        for k in range(2):  # plans at 0 and 100 ms, states at +0, +30, +60 ms
            s = start + k * 100_000_000
            w.write(plan, s, b.robot_plan(s, s + np.arange(3) * 30_000_000, contacts))
    stream = ingest(path, use_cache=False).streams["contact_plan"]
    np.testing.assert_allclose(stream.t, [0.0, 0.03, 0.06, 0.1, 0.13, 0.16])
    np.testing.assert_array_equal(stream.fields["contact"], np.vstack([contacts, contacts]))


def test_state_joints_variant_and_namespace(tmp_path: Path) -> None:
    """Joints from state/joints (JointState) under another namespace, listed in another order."""
    path = tmp_path / "joints"
    order = list(reversed(JOINT_NAMES))
    q = np.arange(12.0)
    with LogWriter(path, "rosbag2-sqlite3") as w:
        b = Builders(w.store)
        js = w.topic("/spirit_7/state/joints", "sensor_msgs/msg/JointState")
        for k in range(10):
            s = 10**18 + k * 2_000_000
            w.write(
                js,
                s,
                b.joint_state(s, order if k % 2 else JOINT_NAMES, q[::-1] if k % 2 else q, q, q),
            )
    log = ingest(path, use_cache=False)
    assert log.meta.profile == "quad-sdk"
    assert log.joints == JOINT_NAMES
    # Rows written in reversed joint order map back by name.
    np.testing.assert_array_equal(log.q, np.tile(q, (10, 1)))
    assert log.meta.legs == legs_of(JOINT_NAMES)
    assert any("joint name lists" in w for w in log.meta.warnings)


def test_cache_hit_skips_decoding_and_keys_on_profile(synthetic_logs) -> None:
    path, w = synthetic_logs[("bag", False)]
    first = ingest(path)
    assert first.meta.cache == "miss"
    second = ingest(path)
    assert second.meta.cache == "hit"
    np.testing.assert_array_equal(second.q, w.q)
    assert set(second.streams) == set(first.streams)
    for name, s in first.streams.items():
        for f, arr in s.fields.items():
            np.testing.assert_array_equal(second.streams[name].fields[f], arr)
    assert ingest(path, "quad-sdk").meta.cache == "miss"  # another profile, another key
    assert second.meta.content_hash == _xxh3(path)


def test_cache_misses_after_the_file_changes(tmp_path: Path) -> None:
    path = tmp_path / "a.bag"
    write_synthetic_log(path, "bag", duration_s=0.2, seed=1)
    assert ingest(path).meta.cache == "miss"
    w = write_synthetic_log(path, "bag", duration_s=0.2, seed=2)
    log = ingest(path)
    assert log.meta.cache == "miss"
    np.testing.assert_array_equal(log.tau, w.tau)


def test_a_changed_file_is_never_served_even_when_its_stat_is_forged(tmp_path: Path) -> None:
    """The stat marker only decides when to hash; the entry is found by the full hash.

    Same size, same mtime (set back), and a marker re-written for the changed file: the
    content hash differs, so the cache misses and the new values are read.
    """
    import os

    from mboreplay import cache

    path = tmp_path / "a.bag"
    write_synthetic_log(path, "bag", duration_s=0.2, seed=1)
    first = ingest(path)
    assert first.meta.cache == "miss" and cache.seen(path)
    assert first.meta.content_hash == _xxh3(path)  # hashed alongside
    assert ingest(path).meta.cache == "hit"
    before = path.stat()
    data = bytearray(path.read_bytes())
    w = write_synthetic_log(tmp_path / "b.bag", "bag", duration_s=0.2, seed=2)
    other = (tmp_path / "b.bag").read_bytes()
    assert len(other) == len(data)  # same layout, other values
    path.write_bytes(other)
    os.utime(path, ns=(before.st_atime_ns, before.st_mtime_ns))
    cache.remember(path)  # as if the marker could not tell
    log = ingest(path)
    assert log.meta.cache == "miss"
    np.testing.assert_array_equal(log.tau, w.tau)


def test_jointlog_save_load_roundtrip(tmp_path: Path, synthetic_logs) -> None:
    log = ingest(synthetic_logs[("mcap-ros2", False)][0], use_cache=False)
    out = log.save(tmp_path / "x.npz")
    back = JointLog.load(out)
    assert back.joints == log.joints and back.meta == log.meta
    assert back.meta.to_dict() == json.loads(json.dumps(log.meta.to_dict()))
    np.testing.assert_array_equal(back.qd, log.qd)
    assert [p.name for p in tmp_path.iterdir()] == ["x.npz"]  # no temporary file left


def test_default_csv_layout(tmp_path: Path) -> None:
    path = tmp_path / "run.csv"
    t = np.arange(50) * 0.002
    q = np.column_stack([np.sin(t), np.cos(t)])
    header = [
        "time",
        "a.position",
        "a.velocity",
        "a.effort",
        "b.position",
        "b.velocity",
        "b.effort",
        "FL.contact",
    ]
    rows = np.column_stack(
        [
            t,
            q[:, 0],
            -q[:, 0],
            2 * q[:, 0],
            q[:, 1],
            -q[:, 1],
            2 * q[:, 1],
            (t > 0.05).astype(float),
        ]
    )
    np.savetxt(path, rows, delimiter=",", header=",".join(header), comments="", fmt="%.17g")
    log = ingest(path)
    assert log.meta.profile == "csv" and log.joints == ("a", "b")
    np.testing.assert_array_equal(log.q, q)
    np.testing.assert_array_equal(log.qd, -q)
    np.testing.assert_array_equal(log.tau, 2 * q)
    np.testing.assert_array_equal(log.streams["contact_measured"].fields["contact"][:, 0], t > 0.05)


def test_mapped_csv_shaped_like_kinova(tmp_path: Path) -> None:
    """A TOML profile maps `Position1`-style columns, a ms time index and a current scale."""
    n, j = 40, 3
    rng = np.random.default_rng(3)
    pos, vel, cur = rng.normal(size=(3, n, j))
    cols = {"Time": np.arange(n, dtype=float)}
    for i in range(j):
        cols[f"Position{i + 1}"] = pos[:, i]
        cols[f"Velocity{i + 1}"] = vel[:, i]
        cols[f"Cur{i + 1}"] = cur[:, i]
        cols[f"Temp{i + 1}"] = np.full(n, 30.0)
    path = tmp_path / "RunTrajectory.csv"
    np.savetxt(
        path,
        np.column_stack(list(cols.values())),
        delimiter=",",
        header=",".join(cols),
        comments="",
        fmt="%.17g",
    )
    kt = 0.11
    toml = ["[profile]", 'base = "csv"', "[csv]", 'time = "Time"', "time_scale = 0.001"]
    for i in range(j):
        toml += [
            f"[csv.joints.joint_{i + 1}]",
            f'position = "Position{i + 1}"',
            f'velocity = "Velocity{i + 1}"',
            f'effort = "Cur{i + 1}"',
            f"effort_scale = {kt}",
        ]
    profile = tmp_path / "arm.toml"
    profile.write_text("\n".join(toml))
    log = ingest(path, profile)
    assert log.joints == ("joint_1", "joint_2", "joint_3")
    np.testing.assert_allclose(log.t, np.arange(n) * 1e-3, rtol=0, atol=1e-15)
    np.testing.assert_array_equal(log.q, pos)
    np.testing.assert_array_equal(log.tau, cur * kt)
    assert log.rate_hz == pytest.approx(1000.0)


def test_real_kinova_csv(thirdparty: Path) -> None:
    path = thirdparty / "kinova_gen3" / "RunTrajectory1.csv"
    log = ingest(path, "kinova-gen3")
    header = path.read_text().splitlines()[0].split(",")
    first = np.array(path.read_text().splitlines()[1].split(","), dtype=float)
    assert log.joints == tuple(f"joint_{i}" for i in range(1, 8))
    np.testing.assert_array_equal(
        log.q[0], first[[header.index(f"Position{i}") for i in range(1, 8)]]
    )
    assert log.rate_hz == pytest.approx(1000.0, rel=1e-9)  # README: 1 kHz, Time = sample index


def test_real_panda_text_files(thirdparty: Path) -> None:
    log = ingest(thirdparty / "franka_panda", "franka-text")
    # README: 20,544 samples, about 1 kHz with jitter, 21 s, 7 joints.
    assert log.q.shape == (20544, 7)
    assert log.duration_s == pytest.approx(21.0, abs=0.1)
    assert log.rate_hz == pytest.approx(1000.0, rel=0.03)
    assert any("gaps" in w for w in log.meta.warnings)  # the jitter is reported, not hidden


def _twolink_profile(directory: Path) -> Path:
    """A TOML profile for the headerless ext_observer fixture (columns from its README)."""
    profile = directory / "twolink.toml"
    profile.write_text(
        "\n".join(
            [
                "[profile]",
                'base = "csv"',
                "[csv]",
                "header = false",
                'time = "t"',
                'columns = ["t", "q1", "q2", "qd1", "qd2", "tau1", "tau2"]',
                "[csv.joints.joint1]",
                'position = "q1"',
                'velocity = "qd1"',
                'effort = "tau1"',
                "[csv.joints.joint2]",
                'position = "q2"',
                'velocity = "qd2"',
                'effort = "tau2"',
            ]
        )
    )
    return profile


def test_real_ext_observer_csv(thirdparty: Path, tmp_path: Path) -> None:
    log = ingest(thirdparty / "ext_observer" / "input.csv", _twolink_profile(tmp_path))
    # README: 100 Hz for 3 s; the first row is 0,0,0,1.3,0.8,9.81,2.4525.
    assert log.rate_hz == pytest.approx(100.0, rel=1e-6)
    assert log.duration_s == pytest.approx(3.0, abs=0.011)
    np.testing.assert_array_equal(log.qd[0], [1.3, 0.8])
    np.testing.assert_array_equal(log.tau[0], [9.81, 2.4525])


def test_real_joint_state_bag_matches_plain_rosbags(thirdparty: Path) -> None:
    path = thirdparty / "plotjuggler" / "fake_joint_state.bag"
    log = ingest(path)
    assert log.meta.profile == "joint-state"
    positions = []
    with AnyReader([path]) as reader:  # an independent reading of the same bag
        for conn, _, raw in reader.messages():
            positions.append(reader.deserialize(raw, conn.msgtype).position)
    # README: 2,725 messages at 1 kHz, 6 joints; velocity and effort are all zero.
    assert log.q.shape == (2725, 6)
    np.testing.assert_array_equal(log.q, np.array(positions))
    assert not log.qd.any() and not log.tau.any()
    assert log.rate_hz == pytest.approx(1000.0, rel=0.01)


def test_info_json_keys_on_every_thirdparty_log(thirdparty: Path, tmp_path: Path) -> None:
    cases = [
        (
            [
                str(thirdparty / "ext_observer" / "input.csv"),
                "--profile",
                str(_twolink_profile(tmp_path)),
            ],
            0,
        ),
        ([str(thirdparty / "plotjuggler" / "fake_joint_state.bag")], 0),
        ([str(thirdparty / "kinova_gen3" / "RunTrajectory1.csv"), "--profile", "kinova-gen3"], 0),
        ([str(thirdparty / "kinova_gen3" / "joint_2_trapez.csv"), "--profile", "kinova-gen3"], 0),
        ([str(thirdparty / "franka_panda"), "--profile", "franka-text", "--model", "panda"], 0),
    ]
    for args, code in cases:
        proc = _cli("info", "--json", *args)
        assert proc.returncode == code, proc.stderr
        assert set(json.loads(proc.stdout)) == INFO_KEYS
    for name in ("evo/nav2_turtlebot.mcap", "plotjuggler/rosbag2_test"):
        proc = _cli("info", str(thirdparty / name))
        assert proc.returncode == 2
        assert "no joint data" in proc.stderr and "profiles tried" in proc.stderr
        listing = json.loads(_cli("info", "--topics", "--json", str(thirdparty / name)).stdout)
        assert listing["topics"] and all(t["decodes"] in (True, None) for t in listing["topics"])
    fallback = json.loads(
        _cli("info", "--topics", "--json", str(thirdparty / "plotjuggler" / "rosbag2_test")).stdout
    )
    assert fallback["definitions"] == "fallback"


def test_info_with_the_real_quad_sdk_urdf(thirdparty: Path, synthetic_logs) -> None:
    path, _ = synthetic_logs[("bag", False)]
    proc = _cli(
        "info", "--json", str(path), "--model", str(thirdparty / "quad-sdk" / "spirit.urdf")
    )
    assert proc.returncode == 0, proc.stderr
    rec = json.loads(proc.stdout)
    assert rec["legs"] == {
        "FL": ["8", "0", "1"],
        "BL": ["9", "2", "3"],
        "FR": ["10", "4", "5"],
        "BR": ["11", "6", "7"],
    }
    assert rec["streams"]["joints"]["rate_hz"] == pytest.approx(500.0)


def test_info_human_view_and_multiple_logs(synthetic_logs) -> None:
    a, _ = synthetic_logs[("bag", False)]
    b, _ = synthetic_logs[("rosbag2-mcap", True)]
    proc = _cli("info", str(a), str(b))
    assert proc.returncode == 0 and proc.stdout == ""  # the human view goes to stderr
    assert "state/ground_truth" in proc.stderr and "observer_logged" in proc.stderr
    both = json.loads(_cli("info", "--json", str(a), str(b)).stdout)
    assert [r["format"] for r in both["logs"]] == ["ros1-bag", "rosbag2-mcap"]


def test_model_mismatch_lists_both_sets(tmp_path: Path) -> None:
    from mboreplay.robot import RobotModel

    with pytest.raises(ModelMismatchError) as err:
        RobotModel.load("spirit", joints=["joint_0", "joint_1"])
    text = str(err.value)
    assert "joint_0" in text and "8" in text
    path = log_path(tmp_path, "bag")
    write_synthetic_log(path, "bag", duration_s=0.1)
    log = ingest(path)
    assert RobotModel.load("spirit", joints=log.joints).legs["BR"] == ("11", "6", "7")


def test_connection_topics_sum_counts_and_keep_first_or_last_type() -> None:
    from types import SimpleNamespace

    from mboreplay.ingest.source import connection_topics

    conns = [  # stand-ins for rosbags' Connection: only topic, msgtype and msgcount are read
        SimpleNamespace(topic="/a", msgtype="pkg/msg/Old", msgcount=2),
        SimpleNamespace(topic="/b", msgtype="pkg/msg/B", msgcount=1),
        SimpleNamespace(topic="/a", msgtype="pkg/msg/New", msgcount=3),
    ]
    first = connection_topics(conns, cdr=True, first_type=True)  # type: ignore[arg-type]
    last = connection_topics(conns, cdr=False, first_type=False)  # type: ignore[arg-type]
    assert list(first) == list(last) == ["/a", "/b"]
    assert (first["/a"].msgtype, first["/a"].count, first["/a"].cdr) == ("pkg/msg/Old", 5, True)
    assert (last["/a"].msgtype, last["/a"].count, last["/a"].cdr) == ("pkg/msg/New", 5, False)


def test_csv_blank_cells_are_missing_and_become_gaps(tmp_path: Path) -> None:
    """A PlotJuggler-style CSV with blank cells reads; each blank row is a gap, and is warned.

    Known answer: rows 20 and 21 have a blank position, row 30 a blank effort, and a blank in
    a column no joint reads (`note`) changes nothing. The kept samples equal the written
    values exactly (%.17g round-trips), and the gaps span the dropped rows' neighbours.
    """
    t = np.arange(60) * 0.002
    q = np.sin(t)
    lines = ["time,a.position,a.velocity,a.effort,note"]
    for i in range(60):
        cells = [f"{t[i]:.17g}", f"{q[i]:.17g}", f"{-q[i]:.17g}", f"{2 * q[i]:.17g}", "1"]
        if i in (20, 21):
            cells[1] = ""
        if i == 30:
            cells[3] = " "
        if i == 40:
            cells[4] = ""
        lines.append(",".join(cells))
    path = tmp_path / "plotjuggler.csv"
    path.write_text("\n".join(lines) + "\n")
    log = ingest(path, use_cache=False)
    kept = np.setdiff1d(np.arange(60), [20, 21, 30])
    np.testing.assert_array_equal(log.q[:, 0], q[kept])
    np.testing.assert_array_equal(log.tau[:, 0], 2 * q[kept])
    assert (float(t[19]), float(t[22])) in log.meta.gaps
    assert (float(t[29]), float(t[31])) in log.meta.gaps
    warned = [w for w in log.meta.warnings if "blank" in w]
    assert len(warned) == 1, log.meta.warnings
    assert "3 blank cells" in warned[0] and "a.position (2)" in warned[0]
    assert "a.effort (1)" in warned[0] and "note" not in warned[0]


def test_the_background_hash_is_the_content_hash_and_stops_on_cancel(tmp_path: Path) -> None:
    """The digest computed alongside decoding equals `content_hash` and xxHash's one-shot
    XXH3-128; a cancelled one (the read failed) ends within 4 MiB instead of reading the rest
    of a large file."""

    from mboreplay import cache

    path = tmp_path / "big.bin"
    with path.open("wb") as f:
        f.truncate(512 << 20)  # sparse: 512 MiB of zeros, no disk used
    small = tmp_path / "small.bin"
    small.write_bytes(b"abc" * 1000)
    expected = "xxh3-128:" + xxhash.xxh3_128_hexdigest(small.read_bytes())
    assert cache.digest_in_background(small).result() == expected == cache.content_hash(small)
    done = cache.digest_in_background(small)
    done.result()
    assert done.hashed == small.stat().st_size
    pending = cache.digest_in_background(path)
    pending.cancel()
    pending.result()
    assert pending.hashed < path.stat().st_size  # stopped early, not after all 512 MiB

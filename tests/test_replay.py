"""`mboreplay replay` end to end: JSON keys, presets and defaults, errors as one line and exit 2,
and the outputs (Parquet, CSV, NPZ, MCAP) read back by independent readers."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mboreplay.ingest import ingest
from mboreplay.outputs import write_output
from mboreplay.replay import ReplayError, replay
from mboreplay.sim.synthetic import write_synthetic_log
from tests.test_observer import simulate, two_link_urdf, write_sim_log

JSON_KEYS = {"joints", "legs", "preset", "policies", "samples", "rate_hz", "phase_source", "gaps",
             "out", "vs_logged", "vs_truth", "early_swing_bias"}


def _cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    """The console script itself, in a subprocess."""
    return subprocess.run([sys.executable, "-m", "mboreplay", *args], capture_output=True,
                          text=True, check=False, cwd=cwd)


@pytest.fixture
def run(capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch):
    """The same CLI in this process (faster): mboreplay.cli.common.run, as `main` calls it."""
    from mboreplay.cli import app, common

    def call(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
        if cwd is not None:
            monkeypatch.chdir(cwd)
        monkeypatch.setattr(sys, "argv", ["mboreplay", *args])
        monkeypatch.setattr(common.STATE, "config_path", None)
        try:
            code = common.run(app)
        except SystemExit as done:  # click ends a command (and a usage error) with SystemExit
            code = done.code if isinstance(done.code, int) else 0
        out, err = capsys.readouterr()
        return subprocess.CompletedProcess(args, code, out, err)

    return call


@pytest.fixture(scope="module")
def sim_log(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    """The physical simulation as a Quad-SDK bag, with the robot's estimator logged."""
    path = tmp_path_factory.mktemp("sim") / "walk.bag"
    return path, write_sim_log(path, simulate(), factor=np.ones(12))


@pytest.fixture(scope="module")
def synthetic(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The kinematic synthetic log: its truth_params carry no 'params' entry."""
    path = tmp_path_factory.mktemp("syn") / "syn.bag"
    write_synthetic_log(path, "bag", duration_s=1.0)
    return path


@pytest.fixture(scope="module")
def arm_csv(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path]:
    """A CSV log of the 2-link arm (default CSV layout) and its URDF: no legs."""
    base = tmp_path_factory.mktemp("arm")
    t = np.arange(300) * 0.01
    cols = [t, np.sin(t), 0.5 * np.cos(t), np.cos(t), -0.5 * np.sin(t), 9.81 + 0 * t, 2.0 + 0 * t]
    path = base / "arm.csv"
    header = "time,joint1.position,joint2.position,joint1.velocity,joint2.velocity," \
             "joint1.effort,joint2.effort"
    np.savetxt(path, np.column_stack(cols), delimiter=",", header=header, comments="")
    return path, two_link_urdf(base / "arm.urdf")


def test_cli_json_with_true_parameters(sim_log, tmp_path: Path, run) -> None:
    path, written = sim_log
    out = tmp_path / "est.npz"
    proc = _cli("replay", str(path), "--params", "truth", "--out", str(out), "--json")
    assert proc.returncode == 0, proc.stderr
    rec = json.loads(proc.stdout)
    assert set(rec) >= JSON_KEYS
    assert rec["preset"] == "exact" and rec["policies"] == ["none", "swing", "match"]
    assert rec["model"] == "spirit" and rec["params"] == "truth"  # Quad-SDK log: spirit
    assert rec["samples"] == len(written["t_ns"]) and rec["rate_hz"] == pytest.approx(500.0)
    assert rec["phase_source"] == "plan" and rec["gaps"] == [] and rec["out"] == str(out)
    assert rec["legs"]["FL"] == ["8", "0", "1"] and rec["joints"][:3] == ["8", "0", "1"]
    assert set(rec["vs_logged"]["policies"]) == {"none", "swing", "match"}
    assert rec["vs_truth"]["policies"]["match"]["0"]["swing_rms"] > 0
    bias = rec["early_swing_bias"]
    assert bias["basis"].startswith("swings that truth_contact") and bias["swings"] > 0
    assert rec["observer"]["friction"]["source"] == "params"
    with np.load(out) as npz:
        assert npz.files[0] == "time" and "tau_ext.swing.8" in npz.files
        assert len(npz["time"]) == rec["samples"]
    # quad-sdk: the robot's estimator, matching what it logged (here, a naive reference)
    # (the naive reference runs on the URDF prior: --model says so; the preset's default model
    # is the robot estimator's own, tested against Quad-SDK in test_quadsdk_replay)
    proc = run("replay", str(path), "--preset", "quad-sdk", "--reset", "swing", "--model",
               "spirit", "--json")
    rec = json.loads(proc.stdout)
    assert rec["policies"] == ["swing"] and rec["rate_hz"] == pytest.approx(250.0, rel=1e-3)
    worst = max(v["rms"] for v in rec["vs_logged"]["policies"]["swing"].values())
    assert worst < 1e-9
    assert rec["observer"]["torque_factor_source"].startswith("auto")
    assert all(abs(k - 1.0) < 1e-9 for k in rec["observer"]["torque_factor_fit"]["factor"].values())


def test_cli_human_view_options_and_errors(synthetic: Path, tmp_path: Path, run) -> None:
    proc = run("replay", str(synthetic), "--preset", "quad-sdk", "--gain", "30",
                "--window-ms", "20", "--phases", "plan", "--no-cache")
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == "" and "policy swing" in proc.stderr and "early-swing bias" in proc.stderr
    # --params truth on a log without true parameters: one line, exit 2
    proc = _cli("replay", str(synthetic), "--params", "truth")
    assert proc.returncode == 2
    line = proc.stderr.strip()
    assert line.count("\n") == 0 and "--params truth" in line and "syn.bag" in line
    proc = run("replay", str(synthetic), "--out", str(tmp_path / "x.xlsx"))
    assert proc.returncode == 2 and "unknown output type" in proc.stderr
    proc = run("replay", str(synthetic), "--gain", "fast")
    assert proc.returncode == 2 and "--gain" in proc.stderr
    assert not (tmp_path / "x.xlsx").exists()


def test_arm_runs_with_reset_none_only(arm_csv, tmp_path: Path, run) -> None:
    path, urdf = arm_csv
    proc = run("replay", str(path), "--model", str(urdf), "--json")
    assert proc.returncode == 0, proc.stderr
    rec = json.loads(proc.stdout)
    assert rec["policies"] == ["none"] and rec["phase_source"] is None and rec["legs"] == {}
    assert rec["early_swing_bias"] is None and rec["vs_truth"] is None
    proc = run("replay", str(path), "--model", str(urdf), "--reset", "none,swing")
    assert proc.returncode == 2 and "--reset none" in proc.stderr
    proc = run("replay", str(path))  # not a Quad-SDK log: no default model
    assert proc.returncode == 2 and "--model" in proc.stderr
    # the model can come from mboreplay.toml instead of the flag
    (tmp_path / "mboreplay.toml").write_text(f'[model]\nname = "{urdf}"\n')
    proc = run("replay", str(path), "--json", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert json.loads(proc.stdout)["model"] == "twolink"


def test_tables_read_back_exactly(sim_log, tmp_path: Path) -> None:
    import pyarrow.parquet as pq

    res = replay(ingest(sim_log[0]), params="truth")
    table = res.table()
    assert next(iter(table)) == "time" and f"tau_ext.match.{res.estimate.joints[-1]}" in table
    assert len(table) == 1 + 3 * 12 + 4  # time, τ̂ per policy and joint, contact per leg
    assert set(table) >= {f"contact.{leg}" for leg in ("FL", "BL", "FR", "BR")}
    back = pq.read_table(write_output(res, tmp_path / "a.parquet")).to_pydict()
    with np.load(write_output(res, tmp_path / "a.npz")) as npz:
        from_npz = {k: npz[k] for k in npz.files}
    names = (tmp_path / "a.csv").exists() or write_output(res, tmp_path / "a.csv")
    assert names
    csv = np.loadtxt(tmp_path / "a.csv", delimiter=",", skiprows=1)
    header = (tmp_path / "a.csv").read_text().splitlines()[0].split(",")
    assert header == list(table)
    for i, (name, col) in enumerate(table.items()):
        np.testing.assert_array_equal(np.asarray(back[name]), col)
        np.testing.assert_array_equal(from_npz[name], col)
        np.testing.assert_array_equal(csv[:, i], col)  # %.17g round-trips doubles
    meta = pq.read_table(tmp_path / "a.parquet").schema.metadata[b"mboreplay"]
    assert json.loads(meta)["preset"] == "exact"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.csv", "a.npz", "a.parquet"]


def test_parquet_needs_pyarrow_and_writes_are_atomic(sim_log, tmp_path: Path,
                                                     monkeypatch: pytest.MonkeyPatch) -> None:
    res = replay(ingest(sim_log[0]), policies=["none"])
    monkeypatch.setitem(sys.modules, "pyarrow", None)  # as if it were not installed
    monkeypatch.setitem(sys.modules, "pyarrow.parquet", None)
    with pytest.raises(ReplayError, match="pip install pyarrow"):
        write_output(res, tmp_path / "a.parquet")
    write_output(res, tmp_path / "a.csv")  # CSV and NPZ need nothing more
    monkeypatch.undo()

    def broken(*_args: object, **_kwargs: object) -> None:
        raise OSError("disk full")

    monkeypatch.setattr(np, "savez", broken)
    with pytest.raises(OSError, match="disk full"):
        write_output(res, tmp_path / "b.npz")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.csv"]  # nothing half-written


def test_mcap_output_overlays_the_input(sim_log, tmp_path: Path) -> None:
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.highlevel import AnyReader

    path, written = sim_log
    res = replay(ingest(path), params="truth")
    est = res.estimate
    out = write_output(res, tmp_path / "est.mcap")
    got: dict[str, list] = {}
    with out.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, channel, message, decoded in reader.iter_decoded_messages():
            got.setdefault(channel.topic, []).append((message.log_time, decoded))
    topics = {f"/mboreplay/tau_ext/{p}" for p in ("none", "swing", "match")}
    assert set(got) == topics | {"/mboreplay/phases"}
    # the same time base as the input: its joint stamps, one estimate per joint sample
    stamps = np.array([ns for ns, _ in got["/mboreplay/tau_ext/swing"]])
    np.testing.assert_array_equal(stamps, written["t_ns"])
    for pol in ("none", "swing", "match"):
        msgs = got[f"/mboreplay/tau_ext/{pol}"]
        effort = np.array([m.effort for _, m in msgs])
        np.testing.assert_array_equal(effort, est.tau_ext[pol])
        first = msgs[0][1]
        assert list(first.name) == list(est.joints)
        assert first.header.stamp.sec * 10**9 + first.header.stamp.nanosec == stamps[0]
    phases = got["/mboreplay/phases"]
    contact = np.array([list(m.contact_states) for _, m in phases])
    np.testing.assert_array_equal(contact, np.column_stack([est.stance[leg] for leg in
                                                            ("FL", "BL", "FR", "BR")]))
    # rosbags reads the standalone file as rosbag2 MCAP, and decodes it the same way
    with AnyReader([out]) as bag:
        conns = [c for c in bag.connections if c.topic == "/mboreplay/tau_ext/match"]
        assert conns and conns[0].msgtype == "sensor_msgs/msg/JointState"
        for i, (_, ns, raw) in enumerate(bag.messages(connections=conns)):
            msg = bag.deserialize(raw, conns[0].msgtype)
            assert ns == stamps[i]
            np.testing.assert_array_equal(msg.effort, est.tau_ext["match"][i])
            if i == 20:
                break


def test_bench_log_matches_the_benchs_own_estimator(tmp_path: Path) -> None:
    # A log of the MuJoCo bench (mboreplay.sim), whose body_force/joint_torques comes from its
    # own tick-by-tick estimator (a separate implementation of DOMAIN.md §3). Skipped where the
    # bench or MuJoCo is not installed.
    pytest.importorskip("mujoco")
    run_mod = pytest.importorskip("mboreplay.sim.run")
    path = tmp_path / "bench.bag"
    run_mod.simulate(run_mod.RunOptions("bungee", duration_s=3.0), path, "bag")
    log = ingest(path)
    res = replay(log, preset="quad-sdk", policies=["swing"])
    est = res.estimate
    logged = log.stream("observer_logged").fields["tau"]
    diff = est.tau_ext["swing"] - logged
    # A lift-off between two 250 Hz ticks puts lift-off + 30 ms exactly on a tick. The replay
    # leaves that tick out of the window ([t_LO, t_LO + W), ties outside); the bench decides
    # it by the rounding of t − (t − progress·T_swing) < 0.030. Everywhere else they agree.
    keep = np.ones_like(diff, dtype=bool)
    inside = 0
    for leg, joints in est.legs.items():
        cols = [est.joints.index(j) for j in joints]
        lifts = res.phases.legs[leg].lift_off_s
        for lo in lifts:
            tie = np.flatnonzero(np.abs(est.t - (lo + 0.030)) < 1e-7)
            if len(tie):
                inside += bool(np.all(logged[tie[0], cols] == 0.0))
                later = lifts[lifts > lo]
                rows = (est.t >= lo) & (est.t < (later[0] if len(later) else np.inf))
                keep[np.ix_(rows, cols)] = False
    assert keep.mean() > 0.3
    assert np.abs(diff[keep]).max() < 1e-9  # the same numbers, to rounding
    if inside:
        pytest.xfail(f"the bench put {inside} tie ticks inside its 30 ms windows "
                     "(mboreplay/sim/run.py compares floats at the tie)")
    rms = np.sqrt(np.mean(diff**2, axis=0))
    assert rms.max() <= 1e-3

"""The robot's estimator variants on the bench, and the replay's quad-sdk preset on their logs.

The bench (mboreplay.sim.online_mbo) runs the variant tick by tick; the replay (mboreplay.replay,
its Euler runner) reads the variant from ground_truth/params and recomputes the estimates in
batch. They share only the tested leg model, so their agreement on every variant's log is a test
of both; the truth gives the physics check that `match` removes the swing-start transient.
"""

from __future__ import annotations

import ast
import copy
import subprocess
import sys
from dataclasses import replace
from functools import cache
from pathlib import Path

import numpy as np
import pytest

from mboreplay.errors import ConfigError
from mboreplay.ingest import ingest
from mboreplay.params import JointParams, Params
from mboreplay.quadsdk import JOINT_NAMES
from mboreplay.replay import replay
from mboreplay.sim.estimator import EstimatorVariant, variant_named
from mboreplay.sim.run import RunOptions, simulate

ROOT = Path(__file__).resolve().parents[1]
#: Long enough for four swings per leg and the first cord's contact (0.9 m at 0.5 m/s).
DURATION_S = 3.0
#: Friction unlike the coded one on every joint (c, d ≥ 0 as identification writes them).
FILE_FRICTION = {"abad": (0.15, 0.02), "hip": (0.25, 0.015), "knee": (0.5, 0.03)}
VARIANTS = ("as-coded", "match", "no-viscous", "match+no-viscous", "identified", "k40+w20ms")


@cache
def _params_file() -> Path:
    import tempfile

    where = Path(tempfile.mkdtemp(prefix="variant-params-"))
    kinds = ("abad", "hip", "knee") * 4
    prm = Params(joints={j: JointParams(*FILE_FRICTION[k]) for j, k in zip(JOINT_NAMES, kinds,
                                                                           strict=True)},
                 provenance={"source": "test"})
    return prm.save(where / "friction.yaml")


@cache
def _log(name: str) -> tuple[Path, dict]:
    import tempfile

    variant = variant_named(name, _params_file(), JOINT_NAMES)
    out = Path(tempfile.mkdtemp(prefix="variant-")) / f"{name}.bag"
    summary = simulate(RunOptions("bungee", "underbrush", DURATION_S, estimator=variant), out)
    return out, summary


@pytest.mark.parametrize("name", VARIANTS)
def test_quad_sdk_preset_reproduces_every_variants_estimates(name: str) -> None:
    # Same recursion from the same logged numbers, tick loop against batch: round-off only
    # (issue 10's bound, 1e-6 Nm RMS).
    path, _ = _log(name)
    log = ingest(path, use_cache=False)
    res = replay(log, preset="quad-sdk")
    vs = res.vs_logged
    assert vs["robot_variant"] == name
    assert vs["robot_policy"] == ("match" if "match" in name else "swing")
    rms = [v["rms"] for v in vs["policies"][vs["robot_policy"]].values()]
    assert max(rms) < 1e-6, rms
    assert vs["aligned"] == "same ticks" and vs["samples"] > 600
    # the other rule does not reproduce them: the policy is the variant's, not a guess
    other = "swing" if vs["robot_policy"] == "match" else "match"
    assert max(v["rms"] for v in vs["policies"][other].values()) > 1e-2
    # nor does the preset's coded estimator, for a variant that is not as coded: the record
    # is what makes the replay faithful (the old behaviour ignored it)
    if name != "as-coded":
        bare = copy.deepcopy(log.meta.truth_params)
        del bare["observer"]
        blind = replace(log, meta=replace(log.meta, truth_params=bare))
        old = replay(blind, preset="quad-sdk").vs_logged
        worst = max(v["rms"] for v in old["policies"][vs["robot_policy"]].values())
        assert worst > 1e-3, (name, worst)


def test_the_record_says_what_the_robot_ran() -> None:
    path, summary = _log("identified")
    obs = ingest(path, use_cache=False).meta.truth_params["observer"]
    assert summary["estimator"] == obs["variant"] == "identified"
    assert obs["reset"] == "source" and obs["friction_source"] == str(_params_file())
    kinds = ("abad", "hip", "knee") * 4
    # identified friction τ_f = −c·sign(q̇) − d·q̇: Coulomb −c, viscous −d, by joint name
    assert obs["joints"] == list(JOINT_NAMES)
    assert obs["friction_f"] == [-FILE_FRICTION[k][0] for k in kinds]
    assert obs["friction_v"] == [-FILE_FRICTION[k][1] for k in kinds]
    coded = ingest(_log("as-coded")[0], use_cache=False).meta.truth_params["observer"]
    assert coded["friction_v"][:3] == [0.0354, 0.0451, -0.0265]  # the source's, DOMAIN §3a
    assert coded["gain"] == 25.0 and coded["window_ms"] == 30.0


@cache
def _free(name: str) -> Path:
    import tempfile

    out = Path(tempfile.mkdtemp(prefix="variant-free-")) / f"{name}.bag"
    simulate(RunOptions("free", "default", 3.0, estimator=variant_named(name)), out)
    return out


def _early_swing(name: str, lo_ms: float, hi_ms: float) -> tuple[np.ndarray, np.ndarray]:
    """Median over free swings (lift-off after 1 s) of the peak |τ̂| and of the peak |floor
    torque| (truth) per leg joint (abad, hip, knee), lo_ms to hi_ms after planned lift-off."""
    log = ingest(_free(name), use_cache=False)
    est = log.stream("observer_logged")
    tau = np.asarray(est.fields["tau"])
    ground = log.stream("truth_tau_ground")
    g = np.asarray(ground.fields["tau"])[:, [ground.columns.index(j) for j in est.columns]]
    g_at = g[np.clip(np.searchsorted(ground.t, est.t, side="right") - 1, 0, len(g) - 1)]
    phases = replay(log, preset="quad-sdk", policies=["swing"]).phases
    assert phases is not None
    hat, floor = [], []
    for li, ph in enumerate(phases.legs.values()):
        cols = slice(3 * li, 3 * li + 3)
        for lo in ph.lift_off_s[(ph.lift_off_s > 1.0) & (ph.lift_off_s + 0.2 < est.t[-1])]:
            k = (est.t >= lo + lo_ms * 1e-3) & (est.t < lo + hi_ms * 1e-3)
            hat.append(np.abs(tau[k][:, cols]).max(axis=0))
            floor.append(np.abs(g_at[k][:, cols]).max(axis=0))
    assert len(hat) >= 12  # four legs, three or more free swings each
    return np.median(hat, axis=0), np.median(floor, axis=0)


def test_match_sees_the_floor_at_planned_lift_off_that_the_source_window_hides() -> None:
    # Physics, against the truth: the plan's lift-off comes before the toe leaves the floor,
    # so for the first milliseconds of a planned swing the floor still pushes the leg (the
    # truth's floor torque, several Nm). `match` sets p̂ = p at the first swing tick and then
    # integrates that push into τ̂; the source's rule holds τ̂ at 0 for 30 ms after the last
    # contact tick (7 ticks at 250 Hz: only the 28 ms tick is updated), which hides it, and
    # restarts from r = K_O·p. Later in the free swing both see only the model's error.
    source_hat, floor = _early_swing("as-coded", 0, 30)
    match_hat, _ = _early_swing("match", 0, 30)
    assert np.all(floor > 1.0), floor  # the floor is still there (truth)
    assert np.all(match_hat > 2.0 * source_hat), (match_hat, source_hat)
    late_source, late_floor = _early_swing("as-coded", 100, 200)
    late_match, _ = _early_swing("match", 100, 200)
    assert np.all(late_floor == 0.0)  # mid-swing: the toe is off the floor
    # the same free swing, the same model error: equal within 15 % once the resets' effects
    # have decayed (e^(−K_O·0.1 s) = 8 %)
    np.testing.assert_allclose(late_match, late_source, rtol=0.15)


def test_variant_names_and_bad_values() -> None:
    for name in VARIANTS:
        assert variant_named(name, _params_file(), JOINT_NAMES).name == name
    assert EstimatorVariant().name == "as-coded"
    with pytest.raises(ConfigError, match="write it as 'match\\+no-viscous'"):
        variant_named("no-viscous+match")
    with pytest.raises(ConfigError, match="needs the parameter file"):
        variant_named("identified")
    with pytest.raises(ConfigError, match="unknown part 'fast'"):
        variant_named("match+fast")
    with pytest.raises(ConfigError, match="--estimator-gain"):
        EstimatorVariant.parse(gain=-1.0)
    with pytest.raises(ConfigError, match="--estimator-reset"):
        EstimatorVariant.parse(reset="lift-off")
    bad = Params(joints={"8": JointParams(0.1, 0.01)})
    path = bad.save(Path(_params_file()).parent / "partial.yaml")
    with pytest.raises(ConfigError, match="no friction for joints"):
        EstimatorVariant.parse(friction=str(path), joint_names=JOINT_NAMES)


def test_simulate_cli_takes_the_variant_and_refuses_a_bad_one(tmp_path: Path) -> None:
    out = tmp_path / "v.bag"
    done = subprocess.run(
        [sys.executable, "-m", "mboreplay", "simulate", "free", "--duration", "0.3",
         "--estimator-reset", "match", "--estimator-friction", "no-viscous",
         "--estimator-gain", "40", "--out", str(out), "--json"],
        capture_output=True, text=True, timeout=300, check=False)
    assert done.returncode == 0, done.stderr
    assert '"estimator": "match+no-viscous+k40"' in done.stdout
    missing = tmp_path / "nothing.yaml"
    done = subprocess.run(
        [sys.executable, "-m", "mboreplay", "simulate", "free", "--duration", "0.3",
         "--estimator-friction", str(missing), "--out", str(tmp_path / "w.bag")],
        capture_output=True, text=True, timeout=300, check=False)
    assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1, done.stderr
    assert str(missing) in done.stderr and "no such file" in done.stderr
    assert not (tmp_path / "w.bag").exists()


def test_the_bench_shares_no_estimator_code_with_the_replay() -> None:
    # The bench plays the robot, the replay analyses its logs: the bench may use the tested
    # leg model (mboreplay.quadsdk_leg) and the parameter file, never the replay's observer,
    # its friction code or the record's reader.
    forbidden = ("mboreplay.observer", "mboreplay.replay", "mboreplay.logged_estimator",
                 "mboreplay.reaction", "mboreplay.check", "mboreplay.events",
                 "mboreplay.torque_factor")
    for path in (ROOT / "mboreplay" / "sim").glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import) else
                     [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            for name in names:
                assert not name.startswith(forbidden), (path.name, name)

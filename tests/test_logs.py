"""The shipped sample logs: each is small, ingests with the quad-sdk profile, and has every
stream the bench records (ground truth included)."""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest

from mboreplay.ingest import ingest
from tests.test_sim import ALL_STREAMS

LOGS = Path(__file__).resolve().parents[1] / "logs"
BENCH = ("free.bag", "bungee.bag", "bungee_default.bag", "mixed_rosbag2", "wire.bag",
         "excitation.bag", "always_retract.bag", "high_step.bag", "knee_forward.bag", "soft.bag",
         "rope.bag", "rigid.bag")


def _size(path: Path) -> int:
    return sum(p.stat().st_size for p in path.rglob("*")) if path.is_dir() else path.stat().st_size


@pytest.mark.parametrize("name", BENCH)
def test_sample_log(name: str) -> None:
    path = LOGS / name
    assert _size(path) <= 5_000_000
    # the first six are read without the cache, to test ingestion itself; the rest through it
    log = ingest(path, use_cache=BENCH.index(name) >= 6)
    assert log.meta.profile == "quad-sdk"
    assert set(log.streams) >= ALL_STREAMS
    assert log.rate_hz == pytest.approx(500.0, rel=1e-6)
    params = log.meta.truth_params
    assert params["truth_seed"] == 1 and "bodies" in params["params"]
    # every bench log says what wrote it (the regeneration test relies on it)
    assert set(log.summary()["written_by"]) == {"mboreplay", "python", "mujoco", "numpy"}
    scenario = params["scenario"]
    contact = log.streams["truth_contact"].fields["contact"]
    # Obstacle truth is non-zero exactly when the scenario has obstacles the legs can meet.
    assert contact.any() == (scenario not in ("free", "excitation"))
    if scenario == "excitation":
        assert not log.streams["contact_plan"].fields["contact"].any()  # feet in the air
        assert np.ptp(log.q, axis=0).min() > 0.3  # every joint is excited


def test_all_samples_under_60_mb() -> None:
    """The budget for the whole of logs/ (a sample per Table I strategy, each long enough to
    be judged, and per Table II obstacle type); the script and the README count too."""
    assert sum(_size(p) for p in LOGS.iterdir()) < 60_000_000


def test_a_sample_per_table_row() -> None:
    """Every Table I strategy on the bungee cords and every Table II obstacle type the bench
    has (no net) has a sample log, so the example report shows every row."""
    seen = set()
    for name in BENCH:
        params = ingest(LOGS / name).meta.truth_params
        seen.add((params["scenario"], params["controller"]))
    for strategy in ("default", "high-step", "knee-forward", "always-retract", "underbrush"):
        assert ("bungee", strategy) in seen
    for obstacle in ("soft", "rope", "rigid", "mixed"):
        assert (obstacle, "underbrush") in seen


#: Bounds on the RMS difference between a shipped log and its regeneration by another
#: physics engine than the one that wrote it (the log's ground_truth/params `software`).
#: Contact makes the trajectories diverge a little: regenerating wire.bag (6 s, two wires
#: that break) with mujoco 4.1.0 instead of 4.0.1 changed q by 3.9e-4 rad RMS (max 6.1e-3),
#: q̇ by 8.4e-3 rad/s, the effort by 9.1e-3 Nm, the logged estimate by 8.8e-3 Nm and the
#: truth torque by 1.1e-2 Nm RMS (its wire-contact samples moved by a tick), while free.bag
#: (no obstacle) changed by 1e-11 only. The bounds: for q̇ and the effort, the bench's own
#: sensor noise σ (0.05 rad/s; 0.08 A × 0.546 Nm/A = 0.044 Nm): a change of engine must stay
#: below what the sensors add; for q, the estimate and the truth, 5× the measured change.
#: The run's outcome (obstacles cleared, success) must not change at all.
ENGINE_CHANGE_RMS = {"q": 2e-3, "qd": 0.05, "tau": 0.044, "observer_logged": 0.045,
                     "truth_tau_ext": 0.055}


def _rms(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean((np.asarray(a, float) - np.asarray(b, float)) ** 2)))


def test_a_sample_regenerates_identically(tmp_path: Path) -> None:
    """logs/make_logs.py reproduces the committed arrays (here for the shortest bench log):
    bit for bit when the installed engine and numerics are those that wrote the log and the
    CPU takes the same floating-point paths, else within ENGINE_CHANGE_RMS, with a warning that
    says which (never a silent skip)."""
    import subprocess
    import sys
    import warnings

    from mboreplay.versions import SIM_PACKAGES, describe, software

    done = subprocess.run(
        [sys.executable, str(LOGS / "make_logs.py"), "--out", str(tmp_path), "wire.bag"],
        check=True,
        capture_output=True,
        text=True,
    )
    old, new = ingest(LOGS / "wire.bag", use_cache=False), ingest(tmp_path / "wire.bag")
    made_by = old.meta.written_by or {}
    installed = software(SIM_PACKAGES)
    assert new.meta.truth_params["software"] == installed  # what wrote the new one
    assert made_by, "logs/wire.bag does not record the software that wrote it"
    same_engine = all(made_by.get(k) == installed[k] for k in SIM_PACKAGES)
    pairs = [(name, getattr(new, name), getattr(old, name)) for name in ("q", "qd", "tau")]
    for stream in ("observer_logged", "truth_tau_ext", "command"):
        for key, arr in old.streams[stream].fields.items():
            pairs.append((stream, new.streams[stream].fields[key], arr))
    identical = all(np.array_equal(a, b) for _, a, b in pairs)
    if same_engine and identical:
        return
    if same_engine:
        # The same engine and numerics on another CPU can take other floating-point paths
        # (SIMD widths, fused multiply-adds): regenerating wire.bag on an AMD EPYC machine
        # with the same mujoco 4.0.1 and numpy 2.4.6 (and the code that wrote it) left q
        # unchanged and moved q̇ by at most 1.9e-11 rad/s and the truth torque by 1.6e-10 Nm.
        # Contact can amplify such a difference as it does an engine change, so the same
        # bounds apply, and the warning says which case this is.
        worst = max(float(np.max(np.abs(np.asarray(a, float) - np.asarray(b, float))))
                    for _, a, b in pairs if a.dtype.kind == "f" and a.shape == b.shape)
        warnings.warn(
            f"logs/wire.bag regenerates with the engine that wrote it ({describe(made_by)}) "
            f"but not bit for bit on this machine (largest difference {worst:.1e}): "
            "floating-point paths differ by CPU; compared within the engine-change "
            "tolerances (tests/test_logs.py)", stacklevel=1)
    else:
        warnings.warn(
            f"logs/wire.bag was written by {describe(made_by)}; this is {describe(installed)}:"
            " compared within the engine-change tolerances (tests/test_logs.py), not bit for "
            "bit", stacklevel=1)
    for name, a, b in pairs:
        assert a.shape == b.shape, name
        if name in ENGINE_CHANGE_RMS and a.dtype.kind == "f":
            assert _rms(a, b) <= ENGINE_CHANGE_RMS[name], (name, _rms(a, b))
    summary = json.loads(done.stdout.split(": ", 1)[1])
    assert summary["obstacles"] == {"total": 2, "cleared": 2} and summary["success"]


def test_slice_and_summary_leave_the_log_alone() -> None:
    log = ingest(LOGS / "wire.bag")
    meta = copy.deepcopy(log.meta)
    part = log.slice(1.0, 2.0)
    inside = (log.t >= 1.0) & (log.t < 2.0)
    np.testing.assert_array_equal(part.t, log.t[inside])
    np.testing.assert_array_equal(part.q, log.q[inside])
    plan, whole = part.streams["contact_plan"], log.streams["contact_plan"]
    # a second of context either side, so that values held from before t0 are known
    np.testing.assert_array_equal(plan.t, whole.t[(whole.t >= 0.0) & (whole.t < 3.0)])
    part.meta.warnings.append("sliced")  # the slice's meta is its own
    rec = log.summary({"FL": ("8", "0", "1")}, ["a model warning"])
    assert rec["legs"] == {"FL": ["8", "0", "1"]} and rec["warnings"][-1] == "a model warning"
    assert rec["streams"]["joints"]["count"] == len(log)
    assert log.meta == meta  # neither the slice nor the summary changed it

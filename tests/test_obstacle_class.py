"""Event classes: the recovered torque, the precision gate, and the measured confusion matrix."""

from __future__ import annotations

import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from mboreplay.obstacle_class import (
    IMPACT_KNEE_LOAD_NM,
    IMPACT_S,
    IMPACT_SLOPE_NM_S,
    MEASURED,
    MIN_PRECISION,
    RIGID_KNEE_NM,
    UNCLASSIFIED,
    ClassFeatures,
    candidate,
    classify,
    features,
    recovered,
)

RATE_HZ = 500.0  # the bench's joint rate
GAIN = 25.0  # K_O, 1/s (the exact preset's)


def _lagged(tau_ext: np.ndarray, dt: float, gain: float) -> np.ndarray:
    """The observer's output for an external torque: r' = K_O·(τ_ext − r), exact per step."""
    r = np.zeros_like(tau_ext)
    a = np.exp(-gain * dt)
    for k in range(1, len(tau_ext)):
        r[k] = a * r[k - 1] + (1 - a) * tau_ext[k - 1]
    return r


def test_the_recovered_torque_undoes_the_observer_lag() -> None:
    """A ramp through the 40 ms filter comes back as the ramp (away from the step's corner).

    The exact discretisation holds the input over a sample, so the recovered torque lags the
    true one by half a sample: 1 ms × 40 Nm/s = 0.04 Nm; the fit's window adds nothing on a
    straight line. Tolerance 0.05 Nm.
    """
    dt = 1 / RATE_HZ
    t = np.arange(0, 0.4, dt)
    tau_ext = np.clip(40.0 * (t - 0.1), 0.0, None)
    tau_hat = _lagged(tau_ext, dt, GAIN)
    rec = recovered(tau_hat[:, None], dt, np.array([GAIN]))[:, 0]
    inner = (t > 0.14) & (t < 0.38)
    assert np.max(np.abs(rec[inner] - tau_ext[inner])) < 0.05
    # while τ̂ itself is 1/K_O behind: 40 ms × 40 Nm/s = 1.6 Nm low
    assert np.median(tau_ext[inner] - tau_hat[inner]) == pytest.approx(1.6, abs=0.05)


def _swing(tau_ext: np.ndarray, speed: np.ndarray, dt: float) -> tuple[np.ndarray, ...]:
    """The un-reset observer's output for a knee torque, and the hip/knee velocities."""
    tau_hat = _lagged(tau_ext, dt, GAIN)
    tau = np.stack([0 * tau_hat, tau_hat], axis=1)
    qd = np.stack([0 * speed, speed], axis=1)
    return tau, qd


def test_a_beam_that_stops_the_leg_is_rigid_and_a_yielding_cord_is_not() -> None:
    """The knee meets an obstacle at 0.1 s, swinging at 8 rad/s, through the 40 ms filter.

    Beam: the torque rises to 10 Nm over 20 ms and stays while the leg stops (0.2 rad/s).
    Cord: the same 10 Nm, reached over 200 ms, with the leg still moving at 6 rad/s.
    """
    dt = 1 / RATE_HZ
    t = np.arange(-0.04, 0.3, dt)  # lift-off at 0, with the fit's lead-in
    contact = t > 0.1
    beam = np.clip(500.0 * (t - 0.1), 0.0, 10.0)
    cord = np.clip(50.0 * (t - 0.1), 0.0, 10.0)
    out = {}
    for name, tau_ext, speed in (("beam", beam, np.where(contact, 0.2, 8.0)),
                                 ("cord", cord, np.where(contact, 6.0, 8.0))):
        tau, qd = _swing(tau_ext, speed, dt)
        out[name] = features(t, tau, np.array([GAIN, GAIN]), 2.0, qd, 0.0)
    # the recovered torque crosses 2 Nm where the beam's torque does (4 ms in), not 9 ms later
    assert out["beam"].t_cross_s == pytest.approx(0.104, abs=0.004)
    assert out["beam"].held_knee_nm == pytest.approx(10.0, abs=0.3)
    assert out["beam"].speed_rad_s == pytest.approx(0.2)
    assert candidate(out["beam"]) == "rigid"
    # the cord's rise reads as its own 50 Nm/s (±10: the fit's corner), on a moving leg
    assert out["cord"].slope_nm_s == pytest.approx(50.0, abs=10.0)
    assert out["cord"].held_knee_nm is None
    assert candidate(out["cord"]) == "rope"  # 10 Nm is more than a bungee gives


def test_a_contact_in_the_reset_window_is_seen() -> None:
    """The un-reset estimate keeps a contact that starts inside the 30 ms window and a stance
    torque's decay through the filter: the recovered torque crosses at the contact itself,
    while the stance torque (−12 Nm on the knee, decaying through the filter) cancels out."""
    dt = 1 / RATE_HZ
    t = np.arange(-0.1, 0.3, dt)
    tau_ext = np.where(t < 0.0, -12.0, 0.0) + np.clip(600.0 * (t - 0.02), 0.0, 12.0)
    tau, qd = _swing(tau_ext, np.where(t > 0.02, 0.3, 8.0), dt)
    lo = int(np.searchsorted(t, -0.04))
    f = features(t[lo:], tau[lo:], np.array([GAIN, GAIN]), 2.0, qd[lo:], 0.0)
    assert f.t_cross_s == pytest.approx(0.0233, abs=0.004)
    assert tau[np.searchsorted(t, f.t_cross_s), 1] < 0.0  # τ̂ itself is still below zero
    assert candidate(f) == "rigid"


def test_a_short_steep_hit_is_an_impact() -> None:
    """A 10 Nm hit lasting 20 ms on a leg that bounces off (still 10 rad/s): rigid; the same
    hit spread over 200 ms: not."""
    dt = 1 / RATE_HZ
    t = np.arange(-0.04, 0.3, dt)
    speed = np.full_like(t, 10.0)
    hit = np.clip(10.0 - 1000.0 * np.abs(t - 0.11), 0.0, None)
    slow = np.clip(10.0 - 100.0 * np.abs(t - 0.2), 0.0, None)
    f_hit = features(t, *_swap(_swing(hit, speed, dt)), 0.0)
    f_slow = features(t, *_swap(_swing(slow, speed, dt)), 0.0)
    assert f_hit.contact_s is not None and f_hit.contact_s < IMPACT_S
    assert f_hit.slope_nm_s is not None and f_hit.slope_nm_s > IMPACT_SLOPE_NM_S
    assert candidate(f_hit) == "rigid"
    assert candidate(f_slow) == "rope"


def _both(hip: np.ndarray, knee: np.ndarray, speed: np.ndarray,
          dt: float) -> tuple[np.ndarray, np.ndarray, float, np.ndarray]:
    """The un-reset observer's output for hip and knee torques, as `features` takes it."""
    tau = np.stack([_lagged(hip, dt, GAIN), _lagged(knee, dt, GAIN)], axis=1)
    return tau, np.array([GAIN, GAIN]), 2.0, np.stack([0 * speed, speed], axis=1)


def test_a_foot_held_on_top_of_the_beam_is_rigid() -> None:
    """The hip pushes back 8 Nm for 80 ms from lift-off on a leg that stays put (0.5 rad/s),
    the knee at 2.5 Nm: rigid (held_hip_nm). The same torques on a leg still moving at 6
    rad/s are no hold."""
    dt = 1 / RATE_HZ
    t = np.arange(-0.04, 0.3, dt)
    on = (t > -0.01) & (t < 0.08)
    hip, knee = np.where(on, -8.0, 0.0), np.where(on, 2.5, 0.0)
    still = features(t, *_both(hip, knee, np.where(on, 0.5, 8.0), dt), 0.0)
    moving = features(t, *_both(hip, knee, np.where(on, 6.0, 8.0), dt), 0.0)
    assert still.held_hip_nm == pytest.approx(8.0, abs=0.3)
    assert still.held_knee_nm is not None and still.held_knee_nm < RIGID_KNEE_NM
    assert candidate(still) == "rigid"
    assert moving.held_hip_nm is None and candidate(moving) != "rigid"


def test_a_hip_hit_is_rigid_only_with_the_knee_loaded() -> None:
    """A 10 Nm hip hit lasting 20 ms on a moving leg: with the knee near 0 (a foot coming down
    on a cord), not rigid; with the knee loaded −20 Nm as in stance (a foot landing on the
    bar), rigid."""
    dt = 1 / RATE_HZ
    t = np.arange(-0.04, 0.3, dt)
    speed = np.full_like(t, 10.0)
    hit = np.clip(10.0 - 1000.0 * np.abs(t - 0.2), 0.0, None)
    landing = np.where((t > 0.19) & (t < 0.25), -20.0, 0.0)
    f_cord = features(t, *_both(hit, 0 * t, speed, dt), 0.0)
    f_bar = features(t, *_both(hit, landing, speed, dt), 0.0)
    for f in (f_cord, f_bar):
        assert f.joint == "hip" and f.slope_nm_s is not None
        assert f.slope_nm_s > IMPACT_SLOPE_NM_S
        assert f.contact_s is not None and f.contact_s < IMPACT_S
    assert f_cord.knee_low_nm is not None and f_cord.knee_low_nm > -IMPACT_KNEE_LOAD_NM
    assert candidate(f_cord) != "rigid"
    assert f_bar.knee_low_nm is not None and f_bar.knee_low_nm < -IMPACT_KNEE_LOAD_NM
    assert candidate(f_bar) == "rigid"


def _swap(pair: tuple[np.ndarray, ...]) -> tuple[np.ndarray, np.ndarray, float, np.ndarray]:
    tau, qd = pair
    return tau, np.array([GAIN, GAIN]), 2.0, qd


def test_a_class_under_the_measured_precision_is_unclassified() -> None:
    rigid = _reads_as("rigid")
    cls, conf, reason = classify(rigid, {"rigid": (9, 10)})
    assert (cls, conf, reason) == ("rigid", 0.9, None)
    cls, conf, reason = classify(rigid, {"rigid": (7, 10)})
    assert cls == UNCLASSIFIED and conf is None
    assert reason is not None and "7 of 10" in reason and "0.70" in reason
    cls, _, reason = classify(ClassFeatures(None, None, None, None))
    assert cls == UNCLASSIFIED and reason is not None and "never crosses" in reason
    # the shipped measurement: every class reported is one measured at 0.8 or better
    for name, (right, given) in MEASURED.items():
        assert given > 0, name
        assert candidate(_reads_as(name)) == name
        if right / given < MIN_PRECISION:
            assert classify(_reads_as(name))[0] == UNCLASSIFIED, name


def _reads_as(name: str) -> ClassFeatures:
    return {"rigid": ClassFeatures(0.1, "knee", 300.0, 9.0, 0.5, 9.0, 0.2, 9.0),
            "rope": ClassFeatures(0.1, "knee", 200.0, 5.0, 4.0, 5.0, 0.2, 1.0),
            "soft": ClassFeatures(0.1, "knee", 50.0, 3.0, 4.0, 3.0, 0.2, None)}[name]


# used for nothing else: not logs/'s seed 0, nor the seeds MEASURED came from (1-5, with 1 and
# 3 for the default controller), nor the underbrush seeds 6, 7 and 12-21 the rule's bars were
# chosen on, nor 22-29 they were checked on (mboreplay/obstacle_class.py)
FRESH_SEEDS = (8, 9)


def _simulate(job: tuple[str, int, str]) -> str:
    from mboreplay.sim.run import RunOptions, simulate

    scenario, seed, out = job
    simulate(RunOptions(scenario, "underbrush", duration_s=8.0, seed=seed, truth_seed=seed + 1),
             Path(out), "bag")
    return out


@pytest.fixture(scope="module")
def fresh_runs(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    """The underbrush controller on rigid, rope, soft and bungee, FRESH_SEEDS, 8 s each.

    8 s reaches every obstacle of each scenario (4 s would see the first cord only); the 8
    independent runs go two at a time.
    """
    pytest.importorskip("mujoco")
    base = tmp_path_factory.mktemp("fresh-classes")
    jobs = [(sc, seed, str(base / f"{sc}-{seed}.bag"))
            for seed in FRESH_SEEDS for sc in ("rigid", "rope", "soft", "bungee")]
    ctx = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max(1, min(2, os.cpu_count() or 1)), mp_context=ctx) as pool:
        return [Path(p) for p in pool.map(_simulate, jobs)]


def test_classes_on_fresh_runs_are_right_or_unclassified(fresh_runs: list[Path]) -> None:
    """On fresh underbrush runs, every class given is right at least 80 % of the time, and at
    least 80 % of the rigid beam's detected entanglements are classed rigid.

    The count is over the rigid beam's *detected* entanglements (truth-entangled swings whose
    τ̂ crossed the threshold at or after the truth onset, as the confusion matrix counts them):
    a class belongs to an event, and a swing the observer never flagged has none. Measured on
    these seeds: 19 of 23 classed rigid (0.83), rigid right 19 of 22 (0.86); the 23 are of
    29 entangled swings (detection, the sweep's recall, misses 6 at 2 Nm), so 19 of 29 of all
    the beam's entanglements. The 4 missed are all contacts already on the beam at lift-off
    and over within 14 ms (the truth's), before the recovered torque is read (LIFTOFF_SKIP_S:
    until then it still carries the ground's reaction leaving the foot, the same fall). On
    eight other held-out seeds (22-29) the same rule found 75 of 93 (0.81, right 75 of 90): 80 %
    is about what this bench's signals allow under this controller, not a margin.
    """
    from tests.measure_classes import measure

    result = measure(fresh_runs)
    counts = result["reported"]["counts"]
    given = {c: sum(row[c] for row in counts.values()) for c in ("rigid", "rope", "soft")}
    assert given["rigid"] >= 5, counts
    for cls, n in given.items():
        if n:
            assert counts[cls][cls] / n >= MIN_PRECISION, (cls, counts)
    rigid = counts["rigid"]
    assert rigid["rigid"] >= 0.8 * sum(rigid.values()), rigid
    # what the detected entanglements are of: every truth-entangled swing of the beam
    assert sum(rigid.values()) <= result["entanglements"]["rigid"]

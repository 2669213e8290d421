"""Table I's measures of one walking log: power and forward speed, free and among obstacles.

- Power (W) per joint sample: Σ_joints τ·q̄̇ + (τ/k_t)²·R, the mechanical power plus the
  copper losses of the motor model of DOMAIN.md §1 (R = 0.174 Ω; joint-side k_t 0.546, 0.546
  and 1.092 Nm/A for abad, hip and knee), from the logged effort and velocity. The effort at a
  stamp is the torque over the sample interval that ends there (the bench's, and a driver's
  averaged current), so it is paired with that interval's mean velocity, q̄̇_k = (q̇_{k−1} +
  q̇_k)/2: pairing it with q̇_k instead over-counts by ½·τ·Δq̇ ∝ M·q̈²·Δt, which is always
  positive — +6 % on the bench's retraction-heavy runs, against 0.3–0.8 % for the midpoint.
  Joints are matched to their type by name (Spirit's "8", "0", "1", …); a log whose joints
  are not Spirit's has no power.
- Forward speed (m/s): the body's world linear velocity along the log's direction of travel
  (the horizontal displacement from its first to its last body sample; world x when the robot
  moved less than MIN_TRAVEL_M), so a robot turned round (knee forward) walks forward too.
- The split: a sample is *among obstacles* when it lies within `Margins.obstacle_s` of an
  obstacle contact of any leg (the truth's contact intervals, or the detected events'
  onset-to-touchdown intervals on a log without truth), and *free* otherwise; both only after
  the start-up, which ends `Margins.ramp_s` after the first planned lift-off (the bench's gait
  starts at 0.5 s and ramps its speed up over 1 s, so it walks from 1.5 s on, as its summary
  counts).

These are the definitions of the bench's own summary (`mboreplay.sim.run.summarize`), which
computes them from the simulator's true torque and velocity: that makes it a second,
independent truth for this module. Nothing here imports the bench.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from mboreplay.quadsdk import JOINT_KINDS, JOINT_NAMES

if TYPE_CHECKING:
    from collections.abc import Sequence

    from mboreplay.log import JointLog
    from mboreplay.phases import Phases

#: Joint-side torque constant (Nm/A) per joint type, and the winding resistance (DOMAIN.md §1).
KT_NM_PER_A: dict[str, float] = {"abad": 0.546, "hip": 0.546, "knee": 1.092}
RESISTANCE_OHM = 0.174
#: Below this horizontal travel (m) the direction of travel is world x.
MIN_TRAVEL_M = 0.05

Interval = tuple[float, float]


@dataclass(frozen=True)
class Margins:
    """The report's definitions, as numbers (the `[report]` configuration section).

    obstacle_s: a sample within this of an obstacle contact is among obstacles (s).
    ramp_s: walking starts this long after the first planned lift-off (s).
    stall_mps, stall_window_s: a robot whose mean forward speed over the last stall_window_s
        is below stall_mps has stopped.
    reach_m: the robot's toes reach this far ahead of and behind the body (m; the bench's rule
        of thumb: the hip offset of 0.226 m plus half a stride).
    pass_m: an obstacle is passed when the rear toes are this far beyond it (m).
    end_window_s: "at the log's end" means within this of its last sample (s).
    effort_lag_samples: how far before its stamp the logged effort is centred, in samples, so
        that power pairs it with the velocity there: 0.5 for a torque over the interval that
        ends at the stamp (the bench's, and a driver's averaged current: the interval's mean
        velocity), 0 for an effort sampled at its stamp.
    """

    obstacle_s: float = 0.5
    ramp_s: float = 1.0
    stall_mps: float = 0.05
    stall_window_s: float = 1.0
    reach_m: float = 0.30
    pass_m: float = 0.03
    end_window_s: float = 0.5
    effort_lag_samples: float = 0.5


@dataclass
class Performance:
    """One log's power and speed, free and among obstacles (None where a split is empty)."""

    power_free_w: float | None
    power_obstacles_w: float | None
    speed_free_mps: float | None
    speed_obstacles_mps: float | None
    free_s: float  # time spent free and among obstacles after the start-up (s)
    obstacles_s: float
    walking_from_s: float
    split: str  # "truth" or "events": where the contact intervals came from
    power_note: str | None = None  # why there is no power, if there is none


def joint_types(joints: Sequence[str]) -> dict[str, str] | None:
    """Joint name → abad, hip or knee, for Spirit's joint names; None for other robots."""
    if not set(joints) <= set(JOINT_NAMES):
        return None
    return {j: JOINT_KINDS[JOINT_NAMES.index(j) % 3] for j in joints}


def electrical_power(log: JointLog, effort_lag_samples: float = 0.5) -> np.ndarray | None:
    """Electrical power (W) at every joint sample, or None when the joints are not Spirit's.

    The effort is paired with the velocity `effort_lag_samples` before its stamp (linear
    between samples; see Margins).
    """
    types = joint_types(log.joints)
    if types is None:
        return None
    kt = np.array([KT_NM_PER_A[types[j]] for j in log.joints])
    tau, qd = np.asarray(log.tau, dtype=float), np.asarray(log.qd, dtype=float)
    if len(qd) > 1 and effort_lag_samples:  # the first sample has only its own velocity
        lag = effort_lag_samples
        qd = np.concatenate([qd[:1], (1.0 - lag) * qd[1:] + lag * qd[:-1]])
    current = tau / kt
    return np.sum(tau * qd + current * current * RESISTANCE_OHM, axis=1)


def travel_direction(log: JointLog) -> np.ndarray | None:
    """The unit horizontal direction of travel, or None without a body stream.

    From the first to the last body sample; world x when the robot moved less than
    MIN_TRAVEL_M.
    """
    body = log.stream("body")
    if body is None or len(body) < 2:
        return None
    pos = np.asarray(body.fields["position"], dtype=float)[:, :2]
    travel = pos[-1] - pos[0]
    length = float(np.hypot(*travel))
    return travel / length if length >= MIN_TRAVEL_M else np.array([1.0, 0.0])


def _along_travel(log: JointLog, field: str) -> tuple[np.ndarray, np.ndarray] | None:
    """(t, a·u): a body field's horizontal part along the direction of travel u."""
    body, u = log.stream("body"), travel_direction(log)
    if body is None or u is None:
        return None
    pos = np.asarray(body.fields["position"], dtype=float)[:, :2]
    values = pos - pos[0] if field == "position" else np.asarray(body.fields[field])[:, :2]
    return np.asarray(body.t, dtype=float), values @ u


def forward_speed(log: JointLog) -> tuple[np.ndarray, np.ndarray] | None:
    """(t, v): the body's speed (m/s) along the direction of travel, or None without a body."""
    return _along_travel(log, "linear")


def travelled(log: JointLog) -> tuple[np.ndarray, np.ndarray] | None:
    """(t, s): the body's distance (m) from its first sample along the direction of travel."""
    return _along_travel(log, "position")


def truth_intervals(log: JointLog) -> list[Interval] | None:
    """[first, last] sample times of each run of obstacle contact on any leg (the truth)."""
    truth = log.stream("truth_contact")
    if truth is None:
        return None
    touching = np.asarray(truth.fields["contact"], dtype=bool).any(axis=1)
    return runs(np.asarray(truth.t, dtype=float), np.asarray(touching))


def runs(t: np.ndarray, flags: np.ndarray) -> list[Interval]:
    """[first, last] times of each run of True in `flags` (sampled at `t`)."""
    f = np.concatenate([[False], np.asarray(flags, dtype=bool), [False]])
    starts = np.flatnonzero(~f[:-1] & f[1:])
    ends = np.flatnonzero(f[:-1] & ~f[1:]) - 1
    return [(float(t[a]), float(t[b])) for a, b in zip(starts, ends, strict=True)]


def near(t: np.ndarray, intervals: Sequence[Interval], margin_s: float) -> np.ndarray:
    """Whether each time lies within `margin_s` of one of the closed intervals."""
    out = np.zeros(len(t), dtype=bool)
    for a, b in intervals:
        lo = int(np.searchsorted(t, a - margin_s, side="left"))
        hi = int(np.searchsorted(t, b + margin_s, side="right"))
        out[lo:hi] = True
    return out


def walking_start(phases: Phases, ramp_s: float) -> float:
    """When walking starts: `ramp_s` after the first planned lift-off of any leg (s)."""
    lifts = [float(leg.lift_off_s[0]) for leg in phases.legs.values() if len(leg.lift_off_s)]
    return (min(lifts) if lifts else 0.0) + ramp_s


def is_walking(phases: Phases | None) -> bool:
    """A log walks when every leg has both planned stance and swing (a stand has no stance)."""
    return bool(phases is not None and phases.legs
                and all(len(leg.lift_off_s) and len(leg.touchdown_s)
                        for leg in phases.legs.values()))


def _mean(values: np.ndarray, mask: np.ndarray) -> float | None:
    ok = mask & np.isfinite(values)
    return float(values[ok].mean()) if ok.any() else None


def performance(log: JointLog, phases: Phases, intervals: Sequence[Interval], split: str,
                margins: Margins | None = None) -> Performance:
    """Power and speed of a walking log, split by the obstacle-contact `intervals` (s).

    `split` names where the intervals came from ("truth" or "events").
    """
    m = margins or Margins()
    start = walking_start(phases, m.ramp_s)
    t = np.asarray(log.t, dtype=float)
    walking = t > start
    among = near(t, intervals, m.obstacle_s)
    power = electrical_power(log, m.effort_lag_samples)
    speed = forward_speed(log)
    if speed is not None:
        ts, v = speed
        s_walk, s_among = ts > start, near(ts, intervals, m.obstacle_s)
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    return Performance(
        power_free_w=None if power is None else _mean(power, walking & ~among),
        power_obstacles_w=None if power is None else _mean(power, walking & among),
        speed_free_mps=None if speed is None else _mean(v, s_walk & ~s_among),
        speed_obstacles_mps=None if speed is None else _mean(v, s_walk & s_among),
        free_s=round(float(np.sum(walking & ~among)) * dt, 6),
        obstacles_s=round(float(np.sum(walking & among)) * dt, 6),
        walking_from_s=round(start, 6),
        split=split,
        power_note=None if power is not None else (
            "no power: the motor model is Spirit 40's (DOMAIN §1) and these joints are not "
            "Spirit's"),
    )


def mean_speed_at_end(log: JointLog, window_s: float) -> float | None:
    """The mean forward speed (m/s) over the last `window_s` of the body stream."""
    speed = forward_speed(log)
    if speed is None:
        return None
    t, v = speed
    last = t >= t[-1] - window_s
    return float(v[last].mean())

"""Plausibility checks on joint samples: values that no log format protects.

A flipped digit in a CSV or a flipped bit in a message changes a value silently. Once the
model is loaded, the samples are checked against what the robot can do: finite values,
positions within the joint limits (by a margin), speeds within the velocity limits and
efforts within the torque limits (by a factor), and time that never runs backwards. Each
violation is reported (how many samples, the first times) and the samples are masked like a
gap: dropped, with a gap in `meta.gaps` where they were, so the observer never integrates
across them. Ingestion stays model-free; replay and identify call `mask_implausible`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from mboreplay.log import JointLog

if TYPE_CHECKING:
    from mboreplay.robot import RobotModel

#: Positions may exceed the model's joint limits by this much (rad or m) before they count.
POSITION_MARGIN = 0.2
#: Speeds and efforts may exceed the model's limits by this factor before they count.
LIMIT_FACTOR = 2.0
#: The first times listed per violation.
FIRST_TIMES = 3


@dataclass(frozen=True)
class Violation:
    """One kind of implausible value: what, which samples (a mask over the log's rows)."""

    what: str
    bad: np.ndarray  # bool, one per joint sample

    def text(self, t: np.ndarray, where: str) -> str:
        """'LOG: 3 samples with NaN or inf (first at 0.102 s, 0.250 s, 0.300 s): masked'."""
        idx = np.flatnonzero(self.bad)
        first = ", ".join(f"{t[i]:.3f} s" for i in idx[:FIRST_TIMES])
        return f"{where}: {len(idx)} samples with {self.what} (first at {first}): masked as gaps"


def _limits(robot: RobotModel, joints: tuple[str, ...]) -> dict[str, np.ndarray]:
    """Per log joint: lower, upper (position), speed and effort limits (inf where none)."""
    pm = robot.model
    qi, vi = robot.q_index, robot.v_index
    n = len(joints)
    out = {k: np.full(n, np.inf) for k in ("upper", "speed", "effort")}
    out["lower"] = np.full(n, -np.inf)
    continuous = set(robot.continuous_joints)
    for j, name in enumerate(joints):
        if name in qi and name not in continuous:
            lo, hi = float(pm.lowerPositionLimit[qi[name]]), float(pm.upperPositionLimit[qi[name]])
            if np.isfinite(lo) and np.isfinite(hi) and lo < hi:
                out["lower"][j], out["upper"][j] = lo, hi
        if name in vi:
            for key, arr in (("speed", pm.velocityLimit), ("effort", pm.effortLimit)):
                value = float(arr[vi[name]])
                if np.isfinite(value) and value > 0:
                    out[key][j] = value
    return out


def violations(log: JointLog, robot: RobotModel) -> list[Violation]:
    """Every kind of implausible sample of `log` for `robot` (empty when all are plausible)."""
    lim = _limits(robot, log.joints)
    found = []
    with np.errstate(invalid="ignore"):
        nonfinite = ~(np.isfinite(log.q) & np.isfinite(log.qd) & np.isfinite(log.tau)).all(axis=1)
        nonfinite |= ~np.isfinite(log.t)
        q = np.nan_to_num(log.q)
        position = ((q < lim["lower"] - POSITION_MARGIN)
                    | (q > lim["upper"] + POSITION_MARGIN)).any(axis=1)
        speed = (np.abs(np.nan_to_num(log.qd)) > LIMIT_FACTOR * lim["speed"]).any(axis=1)
        effort = (np.abs(np.nan_to_num(log.tau)) > LIMIT_FACTOR * lim["effort"]).any(axis=1)
        t = np.nan_to_num(log.t, nan=-np.inf)
        latest = np.maximum.accumulate(t) if len(t) else t
        backwards = np.zeros(len(t), dtype=bool)
        backwards[1:] = t[1:] < latest[:-1]
    kinds = (
        ("NaN or inf", nonfinite),
        (f"positions beyond the joint limits by over {POSITION_MARGIN} rad", position),
        (f"velocities over {LIMIT_FACTOR:g}× the speed limits", speed),
        (f"efforts over {LIMIT_FACTOR:g}× the torque limits", effort),
        ("time running backwards", backwards),
    )
    for what, bad in kinds:
        if bad.any():
            found.append(Violation(what, bad))
    return found


def mask_implausible(log: JointLog, robot: RobotModel) -> tuple[JointLog, list[str]]:
    """`log` without its implausible samples (each run of them a gap), and the warnings."""
    found = violations(log, robot)
    if not found:
        return log, []
    where = log.meta.path or "the log"
    warnings = [v.text(log.t, where) for v in found]
    bad = np.logical_or.reduce([v.bad for v in found])
    keep = ~bad
    if not keep.any():
        from mboreplay.errors import LogFormatError

        raise LogFormatError(f"{warnings[0]}; no plausible joint sample is left")
    gaps = list(log.meta.gaps)
    t_keep = log.t[keep]
    # each run of masked samples: a gap from the last kept sample before to the first after
    edges = np.flatnonzero(np.diff(np.concatenate(([0], bad.astype(np.int8), [0]))))
    for a, b in zip(edges[::2], edges[1::2], strict=True):
        before = log.t[keep[:a].nonzero()[0][-1]] if keep[:a].any() else None
        after_idx = np.flatnonzero(keep[b:])
        if before is None or not len(after_idx):
            continue
        gaps.append((float(before), float(log.t[b + after_idx[0]])))
    meta = log.meta.copy()
    meta.gaps = sorted(set(gaps))
    meta.warnings = [*meta.warnings, *warnings]
    masked = JointLog(t_keep, log.start_ns, log.joints, log.q[keep], log.qd[keep],
                      log.tau[keep], log.streams, meta)
    return masked, warnings

"""Gait phases: stance and swing intervals per leg, and where they came from.

Three sources, recorded in `Phases.source`:
- `plan`: the JointLog stream `contact_plan` (Quad-SDK `local_plan` or `control/grfs`);
- `measured`: the stream `contact_measured`;
- `inferred`: from the foot's height and vertical speed, by forward kinematics, for logs
  that carry no contact.

Timing rule (exact to the sample): a contact stream holds each value until its next sample, so a
lift-off happens at the first stream sample that says swing after one that says stance, and a
touchdown at the first that says stance after swing. On any other time grid (the joint samples,
the observer's ticks) an event falls on the first grid point at or after it, and the phase at a
grid point is the value of the latest stream sample at or before it (the first value before the
stream starts). Stamps are integer nanoseconds, so "at" uses a 0.25 ns tolerance.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

from mboreplay.errors import PhaseError
from mboreplay.timegrid import TOL_S, first_at_or_after

if TYPE_CHECKING:
    from mboreplay.log import JointLog
    from mboreplay.robot import RobotModel

PhaseSource = Literal["plan", "measured", "inferred"]
SOURCES: tuple[str, ...] = ("plan", "measured", "inferred")
STREAM_OF: dict[str, str] = {"plan": "contact_plan", "measured": "contact_measured"}

#: Defaults of the inference from forward kinematics.
HEIGHT_TOL_M = 0.02  # foot within this of its ground level (5th percentile of its height)
SPEED_TOL_MPS = 0.15  # and moving up or down slower than this
MIN_PHASE_S = 0.04  # shorter stance or swing runs are merged into their neighbours


@dataclass
class LegPhases:
    """One leg's contact sequence and its transitions (times in s from the log start)."""

    leg: str
    t: np.ndarray  # where the contact value is known (stream sample times)
    contact: np.ndarray  # bool, True = stance
    lift_off_s: np.ndarray
    touchdown_s: np.ndarray

    @classmethod
    def from_samples(cls, leg: str, t: np.ndarray, contact: np.ndarray) -> LegPhases:
        """Transitions of a sampled contact sequence (see the module's timing rule)."""
        c = np.asarray(contact, dtype=bool)
        t = np.asarray(t, dtype=float)
        change = np.flatnonzero(c[1:] != c[:-1]) + 1
        lift = change[~c[change]]
        down = change[c[change]]
        return cls(leg, t, c, t[lift], t[down])

    def stance_at(self, times: np.ndarray) -> np.ndarray:
        """Planned (or measured, inferred) stance at each time: the latest value at or before.

        Counted from the transitions (few) rather than looked up in the stream (long): the
        value flips at the first time at or after each transition.
        """
        times = np.asarray(times, dtype=float)
        if len(self.t) == 0:
            return np.zeros(len(times), dtype=bool)
        flips = np.sort(np.concatenate([self.lift_off_s, self.touchdown_s]))
        if np.all(np.diff(times) >= 0):
            mark = np.bincount(first_at_or_after(times, flips), minlength=len(times) + 1)
            count = np.cumsum(mark[:-1])
        else:
            count = np.searchsorted(flips, times + TOL_S, side="right")
        return np.where(count % 2 == 1, not self.contact[0], self.contact[0])

    def swings(self) -> np.ndarray:
        """(k, 2) array of [lift-off, next touchdown) in s; the touchdown is nan if none follows."""
        out = np.full((len(self.lift_off_s), 2), np.nan)
        out[:, 0] = self.lift_off_s
        nxt = np.searchsorted(self.touchdown_s, self.lift_off_s, side="right")
        has = nxt < len(self.touchdown_s)
        out[has, 1] = self.touchdown_s[nxt[has]]
        return out

    def intervals(self, kind: Literal["stance", "swing"], end_s: float) -> np.ndarray:
        """(k, 2) array of [start, end) in s of every stance or swing run, up to `end_s`."""
        if len(self.t) == 0:
            return np.zeros((0, 2))
        want = kind == "stance"
        starts = self.touchdown_s if want else self.lift_off_s
        ends = self.lift_off_s if want else self.touchdown_s
        if bool(self.contact[0]) == want:
            starts = np.concatenate([[self.t[0]], starts])
        if len(ends) == 0:  # one run to the end (a leg that never switches)
            return np.column_stack([starts, np.full(len(starts), end_s)])
        stop = np.searchsorted(ends, starts, side="right")
        finish = np.where(stop < len(ends), ends[np.minimum(stop, len(ends) - 1)], end_s)
        return np.column_stack([starts, finish])


@dataclass
class Phases:
    """Stance and swing per leg, and the source they came from."""

    source: str
    legs: dict[str, LegPhases]
    detail: dict[str, Any]

    def stance(self, times: np.ndarray) -> dict[str, np.ndarray]:
        """Leg → stance flags at the given times."""
        return {name: leg.stance_at(times) for name, leg in self.legs.items()}

    def lift_off_index(self, leg: str, grid: np.ndarray) -> np.ndarray:
        """Indices of the grid points where `leg` lifts off (first point at or after each)."""
        idx = first_at_or_after(grid, self.legs[leg].lift_off_s)
        return idx[idx < len(grid)]

    def summary(self, end_s: float) -> dict[str, Any]:
        """The JSON record: source, and per leg the counts and mean durations of each phase."""
        legs = {}
        for name, leg in self.legs.items():
            rec: dict[str, Any] = {}
            for kind in ("stance", "swing"):
                iv = leg.intervals(kind, end_s)
                rec[kind] = {"count": len(iv),
                             "mean_s": round(float(np.mean(iv[:, 1] - iv[:, 0])), 6)
                             if len(iv) else None}
            legs[name] = rec
        return {"source": self.source, **self.detail, "legs": legs}


def phases_from_stream(log: JointLog, source: str, legs: list[str]) -> Phases:
    """Phases from the log's `contact_plan` or `contact_measured` stream, legs mapped by name."""
    name = STREAM_OF[source]
    stream = log.stream(name)
    if stream is None or len(stream) == 0:
        have = ", ".join(s for s in STREAM_OF.values() if log.stream(s)) or "none"
        raise PhaseError(f"{(log.meta.path or 'the log')}: phases from {source!r} need the "
                         f"stream {name}, which the log lacks (contact streams it has: {have})")
    missing = [leg for leg in legs if leg not in stream.columns]
    if missing:
        raise PhaseError(f"{(log.meta.path or 'the log')}: stream {name} has legs "
                         f"{list(stream.columns)}, not the model's {missing}")
    contact = np.asarray(stream.fields["contact"], dtype=bool)
    out = {leg: LegPhases.from_samples(leg, stream.t, contact[:, stream.columns.index(leg)])
           for leg in legs}
    return Phases(source, out, {"stream": name, "topic": stream.source})


def _debounce(c: np.ndarray, t: np.ndarray, min_s: float) -> np.ndarray:
    """Merge runs shorter than `min_s` into their neighbours (short swings first, then stance)."""
    c = c.copy()
    for value in (False, True):
        change = np.flatnonzero(c[1:] != c[:-1]) + 1
        starts = np.concatenate([[0], change])
        ends = np.concatenate([change, [len(c)]])
        for s, e in zip(starts, ends, strict=True):
            inner = s > 0 and e < len(c)  # a run at either end of the log is never too short
            if inner and c[s] == value and t[e - 1] - t[s] < min_s:
                c[s:e] = not value
    return c


def infer_phases(
    log: JointLog,
    robot: RobotModel,
    *,
    height_tol_m: float = HEIGHT_TOL_M,
    speed_tol_mps: float = SPEED_TOL_MPS,
    min_phase_s: float = MIN_PHASE_S,
) -> Phases:
    """Stance where the foot is near its ground level and nearly still vertically.

    The foot's height z (root frame, z up) comes from batch forward kinematics; its ground
    level is the 5th percentile of z over the log; ż is a central difference. Runs shorter than
    `min_phase_s` are merged. Transitions fall on joint samples.
    """
    from mboreplay.dynamics import BatchDynamics

    if not robot.is_legged:
        raise PhaseError(f"robot model {robot.name!r} has no legs: no phases to infer")
    cols = [log.joint_index(n) for n in robot.joint_names]
    feet = {leg: robot.chain(leg).foot_frame for leg in robot.legs}
    pos = BatchDynamics(robot).frame_positions(log.q[:, cols], list(feet.values()))
    out = {}
    for leg, frame in feet.items():
        z = pos[frame][:, 2]
        ground = float(np.percentile(z, 5.0))
        zd = np.gradient(z, log.t) if len(z) > 1 else np.zeros_like(z)
        contact = (z < ground + height_tol_m) & (np.abs(zd) < speed_tol_mps)
        out[leg] = LegPhases.from_samples(leg, log.t, _debounce(contact, log.t, min_phase_s))
    detail = {"height_tol_m": height_tol_m, "speed_tol_mps": speed_tol_mps,
              "min_phase_s": min_phase_s}
    return Phases("inferred", out, detail)


def detect_phases(log: JointLog, robot: RobotModel, source: str | None = None) -> Phases | None:
    """Phases from `source`, or the best the log offers: plan, then measured, then inferred.

    Returns None for a robot without legs when no source is asked for.
    """
    legs = list(robot.legs)
    if source is not None and source not in SOURCES:
        raise PhaseError(f"unknown phase source {source!r}; choose one of {', '.join(SOURCES)}")
    if not legs:
        if source is None:
            return None
        raise PhaseError(f"robot model {robot.name!r} has no legs, so no {source} phases; "
                         "run it with --reset none")
    if source is None:
        source = next((s for s in ("plan", "measured") if log.stream(STREAM_OF[s])), "inferred")
    if source == "inferred":
        return infer_phases(log, robot)
    return phases_from_stream(log, source, legs)

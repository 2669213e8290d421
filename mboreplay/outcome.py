"""Success and obstacles cleared, from the truth a bench log records (Tables I and II).

The obstacles' positions along the aisle come from the log's `ground_truth/params`
(`obstacles[].x`, m from the robot's start), the robot's progress from its body stream
(`mboreplay.performance.travelled`) and the legs' obstacle contact from `truth_contact`. With
d the distance travelled at the log's end, the toes reach from d − reach to d + reach
(`Margins.reach_m`, 0.30 m, the bench's rule of thumb), and each obstacle at x is:
    not reached              d + reach < x;
    reached, not yet passed  otherwise, while d − reach ≤ x + pass (`Margins.pass_m`, 3 cm);
    held                     passed, but the robot has stopped (`mean_speed_at_end` below
                             `Margins.stall_mps`) with a leg on it at the log's end (a leg in
                             contact within `Margins.end_window_s` of the end whose hip is
                             nearest to this obstacle);
    cleared                  passed otherwise.
The run is a success when every obstacle is cleared (with none: when the robot has not
stopped), a failure when it has stopped in front of an obstacle it reached, and not judged
otherwise: an obstacle the log never reached, or one it was still passing or held by, is not
a failure to clear it (a longer log would tell). Without the truth there is no judgement: the
paper's success is the operator's.

The bench's own summary (`mboreplay.sim.run.summarize`) judges from the simulator's state,
which a log does not record: it calls a passed obstacle cleared when the bar is back within
5 cm of rest, and a run whose last second is slow a failure wherever it stopped. The two agree
except where a taut rope holds the rear legs of a robot that has passed it (`held` here,
`cleared` and stopped there).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from mboreplay.performance import (
    Margins,
    forward_speed,
    mean_speed_at_end,
    travel_direction,
    travelled,
)

if TYPE_CHECKING:
    from collections.abc import Mapping

    from mboreplay.log import JointLog
    from mboreplay.robot import RobotModel

NOT_REACHED, PASSING, HELD, CLEARED = ("not reached", "reached, not yet passed", "held",
                                       "cleared")


@dataclass
class ObstacleState:
    """One obstacle at the log's end."""

    name: str
    kind: str
    x_m: float
    status: str


@dataclass
class Outcome:
    """A bench log's judgement: success True, False or None (not judged), and why."""

    success: bool | None
    why: str
    cleared: int
    total: int
    distance_m: float
    stopped: bool
    obstacles: list[ObstacleState] = field(default_factory=list)

    @property
    def not_reached(self) -> int:
        """How many obstacles the robot never reached."""
        return sum(o.status == NOT_REACHED for o in self.obstacles)


def hip_offsets(robot: RobotModel) -> dict[str, np.ndarray]:
    """Leg → its first joint's position (m, 3) in the trunk's frame, from the model."""
    model = robot.model
    return {leg: np.array(model.jointPlacements[model.getJointId(joints[0])].translation)
            for leg, joints in robot.legs.items()}


def obstacles_of(log: JointLog) -> list[dict[str, Any]] | None:
    """The obstacles a bench log records (name, kind, x), or None on a log without them."""
    truth = log.meta.truth_params
    if not isinstance(truth, dict) or not isinstance(truth.get("obstacles"), list):
        return None
    return [ob for ob in truth["obstacles"]
            if isinstance(ob, dict) and {"kind", "x"} <= set(ob)]


def leg_along_travel(log: JointLog, leg_offset: np.ndarray, times: np.ndarray) -> np.ndarray:
    """Where a leg's hip is (m along the direction of travel, from the start) at `times`.

    The hip offset is turned by the body's orientation, so a robot turned round (knee
    forward) has its front legs behind.
    """
    body, along, u = log.stream("body"), travelled(log), travel_direction(log)
    if body is None or along is None or u is None:
        return np.full(len(times), np.nan)
    t, s = along
    idx = np.clip(np.searchsorted(t, times, side="right") - 1, 0, len(t) - 1)
    x, y, z, w = np.asarray(body.fields["orientation"], dtype=float)[idx].T
    # the first two rows of the rotation matrix of the unit quaternion (x, y, z, w)
    ox, oy, oz = leg_offset
    wx = (1 - 2 * (y * y + z * z)) * ox + 2 * (x * y - z * w) * oy + 2 * (x * z + y * w) * oz
    wy = 2 * (x * y + z * w) * ox + (1 - 2 * (x * x + z * z)) * oy + 2 * (y * z - x * w) * oz
    return s[idx] + wx * u[0] + wy * u[1]


def nearest_obstacle(obstacles: list[dict[str, Any]], x_m: float) -> int | None:
    """The index of the obstacle nearest to `x_m` along the aisle (None if there are none)."""
    if not obstacles or not np.isfinite(x_m):
        return None
    return int(np.argmin([abs(float(ob["x"]) - x_m) for ob in obstacles]))


def outcome(log: JointLog, hips: Mapping[str, np.ndarray], walking_from_s: float,
            margins: Margins | None = None) -> Outcome | None:
    """Success and obstacles cleared (see the module docstring); None without the truth."""
    m = margins or Margins()
    obstacles = obstacles_of(log)
    along = travelled(log)
    if obstacles is None or along is None or forward_speed(log) is None:
        return None
    t, s = along
    d = float(s[-1])
    end_speed = mean_speed_at_end(log, m.stall_window_s)
    stopped = bool(t[-1] > walking_from_s and end_speed is not None and end_speed < m.stall_mps)
    held = _held(log, obstacles, hips, m) if stopped else set()
    states = []
    for i, ob in enumerate(obstacles):
        x = float(ob["x"])
        if d + m.reach_m < x:
            status = NOT_REACHED
        elif d - m.reach_m <= x + m.pass_m:
            status = PASSING
        else:
            status = HELD if i in held else CLEARED
        states.append(ObstacleState(str(ob.get("name", f"obstacle {i}")), str(ob["kind"]), x,
                                    status))
    cleared = sum(o.status == CLEARED for o in states)
    success, why = _judge(states, stopped, d, float(t[-1]))
    return Outcome(success, why, cleared, len(states), round(d, 4), stopped, states)


def _held(log: JointLog, obstacles: list[dict[str, Any]], hips: Mapping[str, np.ndarray],
          m: Margins) -> set[int]:
    """The obstacles a leg touches at the log's end (each contact given to the nearest one)."""
    truth = log.stream("truth_contact")
    if truth is None or len(truth) == 0:
        return set()
    contact = np.asarray(truth.fields["contact"], dtype=bool)
    end = truth.t >= truth.t[-1] - m.end_window_s
    out = set()
    for leg, offset in hips.items():
        if leg not in truth.columns:
            continue
        hits = np.flatnonzero(end & contact[:, truth.columns.index(leg)])
        if len(hits):
            x = leg_along_travel(log, offset, np.asarray(truth.t)[hits[-1:]])[0]
            k = nearest_obstacle(obstacles, float(x))
            if k is not None:
                out.add(k)
    return out


def _judge(states: list[ObstacleState], stopped: bool, d: float,
           end_s: float) -> tuple[bool | None, str]:
    if not states:
        return ((False, f"no obstacle; the robot stopped ({d:.2f} m in)") if stopped
                else (True, "no obstacle; the robot kept moving"))
    if all(o.status == CLEARED for o in states):
        return True, "every obstacle cleared"
    passing = [o for o in states if o.status == PASSING]
    if stopped and passing:
        return False, (f"the robot stopped {d:.2f} m in, in front of the obstacle at "
                       f"{passing[0].x_m:.2f} m")
    parts = []
    for o in states:
        if o.status == NOT_REACHED:
            parts.append(f"the log ends before the obstacle at {o.x_m:.2f} m")
        elif o.status == PASSING:
            parts.append(f"the log ends while passing the obstacle at {o.x_m:.2f} m")
        elif o.status == HELD:
            parts.append(f"the log ends with the robot stopped and a leg on the obstacle at "
                         f"{o.x_m:.2f} m")
    return None, f"not judged: {'; '.join(parts)} ({end_s:.1f} s, {d:.2f} m)"

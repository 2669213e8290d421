"""The bench's `local_plan`: what it publishes, and how the robot's code reads it back.

The bench plays Quad-SDK's local planner: a plan at 333 Hz (on the 500 Hz control ticks where a
3 ms clock ticks). As the source's `publishLocalPlan` does, state 0 is at `state_timestamp` (the
latest robot state's stamp) and the later states on the planner's fixed 0.03 s grid (the first
interval is the time left to the next grid point, `first_element_duration_`), each carrying the
planned contact of its grid interval. The gait's lift-offs and touchdowns fall on that grid, so
the plan's are the same in every message. The robot's estimator and swing controller read it as
the source does
(DOMAIN.md §3a, §4): t_now = tick − state_timestamp, the earlier state of the interval, no
interpolation. This reading is the bench's own; the offline replay has its own (mboreplay.plan),
so that the two agreeing is a test of both.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mboreplay.sim.gait import Gait

PLAN_DT_S = 0.03
PLAN_DT_NS = 30_000_000
PLAN_PERIOD_NS = 3_000_000  # Quad-SDK's 333 Hz local planner, on an exact 3 ms clock
#: States past a whole swing, so that the next planned touchdown is always inside the plan.
HORIZON_MARGIN = 3


def horizon_states(gait: Gait) -> int:
    """States per plan: a whole swing of 0.03 s intervals plus `HORIZON_MARGIN` (12 at 0.54 s).

    A leg that has just lifted off touches down at state ceil(swing / 0.03) of the plan.
    """
    return math.ceil(gait.swing_s / PLAN_DT_S - 1e-9) + HORIZON_MARGIN


def publishes(tick: int, control_hz: int) -> bool:
    """Whether control tick `tick` is the first at or after a tick of the 3 ms planner clock."""
    tick_ns = 1_000_000_000 // control_hz
    now, before = tick * tick_ns, (tick - 1) * tick_ns
    return tick == 0 or now // PLAN_PERIOD_NS > before // PLAN_PERIOD_NS


@dataclass(frozen=True)
class LocalPlan:
    """One local_plan message: state_timestamp, its states' stamps (K, ns), contact (K × legs)."""

    state_timestamp_ns: int
    state_ns: np.ndarray
    contact: np.ndarray

    @classmethod
    def from_gait(
        cls, gait: Gait | None, stamp_ns: int, start_ns: int, n_states: int
    ) -> LocalPlan:
        """The plan published at `stamp_ns` (`start_ns`: t = 0), its first state there.

        The grid starts at the gait's start (the planner's initial timestamp); each state has
        the contact of its grid interval (the gait at the interval's middle). With no gait (the
        robot on its stand, feet in the air) every state is swing.
        """
        grid0 = start_ns + round((gait.start_s if gait else 0.0) * 1e9)
        n = (stamp_ns - grid0) // PLAN_DT_NS  # the grid interval holding the stamp
        ahead = grid0 + (n + 1 + np.arange(n_states - 1, dtype=np.int64)) * PLAN_DT_NS
        state_ns = np.concatenate([[stamp_ns], ahead]).astype(np.int64)
        if gait is None:
            return cls(stamp_ns, state_ns, np.zeros((n_states, 4), dtype=bool))
        middles = grid0 - start_ns + (n + np.arange(n_states)) * PLAN_DT_NS + PLAN_DT_NS // 2
        return cls(stamp_ns, state_ns, np.array([gait.stance(float(t) * 1e-9) for t in middles]))

    def index(self, tick_ns: int) -> int:
        """The earlier state i of the interval holding t_now = tick − state_timestamp.

        states[i] − states[0] ≤ t_now < states[i+1] − states[0]; before the first state, 0;
        past the last, the last.
        """
        t_now = tick_ns - self.state_timestamp_ns
        count = int(np.count_nonzero(self.state_ns - self.state_ns[0] <= t_now))
        return min(max(count - 1, 0), len(self.state_ns) - 1)

    def contact_at(self, tick_ns: int) -> np.ndarray:
        """Planned contact per leg at a tick: that of the interval's earlier state."""
        return self.contact[self.index(tick_ns)]

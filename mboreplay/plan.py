"""The local plan as the robot's code reads it: planned contact at any tick (DOMAIN.md §3a).

Quad-SDK's estimator and swing controller do not interpolate the plan. At each tick they take
the latest `local_plan` received, compute t_now = tick − state_timestamp, find the interval
states[i].stamp − states[0].stamp ≤ t_now < states[i+1].stamp − states[0].stamp, and use the
earlier state i. Everything here is in integer nanoseconds from the log start, so that the many
exact ties (ticks and plan states on the same millisecond grid) fall as they do on the robot.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from mboreplay.log import Stream


@dataclass(frozen=True)
class PlanMessages:
    """The logged local plans, one row per message, in arrival order.

    `arrival_ns` is when each plan was received, `state_ns` its state_timestamp, `offsets_ns`
    the states' stamps relative to states[0] (P × S, padded with the last offset past a plan's
    own length `n_states`), `contact` the planned contact of each state and leg (P × S × L).
    """

    arrival_ns: np.ndarray
    state_ns: np.ndarray
    offsets_ns: np.ndarray
    n_states: np.ndarray
    contact: np.ndarray
    legs: tuple[str, ...]

    def __post_init__(self) -> None:
        p = len(self.arrival_ns)
        if self.offsets_ns.shape[0] != p or self.contact.shape[:2] != self.offsets_ns.shape:
            raise ValueError("plan arrays disagree in shape")
        if self.contact.shape[2] != len(self.legs):
            raise ValueError("plan contact has one column per leg")
        if p and np.any(np.diff(self.arrival_ns) < 0):
            raise ValueError("plans must be in arrival order")

    @classmethod
    def from_stream(cls, stream: Stream) -> PlanMessages:
        """The plans of a JointLog's `local_plan` stream (its times are the arrivals)."""
        f = stream.fields
        return cls(to_ns(stream.t), np.asarray(f["state_ns"], dtype=np.int64),
                   np.asarray(f["offsets_ns"], dtype=np.int64),
                   np.asarray(f["n_states"], dtype=np.int64),
                   np.asarray(f["contact"], dtype=bool), tuple(stream.columns))

    def __len__(self) -> int:
        return len(self.arrival_ns)

    def latest(self, ticks_ns: np.ndarray) -> np.ndarray:
        """Index of the latest plan received at or before each tick (−1 before the first)."""
        return np.searchsorted(self.arrival_ns, ticks_ns, side="right") - 1

    def state_index(self, ticks_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """For each tick: the plan used (−1: none yet) and the index of its earlier state.

        A tick before the plan's first state takes state 0; one past its last state, the last.
        """
        ticks_ns = np.asarray(ticks_ns, dtype=np.int64)
        plan = self.latest(ticks_ns)
        has = plan >= 0
        state = np.zeros(len(ticks_ns), dtype=np.int64)
        if np.any(has):
            rows = plan[has]
            t_now = ticks_ns[has] - self.state_ns[rows]
            # count of states whose offset is ≤ t_now, within the plan's own length
            within = np.arange(self.offsets_ns.shape[1])[None, :] < self.n_states[rows, None]
            count = np.sum((self.offsets_ns[rows] <= t_now[:, None]) & within, axis=1)
            state[has] = np.clip(count - 1, 0, np.maximum(self.n_states[rows] - 1, 0))
        return plan, state

    def contact_at(self, ticks_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Planned contact per tick and leg (T × L bool), and which ticks had a plan at all."""
        plan, state = self.state_index(ticks_ns)
        has = plan >= 0
        out = np.zeros((len(plan), len(self.legs)), dtype=bool)
        out[has] = self.contact[plan[has], state[has]]
        return out, has

    def contact_changes(self) -> tuple[np.ndarray, np.ndarray]:
        """Planned contact as a held signal: the times (ns) where it may change, and its value.

        Between two plan arrivals the contact changes only where the active plan's next state
        begins, so evaluating `contact_at` at the arrivals and those state starts gives the
        whole signal.
        """
        if len(self) == 0:
            return np.zeros(0, np.int64), np.zeros((0, len(self.legs)), bool)
        starts = self.state_ns[:, None] + self.offsets_ns
        until = np.append(self.arrival_ns[1:], np.iinfo(np.int64).max)
        index = np.arange(self.offsets_ns.shape[1])[None, :]
        inside = ((starts > self.arrival_ns[:, None]) & (starts < until[:, None])
                  & (index >= 1) & (index < self.n_states[:, None]))
        times = np.unique(np.concatenate([self.arrival_ns, starts[inside]]))
        flags, _ = self.contact_at(times)
        return times, flags


def to_ns(t_s: np.ndarray) -> np.ndarray:
    """Float seconds from the log start (whole-ns stamps) back to exact integer ns."""
    return np.round(np.asarray(t_s, dtype=float) * 1e9).astype(np.int64)

"""The reaction offline: Quad-SDK's underbrush swing state machine, as a function of its inputs.

DOMAIN.md §4, as the source runs it (`underbrush_inverse_dynamics`, at the driver's 500 Hz): on
each control tick, with τ̂ the latest observer message at or before the tick (250 Hz, so held
for two ticks) and the swing/stance decision, the planned lift-off t_LO and the next planned
touchdown t_TD read from the latest local plan (mboreplay.plan), each swing leg runs
    rule 1 (leave) else rule 2 (enter); then rule 3 (forced extension, "stuck"); then rule 4
    (carry-over: a stuck leg retracts again for the first t_up of the next swing).
t_LO is updated only on a tick whose plan interval has the leg in stance and the next state in
swing (t_LO = that state's stamp); t_TD, for a leg in swing, is the stamp of the first later
state in contact; both hold otherwise. No command is produced on a tick whose plan is older
than 0.1 s. A stance leg keeps its mode. Times are integer ns, as in mboreplay.plan.

This shares nothing with the bench's controller (mboreplay.sim): the bench plays the robot, and
`check` compares the two.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields
from typing import Any

import numpy as np

from mboreplay.plan import PlanMessages

#: Rules, as bits of a Reaction's per-tick trace (rules 2 and 3 can both fire on one tick).
NO_RULE, LEAVE, ENTER, FORCED, CARRY_OVER = 0, 1, 2, 4, 8
PLAN_STALE_NS = 100_000_000  # no commands from a plan older than 0.1 s


@dataclass(frozen=True)
class ReactionParams:
    """The underbrush controller's parameters (DOMAIN.md §4): Nm, s, rad/s."""

    retract_vel: float = 15.0
    tau_push: float = 2.0
    tau_contact_start: float = 2.0
    tau_contact_end: float = 2.0
    min_switch: float = 0.1
    t_down: float = 0.135
    t_up: float = 0.04

    def to_dict(self) -> dict[str, float]:
        """Plain data for JSON, with the config's key names."""
        return asdict(self)

    @classmethod
    def from_config(cls, section: Mapping[str, Any],
                    overrides: Mapping[str, float | None] | None = None) -> ReactionParams:
        """The parameters a `[reaction]` section sets, with any non-None `overrides` (flags)."""
        flags = {k: v for k, v in (overrides or {}).items() if v is not None}
        return cls(**{f.name: float(flags.get(f.name, section[f.name])) for f in fields(cls)})


@dataclass
class LegReaction:
    """One leg's offline decisions on the control ticks."""

    retracting: np.ndarray  # (T,) bool: the command at this tick is a retraction
    swing: np.ndarray  # (T,) bool: the plan has the leg in swing
    rule: np.ndarray  # (T,) bits of the rules that fired at this tick (NO_RULE: none)
    t_lo_ns: np.ndarray  # (T,) the t_LO the tick used
    t_td_ns: np.ndarray  # (T,) the t_TD the tick used
    stuck: np.ndarray  # (T,) the "stuck" memory after the tick


@dataclass
class Reaction:
    """Per leg, the decisions on the control ticks, with what they were computed from."""

    ticks_ns: np.ndarray  # (T,) ns from the log start
    commanded: np.ndarray  # (T,) bool: a command is produced (the plan is fresh)
    legs: dict[str, LegReaction] = field(default_factory=dict)
    params: ReactionParams = field(default_factory=ReactionParams)

    def intervals(self, leg: str) -> list[tuple[float, float]]:
        """Retraction intervals [start, end) of a leg, in s from the log start."""
        return flag_intervals(self.ticks_ns, self.legs[leg].retracting)

    def to_dict(self) -> dict[str, Any]:
        """Plain data for JSON: parameters and retraction intervals per leg."""
        return {"params": self.params.to_dict(),
                "ticks": len(self.ticks_ns),
                "retractions": {leg: [[round(a, 9), round(b, 9)] for a, b in self.intervals(leg)]
                                for leg in self.legs}}


def flag_intervals(ticks_ns: np.ndarray, flags: np.ndarray) -> list[tuple[float, float]]:
    """[first tick set, first tick clear after it) runs of a per-tick flag, in s."""
    f = np.concatenate([[False], np.asarray(flags, dtype=bool), [False]])
    starts = np.flatnonzero(~f[:-1] & f[1:])
    ends = np.flatnonzero(f[:-1] & ~f[1:])
    t = np.append(ticks_ns, ticks_ns[-1] if len(ticks_ns) else 0) * 1e-9
    return [(float(t[a]), float(t[b])) for a, b in zip(starts, ends, strict=True)]


def _plan_timing(plans: PlanMessages, ticks_ns: np.ndarray, leg: int) -> tuple[
        np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Per tick: has a plan, in swing, a new t_LO (or −1), a new t_TD (or −1), the plan's age."""
    plan, state = plans.state_index(ticks_ns)
    has = plan >= 0
    p = np.maximum(plan, 0)
    n = plans.n_states[p]
    contact = plans.contact[p, :, leg]  # (T, S)
    stamps = plans.state_ns[p, None] + plans.offsets_ns[p]
    rows = np.arange(len(ticks_ns))
    now_c = contact[rows, state]
    nxt = np.minimum(state + 1, contact.shape[1] - 1)
    has_next = state + 1 < n
    new_lo = np.where(has & now_c & has_next & ~contact[rows, nxt], stamps[rows, nxt], -1)
    index = np.arange(contact.shape[1])[None, :]
    later = contact & (index > state[:, None]) & (index < n[:, None])
    first = np.argmax(later, axis=1)
    new_td = np.where(has & ~now_c & later.any(axis=1), stamps[rows, first], -1)
    age = np.where(has, ticks_ns - plans.arrival_ns[p], np.iinfo(np.int64).max)
    return has, has & ~now_c, new_lo, new_td, age


def react(ticks_ns: np.ndarray, plans: PlanMessages, tau_t_ns: np.ndarray,
          hip_knee: dict[str, np.ndarray], params: ReactionParams | None = None) -> Reaction:
    """The offline decisions on the control ticks `ticks_ns` (ns from the log start).

    `tau_t_ns` are the observer's message times and `hip_knee[leg]` its (M, 2) hip and knee
    τ̂ (observer convention: obstacles ahead push positive), for the legs in `plans.legs`.
    """
    prm = params or ReactionParams()
    ticks_ns = np.asarray(ticks_ns, dtype=np.int64)
    latest = np.searchsorted(np.asarray(tau_t_ns, dtype=np.int64), ticks_ns, side="right") - 1
    out = Reaction(ticks_ns, np.zeros(len(ticks_ns), dtype=bool), {}, prm)
    start = int(ticks_ns[0]) if len(ticks_ns) else 0
    min_switch, t_down, t_up = (round(x * 1e9) for x in (prm.min_switch, prm.t_down, prm.t_up))
    for li, leg in enumerate(plans.legs):
        if leg not in hip_knee:
            continue
        has, swing, new_lo, new_td, age = _plan_timing(plans, ticks_ns, li)
        fresh = has & (age <= PLAN_STALE_NS)
        out.commanded |= fresh
        tau = np.asarray(hip_knee[leg], dtype=float)
        hip = np.where(latest >= 0, tau[np.maximum(latest, 0), 0], 0.0)
        knee = np.where(latest >= 0, tau[np.maximum(latest, 0), 1], 0.0)
        n = len(ticks_ns)
        res = LegReaction(retracting=np.zeros(n, dtype=bool), swing=swing.copy(),
                          rule=np.zeros(n, dtype=np.int8), t_lo_ns=np.zeros(n, dtype=np.int64),
                          t_td_ns=np.zeros(n, dtype=np.int64), stuck=np.zeros(n, dtype=bool))
        # the machine runs tick by tick; Python scalars (lists) keep the loop cheap
        retracting, stuck = False, False
        t_switch = t_lo = t_td = start
        start_v, end_v = prm.tau_contact_start, prm.tau_contact_end
        ticks_l, lo_l, td_l = ticks_ns.tolist(), new_lo.tolist(), new_td.tolist()
        hip_l, knee_l = hip.tolist(), knee.tolist()
        swing_l, fresh_l = swing.tolist(), fresh.tolist()
        rules = [NO_RULE] * n
        retract_l = [False] * n
        stuck_l = [False] * n
        t_lo_l = [start] * n
        t_td_l = [start] * n
        for k in range(n):
            if fresh_l[k]:
                now = ticks_l[k]
                if lo_l[k] >= 0:
                    t_lo = lo_l[k]
                if td_l[k] >= 0:
                    t_td = td_l[k]
                if swing_l[k]:
                    rule = NO_RULE
                    if retracting:
                        if (now - t_switch > min_switch and knee_l[k] < end_v
                                and t_td - now >= t_down):
                            retracting, t_switch, stuck, rule = False, now, False, LEAVE
                    elif now - t_switch > min_switch and (
                            knee_l[k] > start_v or (hip_l[k] > start_v and now - t_lo > t_up)):
                        retracting, t_switch, rule = True, now, ENTER
                    if retracting and t_td - now < t_down:
                        retracting, stuck, rule = False, True, rule | FORCED
                    if stuck and now - t_lo < t_up:
                        retracting, t_switch, rule = True, t_lo, rule | CARRY_OVER
                    rules[k] = rule
                    retract_l[k] = retracting
            stuck_l[k] = stuck
            t_lo_l[k], t_td_l[k] = t_lo, t_td
        res.rule[:] = rules
        res.retracting[:] = retract_l
        res.stuck[:] = stuck_l
        res.t_lo_ns[:] = t_lo_l
        res.t_td_ns[:] = t_td_l
        out.legs[leg] = res
    return out

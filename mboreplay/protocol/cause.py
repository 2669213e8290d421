"""Why a protocol run failed, from its log: what held the robot, and what its reaction did.

A run fails when an obstacle is not cleared (the robot stopped, or dragged the cord along). The
cause is read from the log alone, with `check`'s machinery:
- the legs the truth has on an obstacle over the last `WINDOW_S` before the stop (or the log's
  end), each contact given to the nearest obstacle;
- for each such leg and each of its swings with that contact: the robot's logged τ̂ (hip and
  knee, observer convention) against the trigger τ_contact_start, the truth's obstacle torque
  there, the retractions the robot logged, and the rules the offline reaction (on the logged
  estimates, which reproduces the logged decisions) fired: so "τ̂ stayed below the trigger",
  "retracted, then left while still held (rule 1)" or "forced down before touchdown (rule 3)";
  contact in planned stance, where no reaction runs, is counted too;
- the logged retractions no truth contact explains (`check`'s `explained`), with the trigger
  tick's drivers, which show the false retraction loops.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from mboreplay.check import _runs, explain, logged_estimates
from mboreplay.decisions import retracting
from mboreplay.plan import PlanMessages, to_ns
from mboreplay.reaction import CARRY_OVER, ENTER, FORCED, LEAVE, ReactionParams, react

if TYPE_CHECKING:
    from mboreplay.check import Estimates
    from mboreplay.log import JointLog

#: The version of this analysis: a record with another has its cause worked out again from its
#: log on resume (no new simulation).
CAUSE_VERSION = 4
#: Seconds before the stop (or the end) in which a leg on an obstacle counts as holding it:
#: about four gait periods (0.54 s), so that every leg has swung at least once.
WINDOW_S = 2.0
#: The strategies that react to the estimator; the others never retract on contact.
REACTING = ("underbrush",)
#: Contacts of a leg less than this apart (s) are one episode on the same obstacle: about a
#: gait period (0.54 s), so a leg that touches it on every swing is on it throughout.
EPISODE_GAP_S = 0.6
#: Obstructed samples must have a truth obstacle torque above this (Nm) on hip or knee to count
#: as a push the estimator could see (below it the sensors' noise dominates τ̂).
TRUTH_FLOOR_NM = 0.5


def failure_cause(log: JointLog, summary: dict[str, Any],
                  params: ReactionParams | None = None) -> dict[str, Any]:
    """The cause of a failed run: a sentence (`why`) and what it is read from."""
    from mboreplay.observer import QUAD_SDK_SIGNS
    from mboreplay.quadsdk import legs_of
    from mboreplay.robot import model_for_log

    prm = params or ReactionParams()
    robot = model_for_log(None, log)
    legs = {leg: tuple(j) for leg, j in robot.legs.items()} or {
        k: tuple(v) for k, v in legs_of(log.joints).items()}
    end_s = float(log.t[-1])
    stop_s = summary.get("stuck_at_s")
    until = float(stop_s) if stop_s is not None else end_s
    obstacles = [ob for ob in (log.meta.truth_params or {}).get("obstacles", [])
                 if isinstance(ob, dict) and "x" in ob]
    truth = log.stream("truth_contact")
    tau_truth = log.stream("truth_tau_ext")
    cmd, plan = log.stream("command"), log.stream("local_plan")
    est = logged_estimates(log, legs)
    ticks = to_ns(cmd.t) if cmd is not None else np.zeros(0, dtype=np.int64)
    rx = (react(ticks, PlanMessages.from_stream(plan), est.t_ns, est.hip_knee, prm)
          if cmd is not None and plan is not None and len(plan) else None)
    logged = (retracting(log, legs) or {}) if cmd is not None else {}
    signs = np.array(QUAD_SDK_SIGNS)
    held: list[dict[str, Any]] = []
    if truth is not None and len(truth) and rx is not None:
        contact = np.asarray(truth.fields["contact"], dtype=bool)
        t_truth = np.asarray(truth.t)
        tt = None if tau_truth is None else np.asarray(tau_truth.fields["tau"], dtype=float)
        cols = {} if tau_truth is None else {n: i for i, n in enumerate(tau_truth.columns)}
        near = (t_truth >= until - WINDOW_S) & (t_truth <= until)
        for leg, joints in legs.items():
            if leg not in truth.columns:
                continue
            on = contact[:, truth.columns.index(leg)]
            hits = np.flatnonzero(near & on)
            if not len(hits):
                continue
            rows = [cols[j] for j in joints[1:3]] if all(j in cols for j in joints[1:3]) else None
            held.append(_leg_story(leg, hits, t_truth, on, tt, rows, signs, rx, logged, ticks,
                                   est, prm, until, summary["controller"]))
    explained = (explain(log, rx, logged, ticks, est)
                 if rx is not None and truth is not None and logged else None)
    unexplained = [] if explained is None else [
        {"leg": u.leg, "t_s": u.t_s, "rule": u.rule, "trigger": u.trigger}
        for u in explained.unexplained_retractions]
    not_cleared = [(s, float(ob["x"])) for s, ob in zip(summary["obstacle_status"], obstacles,
                                                        strict=False) if s != "cleared"]
    return {
        "why": _sentence(summary, held, unexplained, not_cleared, stop_s),
        "until_s": round(until, 3),
        "obstacles_not_cleared": [{"x_m": x, "status": s} for s, x in not_cleared],
        "held_by": held,
        "retractions_logged": sum(len(_runs(f)) for f in logged.values()),
        "retractions_explained": None if explained is None else explained.explained,
        "retractions_unexplained": None if explained is None else explained.unexplained,
        "unexplained_retractions": unexplained,
    }


def _leg_story(leg: str, hits: np.ndarray, t_truth: np.ndarray, on: np.ndarray,
               tt: np.ndarray | None, rows: list[int] | None, signs: np.ndarray, rx: Any,
               logged: dict[str, np.ndarray], ticks: np.ndarray, est: Any,
               prm: ReactionParams, until: float, controller: str) -> dict[str, Any]:
    """One leg on an obstacle before the stop: its swings in contact and what happened in each.

    `contact_from_s` is the start of the episode of contacts that reaches the window (contacts
    less than EPISODE_GAP_S apart), not only the window's first.
    """
    times = t_truth[on]
    k = int(np.searchsorted(times, t_truth[hits[0]]))
    while k > 0 and times[k] - times[k - 1] < EPISODE_GAP_S:
        k -= 1
    first_s = float(times[k])
    mine = rx.legs[leg]
    theirs = logged.get(leg, np.zeros(len(ticks), dtype=bool))
    t_ticks = ticks * 1e-9
    swings = []
    for a, b in _runs(mine.swing):
        t0, t1 = float(t_ticks[a]), float(t_ticks[b - 1])
        if t1 < until - WINDOW_S or t0 > until:
            continue
        lo, hi = np.searchsorted(t_truth, [t0, t1 + 1e-9])
        touching = on[lo:hi]
        if not touching.any():
            continue
        idx = lo + np.flatnonzero(touching)
        truth_peak = (None if tt is None or rows is None else
                      (tt[np.ix_(idx, rows)] * signs[1:3]).max(axis=0))
        e0, e1 = np.searchsorted(est.t_ns, to_ns(t_truth[[idx[0], idx[-1]]]) + np.array([0, 1]))
        tau = est.hip_knee[leg][e0:max(e1, e0 + 1)]
        hat_peak = tau.max(axis=0) if len(tau) else np.array([np.nan, np.nan])
        rules = int(np.bitwise_or.reduce(mine.rule[a:b])) if b > a else 0
        n_retract = len(_runs(theirs[a:b]))
        swings.append({
            "t_liftoff_s": round(t0, 3), "t_touchdown_s": round(t1, 3),
            "contact_from_s": round(float(t_truth[idx[0]]), 3),
            "tau_hat_peak_nm": {"hip": _r(hat_peak[0]), "knee": _r(hat_peak[1])},
            "truth_peak_nm": (None if truth_peak is None else
                              {"hip": _r(truth_peak[0]), "knee": _r(truth_peak[1])}),
            "retractions_logged": n_retract,
            "rules": [n for bit, n in ((ENTER, "2 enter"), (LEAVE, "1 leave"),
                                       (FORCED, "3 forced extension"),
                                       (CARRY_OVER, "4 carry-over")) if rules & bit],
            "what": _what(controller, hat_peak, truth_peak, n_retract, rules, prm),
        })
    in_stance = bool(np.any(on[hits] & ~_in_swing(mine.swing, t_ticks, t_truth[hits])))
    return {"leg": leg, "contact_from_s": round(first_s, 3), "swings": swings,
            "contact_in_stance": in_stance}


def _in_swing(swing: np.ndarray, t_ticks: np.ndarray, t: np.ndarray) -> np.ndarray:
    k = np.clip(np.searchsorted(t_ticks, t, side="right") - 1, 0, max(len(swing) - 1, 0))
    return swing[k] if len(swing) else np.zeros(len(t), dtype=bool)


def _r(x: float) -> float | None:
    return None if not np.isfinite(x) else round(float(x), 3)


def _what(controller: str, hat: np.ndarray, truth: np.ndarray | None, n_retract: int,
          rules: int, prm: ReactionParams) -> str:
    """What the reaction did in one swing with the obstacle on the leg."""
    if controller not in REACTING:
        return f"{controller} has no reaction: the leg swings into the obstacle"
    seen = f"τ̂ peak hip {hat[0]:.2f}, knee {hat[1]:.2f} Nm"
    if truth is not None:
        seen += f" (truth {truth[0]:.2f}, {truth[1]:.2f} Nm)"
    if not n_retract and rules & ENTER and rules & FORCED:
        return (f"detected too late: τ̂ passed τ_start within t_down {prm.t_down:g} s of "
                f"touchdown, so rule 3 forced the leg down at once (no retraction commanded; "
                f"the leg is remembered as stuck); {seen}")
    if not n_retract:
        if truth is not None and max(truth) < TRUTH_FLOOR_NM:
            return f"a graze the estimator cannot see: {seen}; no retraction"
        below = max(hat[0], hat[1]) <= prm.tau_contact_start
        return (f"τ̂ stayed below τ_start {prm.tau_contact_start:g} Nm: {seen}; no retraction"
                if below else
                f"τ̂ passed τ_start but no retraction (hip before t_up, or within min_switch"
                f" of the last switch): {seen}")
    ends = []
    if rules & FORCED:
        ends.append("forced down before touchdown (rule 3)")
    if rules & LEAVE:
        ends.append(f"left when knee τ̂ fell below τ_end {prm.tau_contact_end:g} Nm (rule 1)")
    return f"retracted {n_retract}×, " + (" and ".join(ends) or "still retracting") + f"; {seen}"


def _sentence(summary: dict[str, Any], held: list[dict[str, Any]],
              unexplained: list[dict[str, Any]], not_cleared: list[tuple[str, float]],
              stop_s: float | None) -> str:
    """One sentence naming the obstacle, the legs on it and what their reaction did."""
    parts = [summary.get("why") or "failed"]
    reached = [(s, x) for s, x in not_cleared if s != "not reached"]
    where = f" (the obstacle at {reached[0][1]:.2f} m: {reached[0][0]})" if reached else ""
    for h in held:
        last = h["swings"][-1] if h["swings"] else None
        if last is None:
            parts.append(f"{h['leg']} on the obstacle from {h['contact_from_s']:g} s only in "
                         f"stance{where}")
        else:
            parts.append(f"{h['leg']} on it from {h['contact_from_s']:g} s{where}, its last "
                         f"swing in contact ({last['t_liftoff_s']:g} s): {last['what']}")
    if unexplained:
        first = unexplained[0]
        parts.append(f"{len(unexplained)} retractions without a truth contact (first {first['leg']}"
                     f" at {first['t_s']:.3f} s, {first['rule']})")
    if not held and not_cleared and stop_s is None:
        parts.append("no leg on an obstacle in the last "
                     f"{WINDOW_S:g} s")
    return "; ".join(parts)


def swing_detection(log: JointLog, estimates: Estimates | None = None,
                    params: ReactionParams | None = None) -> dict[str, Any]:
    """How early τ̂ finds the obstacles, over every obstructed swing of a log.

    An obstructed swing is a planned swing with truth contact on its leg. It is `detected`
    when τ̂ (hip or knee, `estimates`: the logged ones by default) passes τ_contact_start at or
    after the contact's onset, and `in_time` when that first happens more than t_down before
    the planned touchdown: later, rule 3 forces the leg down at once, so the reaction cannot
    retract it however large τ̂ is. Seconds are from lift-off (medians over the swings).
    """
    from mboreplay.quadsdk import legs_of

    prm = params or ReactionParams()
    legs = {k: tuple(v) for k, v in legs_of(log.joints).items()}
    est = estimates or logged_estimates(log, legs)
    truth, plan = log.stream("truth_contact"), log.stream("local_plan")
    cmd = log.stream("command")
    out: dict[str, Any] = {"estimates": est.source, "obstructed": 0, "detected": 0,
                           "in_time": 0, "onset_s": None, "first_over_s": None}
    if truth is None or plan is None or cmd is None or not len(plan):
        return out
    ticks = to_ns(cmd.t)
    rx = react(ticks, PlanMessages.from_stream(plan), est.t_ns, est.hip_knee, prm)
    contact = np.asarray(truth.fields["contact"], dtype=bool)
    t_truth = np.asarray(truth.t)
    t_est = est.t_ns * 1e-9
    onsets, firsts = [], []
    for leg in legs:
        if leg not in truth.columns or leg not in rx.legs:
            continue
        on = contact[:, truth.columns.index(leg)]
        for a, b in _runs(rx.legs[leg].swing):
            t0, t_td = float(ticks[a]) * 1e-9, float(rx.legs[leg].t_td_ns[b - 1]) * 1e-9
            lo, hi = np.searchsorted(t_truth, [t0, float(ticks[b - 1]) * 1e-9 + 1e-9])
            hits = np.flatnonzero(on[lo:hi])
            if not len(hits):
                continue
            out["obstructed"] += 1
            onset = float(t_truth[lo + hits[0]])
            onsets.append(onset - t0)
            k = (t_est >= onset) & (t_est <= float(ticks[b - 1]) * 1e-9)
            over = np.flatnonzero((est.hip_knee[leg][k] > prm.tau_contact_start).any(axis=1))
            if len(over):
                first = float(t_est[k][over[0]])
                out["detected"] += 1
                firsts.append(first - t0)
                out["in_time"] += int(first < t_td - prm.t_down)
    out["onset_s"] = round(float(np.median(onsets)), 3) if onsets else None
    out["first_over_s"] = round(float(np.median(firsts)), 3) if firsts else None
    return out

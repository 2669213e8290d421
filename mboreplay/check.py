"""The reaction checked offline against the decisions the robot's controller logged.

Per leg and planned swing (the control ticks the plan has in swing), the offline retraction
(mboreplay.reaction, from the logged or a replayed estimate) is compared with the retraction
read back from `control/joint_command` (mboreplay.decisions): both, neither, offline only or
logged only, and for swings where both retract, the entry and exit time differences. A swing
agrees when neither retracts, or when both retract the same number of times with every entry
and exit within the tolerance. Every mismatch names the first tick where the two differ, the
state machine's inputs there and which rule fired offline.

With the simulator's truth, every logged retraction is *explained* (a truth obstacle contact
on that leg in that swing, or the carry-over of a swing that had one) or *unexplained*; for an
unexplained one, `drivers` gives what held τ̂ above the threshold at its trigger tick.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from mboreplay.decisions import retracting
from mboreplay.errors import ReplayError
from mboreplay.plan import PlanMessages, to_ns
from mboreplay.reaction import (
    CARRY_OVER,
    ENTER,
    FORCED,
    LEAVE,
    Reaction,
    ReactionParams,
    flag_intervals,
    react,
)
from mboreplay.results import Provenance, SavedResult

if TYPE_CHECKING:
    from collections.abc import Mapping, Sequence

    from mboreplay.log import JointLog
    from mboreplay.observer import Estimate

RULE_NAMES = {LEAVE: "1 leave", ENTER: "2 enter", FORCED: "3 forced extension",
              CARRY_OVER: "4 carry-over"}


def rule_names(bits: int) -> str:
    """The rules of one tick's trace, e.g. "2 enter + 3 forced extension" (or "none")."""
    return " + ".join(n for b, n in RULE_NAMES.items() if bits & b) or "none"


@dataclass
class Estimates:
    """Hip and knee τ̂ per leg (observer convention) at the observer's message times."""

    t_ns: np.ndarray
    hip_knee: dict[str, np.ndarray]  # leg → (M, 2)
    source: str  # "logged" or a replay's description


def logged_estimates(log: JointLog, legs: Mapping[str, Sequence[str]]) -> Estimates:
    """The robot's own estimates (body_force/joint_torques), as its controller read them."""
    obs = log.stream("observer_logged")
    if obs is None or len(obs) == 0:
        raise ReplayError(f"{log.meta.path or 'the log'}: no logged estimates "
                          "(body_force/joint_torques); use --estimates replayed")
    tau = np.asarray(obs.fields["tau"], dtype=float)
    cols = {leg: [obs.columns.index(j) for j in joints[1:3]] for leg, joints in legs.items()}
    return Estimates(to_ns(obs.t), {leg: tau[:, c] for leg, c in cols.items()}, "logged")


def replayed_estimates(log: JointLog, legs: Mapping[str, Sequence[str]], *,
                       preset: str = "quad-sdk", viscous: bool = True,
                       **options: Any) -> Estimates:
    """τ̂ of the robot's own policy replayed on the log (mboreplay.replay).

    The policy is `swing` (the source's rule), or `match` on a bench log whose robot ran that
    estimator variant (mboreplay.logged_estimator). `viscous=False` drops the viscous friction
    term of the quad-sdk preset (a what-if); `options` go to replay (model, params, gain,
    torque_factor, ...).
    """
    from mboreplay.logged_estimator import logged_estimator
    from mboreplay.replay import replay

    variant = logged_estimator(log, legs) if preset == "quad-sdk" else None
    policy = variant.policy if variant is not None else "swing"
    res = replay(log, preset=preset, policies=[policy], friction_viscous=viscous, **options)
    label = f"replayed ({preset}{'' if viscous else ', no viscous friction term'})"
    return estimates_of(res.estimate, legs, label, policy)


def estimates_of(est: Estimate, legs: Mapping[str, Sequence[str]], label: str,
                 policy: str = "swing") -> Estimates:
    """A replay's τ̂ of `policy` (the robot's own: `swing`) as the reaction reads it."""
    tau = est.tau_ext[policy]
    cols = {leg: [est.joints.index(j) for j in joints[1:3]] for leg, joints in legs.items()}
    keep = est.valid
    return Estimates(to_ns(est.t[keep]), {leg: tau[keep][:, c] for leg, c in cols.items()}, label)


def _runs(flags: np.ndarray) -> list[tuple[int, int]]:
    f = np.concatenate([[False], flags, [False]])
    return list(zip(np.flatnonzero(~f[:-1] & f[1:]).tolist(),
                    np.flatnonzero(f[:-1] & ~f[1:]).tolist(), strict=True))


def _stats(values: list[float]) -> dict[str, float | None]:
    if not values:
        return {"median": None, "p95": None, "max": None}
    a = np.abs(np.asarray(values))
    return {"median": round(float(np.median(a)), 6), "p95": round(float(np.percentile(a, 95)), 6),
            "max": round(float(a.max()), 6)}


@dataclass
class Why:
    """Where a mismatching swing first differs: the tick, and the machine's inputs there.

    Times in s, τ̂ in Nm.
    """

    tick_s: float
    offline_retracting: bool
    logged_retracting: bool
    offline_rule: str
    hip_nm: float
    knee_nm: float
    since_liftoff_s: float
    to_touchdown_s: float
    conditions: dict[str, bool]
    offset_ms: float | None
    within_tolerance_ms: float


@dataclass
class SwingCheck:
    """One planned swing of one leg: offline and logged retractions, and whether they agree."""

    leg: str
    swing: int
    t_liftoff: float
    t_touchdown: float
    offline: int  # retractions offline
    logged: int  # retractions logged
    kind: str  # both, neither, offline only, logged only
    agree: bool
    why: Why | None = None  # set when they do not agree

    def to_dict(self) -> dict[str, Any]:
        """Plain data for JSON (`why` only on a mismatch)."""
        d = asdict(self)
        if self.why is None:
            d.pop("why")
        return d


@dataclass
class Unexplained:
    """A retraction with no truth obstacle contact behind it, and what held τ̂ up."""

    leg: str
    swing: int
    t_s: float
    rule: str
    trigger: dict[str, Any] | None  # `drivers` at its trigger tick (None: no trigger found)


@dataclass
class Explained:
    """Retractions explained by a truth contact (or its carry-over), and the others."""

    explained: int = 0
    unexplained: int = 0
    unexplained_retractions: list[Unexplained] = field(default_factory=list)


@dataclass
class CheckResult(SavedResult):
    """The offline reaction against the logged decisions on one log (see the module docstring).

    `to_dict` is the JSON record of `mboreplay check`; `save`/`load` write and read the result
    (mboreplay.results).
    """

    KIND = "check"

    estimates: str
    params: ReactionParams
    tolerance_ms: float
    swings: list[SwingCheck]
    entry_dt_ms: list[float]  # offline − logged entry time per retraction both made, ms
    exit_dt_ms: list[float]
    retractions: dict[str, list[tuple[float, float]]]  # leg → offline [start, end) s
    logged_retractions: dict[str, list[tuple[float, float]]]
    explained: Explained | None  # the logged retractions (with truth only)
    explained_offline: Explained | None  # the offline ones
    path: str | None = None
    provenance: Provenance | None = None

    @property
    def agree(self) -> int:
        """The number of swings that agree."""
        return sum(s.agree for s in self.swings)

    @property
    def agreement(self) -> float | None:
        """The fraction of swings that agree (None without swings)."""
        return round(self.agree / len(self.swings), 6) if self.swings else None

    @property
    def mismatches(self) -> list[SwingCheck]:
        """The swings that do not agree."""
        return [s for s in self.swings if not s.agree]

    def to_dict(self) -> dict[str, Any]:
        """The stable JSON record of `mboreplay check`."""
        kinds = {k: sum(s.kind == k for s in self.swings)
                 for k in ("both", "neither", "offline only", "logged only")}
        return {
            "estimates": self.estimates,
            "params": self.params.to_dict(),
            "tolerance_ms": self.tolerance_ms,
            "swings": len(self.swings),
            "agree": self.agree,
            "agreement": self.agreement,
            "kinds": kinds,
            "offline_only": kinds["offline only"],
            "logged_only": kinds["logged only"],
            "entry_dt_ms": _stats(self.entry_dt_ms),
            "exit_dt_ms": _stats(self.exit_dt_ms),
            "mismatches": [s.to_dict() for s in self.mismatches],
            "retractions": {leg: [list(iv) for iv in ivs] for leg, ivs in self.retractions.items()},
            "logged_retractions": {leg: [list(iv) for iv in ivs]
                                   for leg, ivs in self.logged_retractions.items()},
            # the logged retractions, classified with the offline trace (exact where they
            # agree), and the offline ones (what a what-if such as --no-viscous would have done)
            "explained": None if self.explained is None else asdict(self.explained),
            "explained_offline": (None if self.explained_offline is None
                                  else asdict(self.explained_offline)),
        }


def check(log: JointLog, legs: Mapping[str, Sequence[str]], estimates: Estimates,
          params: ReactionParams | None = None, tolerance_ms: float = 2.0) -> dict[str, Any]:
    """`check_result(...)`'s JSON record (`CheckResult.to_dict`)."""
    return check_result(log, legs, estimates, params, tolerance_ms).to_dict()


def check_result(log: JointLog, legs: Mapping[str, Sequence[str]], estimates: Estimates,
                 params: ReactionParams | None = None,
                 tolerance_ms: float = 2.0) -> CheckResult:
    """The offline reaction against the logged decisions, per swing (see the module docstring).

    `legs` maps each leg to its (abad, hip, knee) joint names.
    """
    path = log.meta.path or "the log"
    plan_stream, cmd = log.stream("local_plan"), log.stream("command")
    if plan_stream is None or len(plan_stream) == 0:
        raise ReplayError(f"{path}: no local_plan: the reaction's timing comes from the plan")
    if cmd is None or len(cmd) == 0:
        raise ReplayError(f"{path}: no control/joint_command: nothing logged to check against")
    logged = retracting(log, legs) or {}
    ticks = to_ns(cmd.t)
    rx = react(ticks, PlanMessages.from_stream(plan_stream), estimates.t_ns,
               estimates.hip_knee, params)
    tol_ns = tolerance_ms * 1e6
    swings: list[SwingCheck] = []
    entry_dt: list[float] = []
    exit_dt: list[float] = []
    for leg, mine in rx.legs.items():
        if leg not in logged:
            continue
        theirs = logged[leg]
        for index, (a, b) in enumerate(_runs(mine.swing)):
            ours, logs = _runs(mine.retracting[a:b]), _runs(theirs[a:b])
            rec = SwingCheck(
                leg, index, round(float(ticks[a]) * 1e-9, 9), round(float(ticks[b - 1]) * 1e-9, 9),
                len(ours), len(logs),
                ("both" if ours and logs else "offline only" if ours
                 else "logged only" if logs else "neither"), False)
            agree = len(ours) == len(logs)
            if ours and logs and agree:
                d_in = [(ticks[a + o[0]] - ticks[a + g[0]]) * 1e-6 for o, g in zip(ours, logs,
                                                                                   strict=True)]
                d_out = [(ticks[a + o[1] - 1] - ticks[a + g[1] - 1]) * 1e-6
                         for o, g in zip(ours, logs, strict=True)]
                entry_dt += d_in
                exit_dt += d_out
                agree = all(abs(x) <= tolerance_ms for x in d_in + d_out)
            rec.agree = bool(agree)
            if not agree:
                rec.why = _why(rx, leg, estimates, ticks, a, b, theirs, tol_ns)
            swings.append(rec)
    has_truth = bool(log.stream("truth_contact"))
    return CheckResult(
        estimates=estimates.source, params=rx.params, tolerance_ms=tolerance_ms, swings=swings,
        entry_dt_ms=[float(x) for x in entry_dt], exit_dt_ms=[float(x) for x in exit_dt],
        retractions={leg: [(round(x, 9), round(y, 9)) for x, y in rx.intervals(leg)]
                     for leg in rx.legs},
        logged_retractions={leg: [(round(x, 9), round(y, 9))
                                  for x, y in flag_intervals(ticks, logged[leg])]
                            for leg in logged},
        explained=explain(log, rx, logged, ticks, estimates) if has_truth else None,
        explained_offline=(explain(log, rx, {k: v.retracting for k, v in rx.legs.items()},
                                   ticks, estimates) if has_truth else None),
        path=log.meta.path,
    )


def _why(rx: Reaction, leg: str, est: Estimates, ticks: np.ndarray, a: int, b: int,
         theirs: np.ndarray, tol_ns: float) -> Why:
    """The first tick of swing [a, b) where offline and logged differ, and the machine there."""
    mine = rx.legs[leg]
    diff = np.flatnonzero(mine.retracting[a:b] != theirs[a:b])
    k = a + int(diff[0]) if len(diff) else a
    latest = int(np.searchsorted(est.t_ns, ticks[k], side="right")) - 1
    hip, knee = (est.hip_knee[leg][latest] if latest >= 0 else (np.nan, np.nan))
    prm = rx.params
    now = int(ticks[k])
    return Why(
        tick_s=round(now * 1e-9, 9),
        offline_retracting=bool(mine.retracting[k]),
        logged_retracting=bool(theirs[k]),
        offline_rule=rule_names(int(mine.rule[k])),
        hip_nm=round(float(hip), 6), knee_nm=round(float(knee), 6),
        since_liftoff_s=round((now - int(mine.t_lo_ns[k])) * 1e-9, 6),
        to_touchdown_s=round((int(mine.t_td_ns[k]) - now) * 1e-9, 6),
        conditions={
            "knee_above_start": bool(knee > prm.tau_contact_start),
            "hip_above_start": bool(hip > prm.tau_contact_start),
            "knee_below_end": bool(knee < prm.tau_contact_end),
            "past_t_up": bool(now - int(mine.t_lo_ns[k]) > prm.t_up * 1e9),
            "before_t_down": bool(int(mine.t_td_ns[k]) - now >= prm.t_down * 1e9),
        },
        offset_ms=None if len(diff) == 0 else round(float(ticks[k] - ticks[a]) * 1e-6, 3),
        within_tolerance_ms=tol_ns * 1e-6,
    )


def explain(log: JointLog, rx: Reaction, logged: Mapping[str, np.ndarray],
            ticks: np.ndarray, est: Estimates) -> Explained:
    """Each logged retraction, explained by a truth obstacle contact or not.

    A retraction that a leg enters in a swing (rule 2) is explained by a truth contact on that
    leg in that swing. A carry-over (rule 4, at swing start) inherits the cause of the previous
    swing's forced extension: the retraction entered there (explained by a contact in that
    swing up to the forced tick), or, when that was itself a carry-over, its cause in turn.
    The offline machine's trace gives the rules; it reproduces the logged decisions on the
    logs `check` agrees on.
    """
    truth = log.stream("truth_contact")
    if truth is None:
        raise ReplayError("explain needs the truth_contact stream")
    contact = np.asarray(truth.fields["contact"], dtype=bool)
    t_truth = to_ns(truth.t)
    joint_ns = to_ns(log.t)  # once: the triggers look up their joint samples in it
    out = Explained()
    for leg, flags in logged.items():
        if leg not in rx.legs or leg not in truth.columns:
            continue
        col = contact[:, truth.columns.index(leg)]
        mine = rx.legs[leg]

        def touched(a: int, b: int, col: np.ndarray = col) -> bool:
            lo, hi = np.searchsorted(t_truth, [ticks[a], ticks[b - 1] + 1])
            return bool(col[lo:hi].any())

        swings = _runs(mine.swing)
        cause: list[bool] = []  # per swing: was the forced extension that ended it explained
        trigger: list[int | None] = []  # per swing: the entering tick behind that extension
        for si, (a, b) in enumerate(swings):
            rules = mine.rule[a:b]
            forced = np.flatnonzero(rules & FORCED)
            entered = (np.flatnonzero(rules[: int(forced[-1]) + 1] & ENTER) if len(forced)
                       else np.zeros(0, dtype=np.int64))
            if len(forced) and len(entered):
                cause.append(touched(a, a + int(forced[-1]) + 1))
                trigger.append(a + int(entered[-1]))
            elif len(forced) and si:
                cause.append(cause[si - 1])
                trigger.append(trigger[si - 1])
            else:
                cause.append(False)
                trigger.append(None)
            for r0, _r1 in _runs(flags[a:b]):
                carry = bool(int(rules[r0]) & CARRY_OVER)
                ok = (bool(si) and cause[si - 1]) if carry else touched(a, b)
                if ok:
                    out.explained += 1
                    continue
                out.unexplained += 1
                k = (trigger[si - 1] if si else None) if carry else a + r0
                out.unexplained_retractions.append(Unexplained(
                    leg, si, round(float(ticks[a + r0]) * 1e-9, 9), rule_names(int(rules[r0])),
                    None if k is None else drivers(log, joint_ns, leg, rx, ticks, int(k), est)))
    return out


def drivers(log: JointLog, joint_ns: np.ndarray, leg: str, rx: Reaction, ticks: np.ndarray,
            k: int, est: Estimates) -> dict[str, Any]:
    """What held τ̂ up at the trigger tick `k`, from the log.

    The robot's friction compensation's share of τ̂ there (its Coulomb and viscous parts,
    DOMAIN §3a) and the time since lift-off (the re-zero restart at r = K_O·p decays as e^(−K_O·t):
    25 1/s, so it matters for ~0.1 s after the 30 ms window).
    """
    from mboreplay.observer import QUAD_SDK_FRICTION_F, QUAD_SDK_FRICTION_V, QUAD_SDK_SIGNS
    from mboreplay.quadsdk import legs_of

    joints = legs_of(log.joints).get(leg)
    now = int(ticks[k])
    sample = max(int(np.searchsorted(joint_ns, now, side="right")) - 1, 0)
    mine = rx.legs[leg]
    swing_start = k
    while swing_start > 0 and mine.swing[swing_start - 1]:
        swing_start -= 1
    latest = int(np.searchsorted(est.t_ns, now, side="right")) - 1
    hip, knee = est.hip_knee[leg][latest] if latest >= 0 else (np.nan, np.nan)
    parts: dict[str, Any] = {
        "t_s": round(now * 1e-9, 9), "rule": rule_names(int(mine.rule[k])),
        "since_liftoff_s": round((now - int(ticks[swing_start])) * 1e-9, 6),
        "tau_hat_nm": {"hip": round(float(hip), 6), "knee": round(float(knee), 6)},
    }
    if joints is not None:
        from mboreplay.logged_estimator import logged_estimator

        # the friction the robot compensated: its variant's where the log records one
        variant = logged_estimator(log, legs_of(log.joints))
        for name, j in (("hip", 1), ("knee", 2)):
            col = log.joint_index(joints[j])
            qd = QUAD_SDK_SIGNS[j] * float(log.qd[sample, col])
            f_c, f_v = QUAD_SDK_FRICTION_F[j], QUAD_SDK_FRICTION_V[j]
            if variant is not None and variant.coulomb_nm is not None:
                f_c = float(variant.coulomb_nm[col])
            if variant is not None and variant.viscous_nms is not None:
                f_v = float(variant.viscous_nms[col])
            coulomb = f_c * (1.0 if qd > 0 else -1.0)
            # τ̂ carries minus the compensation added to τ (dp̂/dt = τ + τ_comp − β + r), once
            # the filter has settled (1/K_O = 40 ms)
            parts[name] = {"qd_rad_s": round(qd, 6),
                           "coulomb_share_nm": round(-coulomb, 6),
                           "viscous_share_nm": round(-f_v * qd, 6)}
    return parts

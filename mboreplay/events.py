"""Entanglement events: per leg and swing, whether and how the leg was obstructed.

From an estimate τ̂ (a replayed policy, or the robot's logged one) on each planned swing, after
the reset window: the trigger is the first positive hip or knee crossing of the threshold
(obstacles ahead push positive, DOMAIN §3); the onset is where τ̂ last left the noise floor
before it, the floor being measured on the log's own contact-free swings (the 99th percentile
of |τ̂| per joint there); peak, time above the threshold and whether it fell back below before
touchdown (`cleared`) follow. With the simulator's truth, each swing's obstacle contact is
matched: the onset latency of a detected one, and the truth contacts that produced no event.

The class (Fig. 8) is mboreplay.obstacle_class's: rigid, rope or soft from the torque
recovered from τ̂ (τ̂ + τ̂′/K_O) where it crosses the threshold, or `unclassified` with the
reason when the features do not tell or the class's measured precision is under 0.8; the
confidence is that measured precision.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from mboreplay.observer.config import DEFAULT_GAIN
from mboreplay.obstacle_class import CLASSES, UNCLASSIFIED, classify
from mboreplay.obstacle_class import features as class_features
from mboreplay.results import Provenance, SavedResult
from mboreplay.timegrid import TOL_S

if TYPE_CHECKING:
    from collections.abc import Mapping, Sequence

    from mboreplay.log import JointLog
    from mboreplay.phases import Phases
    from mboreplay.replay import ReplayResult

FLOOR_QUANTILE = 0.99
JOINT_KINDS = ("abad", "hip", "knee")


@dataclass
class Event:
    """One swing of one leg (obstructed or not); times in s from the log start."""

    leg: str
    swing: int
    t_liftoff: float
    t_touchdown: float | None
    obstructed: bool
    t_onset: float | None
    t_trigger: float | None
    joint: str | None  # "hip" or "knee": the one that crossed first
    peak_nm: float
    duration_s: float
    cleared: bool | None
    cls: str | None  # rigid, rope, soft or unclassified (mboreplay.obstacle_class)
    confidence: float | None  # the class's measured precision
    truth_contact: bool | None = None  # the truth had an obstacle contact in this swing
    t_truth_contact: float | None = None
    truth_peak_nm: float | None = None  # the filtered truth's peak (hip/knee, positive)
    latency_s: float | None = None  # trigger − first truth contact
    class_reason: str | None = None  # why the class is unclassified
    class_slope_nm_s: float | None = None  # the recovered torque's rise at its crossing
    class_peak_nm: float | None = None  # τ̂'s peak from that crossing on
    class_speed_rad_s: float | None = None  # the leg's joint speed as it met the obstacle

    def to_dict(self) -> dict[str, Any]:
        """Plain data (JSON and CSV rows); `class` for the class."""
        d = asdict(self)
        d["class"] = d.pop("cls")
        return d


@dataclass
class Events:
    """The events of one log for one estimate, with how they were found."""

    events: list[Event]
    threshold_nm: float
    joints: tuple[str, ...]
    floor_nm: dict[str, float]
    source: str

    def to_dict(self) -> dict[str, Any]:
        """Plain data for JSON."""
        obstructed = [e for e in self.events if e.obstructed]
        out: dict[str, Any] = {
            "source": self.source, "threshold_nm": self.threshold_nm, "joints": list(self.joints),
            "noise_floor_nm": self.floor_nm, "swings": len(self.events),
            "obstructed": len(obstructed),
            "classes": {c: sum(e.cls == c for e in obstructed)
                        for c in (*CLASSES, UNCLASSIFIED)},
            "events": [e.to_dict() for e in self.events],
        }
        truth = [e for e in self.events if e.truth_contact is not None]
        if truth:
            out["truth"] = truth_summary(self.events, self.threshold_nm)
        return out


@dataclass
class LogEvents(SavedResult):
    """The events of one log, per reset policy: what `events --save` writes (mboreplay.results).

    `policies` maps each policy (or "logged") to its Events.
    """

    KIND = "events"

    path: str | None
    policies: dict[str, Events]
    provenance: Provenance | None = None


def truth_summary(events: Sequence[Event], threshold_nm: float) -> dict[str, Any]:
    """Detection against the truth: entanglements, false triggers, latency.

    An entanglement is a swing with a truth contact whose filtered truth exceeds the threshold;
    false triggers are counted per 100 contact-free swings.
    """
    worth = [e for e in events if e.truth_contact and (e.truth_peak_nm or 0.0) > threshold_nm]
    free = [e for e in events if e.truth_contact is False]
    lat = [e.latency_s for e in worth if e.obstructed and e.latency_s is not None]
    return {
        "entanglements": len(worth),
        "detected": sum(e.obstructed for e in worth),
        "missed": sum(not e.obstructed for e in worth),
        "missed_swings": [[e.leg, e.swing] for e in worth if not e.obstructed],
        "contact_free_swings": len(free),
        "false_triggers": sum(e.obstructed for e in free),
        "false_per_100": round(100.0 * sum(e.obstructed for e in free) / len(free), 3)
        if free else None,
        "latency_s": {"median": round(float(np.median(lat)), 6) if lat else None,
                      "p95": round(float(np.percentile(lat, 95)), 6) if lat else None},
        "weak_contacts": sum(bool(e.truth_contact) and (e.truth_peak_nm or 0.0) <= threshold_nm
                             for e in events),
    }


def find_events(
    t: np.ndarray, tau: np.ndarray, joint_names: Sequence[str], legs: Mapping[str, Sequence[str]],
    phases: Phases, *, threshold_nm: float = 2.0, kinds: Sequence[str] = ("hip", "knee"),
    window_s: float = 0.030, source: str = "", truth: JointLog | None = None,
    truth_tau: np.ndarray | None = None, gain: np.ndarray | None = None,
    qd: np.ndarray | None = None,
) -> Events:
    """Events of every leg's swings from τ̂ (M × J on times `t`, observer convention).

    `kinds` picks the leg joints (abad, hip, knee by position in each leg). With `truth` (a log
    with `truth_contact`) and `truth_tau` (M × J: the obstacle torque through the observer's
    filter, same convention), each swing is matched to the truth. `gain` (J: K_O, 1/s) is
    the observer's, for the class (mboreplay.obstacle_class); None: the exact preset's. `qd`
    (M × J, rad/s, on `t`) is the joints' velocity, for the class's stiffness.
    """
    gains = np.broadcast_to(np.asarray(DEFAULT_GAIN if gain is None else gain, dtype=float),
                            (tau.shape[1],))
    cols = {leg: [list(joint_names).index(js[JOINT_KINDS.index(k)]) for k in kinds]
            for leg, js in legs.items() if leg in phases.legs}
    contact = truth.stream("truth_contact") if truth is not None else None
    # the noise floor: |τ̂| on contact-free swing windows (truth-free: untriggered swings)
    windows: dict[str, list[tuple[int, int, float, float]]] = {}
    for leg in cols:
        rows = []
        for si, (lo, td) in enumerate(phases.legs[leg].swings()):
            end = td if np.isfinite(td) else t[-1] + 1.0
            a, b = np.searchsorted(t, [lo + window_s - TOL_S, end - TOL_S])
            rows.append((si, int(a), int(b), float(lo), float(td)))
        windows[leg] = [(a, b, lo, td) for _, a, b, lo, td in rows]
    touched = _truth_touched(windows, contact)
    floor_by_kind: dict[str, float] = {}
    for ki, kind in enumerate(kinds):
        samples = []
        for leg, spans in windows.items():
            for si, (a, b, _lo, _td) in enumerate(spans):
                seg = tau[a:b, cols[leg][ki]]
                free = (not touched[leg][si]) if touched else bool(np.all(seg <= threshold_nm))
                if free and len(seg):
                    samples.append(np.abs(seg))
        pooled = np.concatenate(samples) if samples else np.zeros(1)
        floor_by_kind[kind] = float(np.quantile(pooled, FLOOR_QUANTILE))
    floors = np.array([floor_by_kind[k] for k in kinds])
    events = []
    for leg, spans in windows.items():
        for si, (a, b, lo, td) in enumerate(spans):
            events.append(_event(t, tau, leg, si, a, b, lo, td, cols[leg], kinds, floors,
                                 threshold_nm, contact, truth_tau, touched, gains, qd))
    return Events(events, threshold_nm, tuple(kinds),
                  {k: round(v, 6) for k, v in floor_by_kind.items()}, source)


def _truth_touched(windows: Mapping[str, list[tuple[int, int, float, float]]],
                   contact: Any) -> dict[str, list[bool]]:
    if contact is None:
        return {}
    flags = np.asarray(contact.fields["contact"], dtype=bool)
    out: dict[str, list[bool]] = {}
    for leg, spans in windows.items():
        col = flags[:, contact.columns.index(leg)] if leg in contact.columns else None
        out[leg] = []
        for _a, _b, lo, td in spans:
            if col is None:
                out[leg].append(False)
                continue
            end = td if np.isfinite(td) else np.inf
            i, j = np.searchsorted(contact.t, [lo - TOL_S, end - TOL_S])
            out[leg].append(bool(col[i:j].any()))
    return out


def _event(t: np.ndarray, tau: np.ndarray, leg: str, si: int, a: int, b: int, lo: float,
           td: float, cols: list[int], kinds: Sequence[str], floors: np.ndarray,
           threshold: float, contact: Any, truth_tau: np.ndarray | None,
           touched: Mapping[str, list[bool]], gains: np.ndarray,
           qd: np.ndarray | None) -> Event:
    seg = tau[a:b][:, cols] if b > a else np.zeros((0, len(cols)))
    above = seg > threshold
    peak = float(seg.max()) if seg.size else 0.0
    ev = Event(leg, si, round(lo, 9), None if not np.isfinite(td) else round(td, 9), False,
               None, None, None, round(peak, 6), 0.0, None, None, None)
    if seg.size and above.any():
        first = np.argmax(above, axis=0)
        hit = np.where(above.any(axis=0), first, len(seg))
        j = int(np.argmin(hit))
        k = int(hit[j])
        x = seg[:, j]
        onset = k
        while onset > 0 and x[onset - 1] > floors[j]:
            onset -= 1
        dt = np.diff(t[a:b], append=t[b - 1] if b > a else 0.0)
        ev.obstructed = True
        ev.t_trigger = round(float(t[a + k]), 9)
        ev.t_onset = round(float(t[a + onset]), 9)
        ev.joint = kinds[j]
        ev.duration_s = round(float(np.sum(dt[above.any(axis=1)])), 6)
        ev.cleared = bool(not above[-1].any())
        f = class_features(t[a:b], seg, tuple(kinds), gains[cols], threshold,
                           None if qd is None else qd[a:b][:, cols])
        ev.cls, ev.confidence, ev.class_reason = classify(f)
        ev.class_slope_nm_s = None if f.slope_nm_s is None else round(f.slope_nm_s, 3)
        ev.class_peak_nm = None if f.peak_nm is None else round(f.peak_nm, 6)
        ev.class_speed_rad_s = None if f.speed_rad_s is None else round(f.speed_rad_s, 6)
    if touched:
        ev.truth_contact = touched[leg][si]
        if truth_tau is not None and b > a:
            ev.truth_peak_nm = round(float(truth_tau[a:b][:, cols].max()), 6)
        if ev.truth_contact and contact is not None:
            col = np.asarray(contact.fields["contact"], dtype=bool)[:, contact.columns.index(leg)]
            end = td if np.isfinite(td) else np.inf
            i, jj = np.searchsorted(contact.t, [lo - TOL_S, end - TOL_S])
            first_contact = float(contact.t[i + int(np.argmax(col[i:jj]))])
            ev.t_truth_contact = round(first_contact, 9)
            if ev.t_trigger is not None:
                ev.latency_s = round(ev.t_trigger - first_contact, 6)
    return ev


def label_events(log: JointLog, *, estimates: str = "replayed", policy: str = "swing",
                 threshold_nm: float = 2.0, kinds: Sequence[str] = ("hip", "knee"),
                 **replay_options: Any) -> Events:
    """Events of a log from a replayed policy's τ̂ (mboreplay.replay) or the logged one."""
    return events_by_policy(log, estimates=estimates, policies=(policy,),
                            threshold_nm=threshold_nm, kinds=kinds, **replay_options)[policy]


def events_by_policy(log: JointLog, *, estimates: str = "replayed",
                     policies: Sequence[str] = ("swing",), threshold_nm: float = 2.0,
                     kinds: Sequence[str] = ("hip", "knee"),
                     **replay_options: Any) -> dict[str, Events]:
    """The events of several reset policies from one replay (or of the logged estimate)."""
    prepared = prepare(log, estimates=estimates, policies=policies, **replay_options)
    return {pol: prepared.events(pol, threshold_nm, kinds) for pol in prepared.tau}


@dataclass
class Prepared:
    """One log's estimates, phases and filtered truth, ready for events at any threshold."""

    log: JointLog
    t: np.ndarray
    joints: tuple[str, ...]
    legs: dict[str, tuple[str, ...]]
    phases: Phases
    tau: dict[str, np.ndarray]  # policy (or "logged") → M × J, observer convention
    # policy → the obstacle truth through the observer's filter with that policy's resets
    truth_tau: dict[str, np.ndarray] | None
    window_s: float
    source: str
    gain: np.ndarray | None = None  # K_O per joint (1/s): the replay's
    qd: np.ndarray | None = None  # M × J joint velocity (rad/s) on `t`

    def events(self, policy: str, threshold_nm: float, kinds: Sequence[str]) -> Events:
        """The events of one policy at one threshold."""
        has_truth = self.log.stream("truth_contact") is not None
        return find_events(self.t, self.tau[policy], self.joints, self.legs, self.phases,
                           threshold_nm=threshold_nm, kinds=kinds, window_s=self.window_s,
                           source=f"{self.source}:{policy}",
                           truth=self.log if has_truth else None,
                           truth_tau=None if self.truth_tau is None else self.truth_tau[policy],
                           gain=self.gain, qd=self.qd)


def prepare(log: JointLog, *, estimates: str = "replayed", policies: Sequence[str] = ("swing",),
            **replay_options: Any) -> Prepared:
    """Replay (or read the logged estimate) once, for events at any threshold and policy."""
    from mboreplay.replay import replay

    res = replay(log, policies=list(policies), **replay_options)
    return prepared_from(log, res, estimates=estimates, policies=policies)


def prepared_from(log: JointLog, res: ReplayResult, *, estimates: str = "replayed",
                  policies: Sequence[str] = ("swing",)) -> Prepared:
    """`prepare` on a replay already made (`res`, of `log`, with every policy of `policies`)."""
    from mboreplay.errors import ReplayError
    from mboreplay.metrics import filtered_truth, held_truth

    est, phases = res.estimate, res.phases
    if phases is None:
        raise ReplayError(f"{log.meta.path or 'the log'}: events need gait phases (legs)")
    truth_stream = log.stream("truth_tau_ext")
    truth_tau: dict[str, np.ndarray] | None = None
    if truth_stream is not None and len(truth_stream):
        held, _ = held_truth(est, truth_stream, "truth_tau_ext")
        # the obstacle torque as each policy would ideally see it (its resets included): a
        # contact still pressing at lift-off is not charged to the swing after the reset
        truth_tau = {pol: filtered_truth(est, held, phases, pol) for pol in policies}
    if estimates == "logged":
        logged = log.stream("observer_logged")
        if logged is None or len(logged) == 0:
            raise ReplayError(f"{log.meta.path or 'the log'}: no logged estimates")
        # the logged estimate on its own ticks, and the truth on the replay's grid held there
        t = np.asarray(logged.t, dtype=float)
        cols = [logged.columns.index(j) for j in est.joints]
        tau = {"logged": np.asarray(logged.fields["tau"], dtype=float)[:, cols]}
        if truth_tau is not None:  # the robot re-zeroes at swing start: its policy's truth
            idx = np.clip(np.searchsorted(est.t, t + TOL_S, side="right") - 1, 0, len(est.t) - 1)
            robot = truth_tau.get("swing", next(iter(truth_tau.values())))
            truth_tau = {"logged": robot[idx]}
        source = "logged"
    elif estimates == "replayed":
        t, tau = est.t, {pol: est.tau_ext[pol] for pol in policies}
        source = f"replayed {est.config.preset}"
    else:
        raise ReplayError(f"estimates {estimates!r}: choose logged or replayed")
    # the joints' velocity on the estimate's times: the latest sample at or before each
    cols = [list(log.joints).index(j) for j in est.joints]
    idx = np.clip(np.searchsorted(log.t, t + TOL_S, side="right") - 1, 0, len(log.t) - 1)
    qd = np.asarray(log.qd, dtype=float)[idx][:, cols]
    return Prepared(log, t, est.joints, {k: tuple(v) for k, v in est.legs.items()}, phases,
                    tau, truth_tau, est.config.window_s, source, est.config.gain, qd)


def sweep(prepared: Sequence[Prepared], thresholds: Sequence[float],
          kinds: Sequence[str] = ("hip", "knee")) -> list[dict[str, Any]]:
    """Per threshold and policy, over all logs with truth: `truth_summary` of their events.

    Fig. 6's argument as a table: how much re-zeroing buys at each threshold.
    """
    rows = []
    policies = sorted({pol for p in prepared for pol in p.tau})
    for thr in thresholds:
        for pol in policies:
            events: list[Event] = []
            for p in prepared:
                if pol in p.tau and p.log.stream("truth_contact") is not None:
                    events += p.events(pol, float(thr), kinds).events
            if events:
                rows.append({"threshold_nm": round(float(thr), 6), "policy": pol,
                             **truth_summary(events, float(thr))})
    return rows

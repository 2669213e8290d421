"""Entanglement events: per leg and swing, whether and how the leg was obstructed.

From an estimate τ̂ (a replayed policy, or the robot's logged one) on each planned swing, after
the reset window: the trigger is the first positive hip or knee crossing of the threshold
(obstacles ahead push positive, DOMAIN §3); the onset is where τ̂ last left the noise floor
before it, the floor being measured on the log's own contact-free swings (the 99th percentile
of |τ̂| per joint there); peak, time above the threshold and whether it fell back below before
touchdown (`cleared`) follow.

With the simulator's truth, every swing has one truth, the same for every policy and threshold
(`SwingTruth`): *entangled* when the raw obstacle torque on its hip or knee, positive
(obstruction), exceeds `[events] truth_nm`; *weak* when the obstacle touched it less; *free*
when nothing touched it. An entangled swing is detected at a threshold when τ̂ is above it at
some point from the truth onset (the start of the contact that first exceeds truth_nm) to the
swing's end; its latency runs from the onset to the first such point, so it is never negative.
A swing's first trigger before the onset is an early trigger, counted on its own; a trigger in a
free swing is a false trigger. `detection` gives all of this for every threshold in one pass.

The class (Fig. 8) is mboreplay.obstacle_class's: rigid, rope or soft from the torque
recovered from the un-reset estimate (the `none` policy's τ̂ + τ̂′/K_O, whichever policy
triggered) and the leg's joint speed, or `unclassified` with the reason when the features do
not tell or the class's measured precision is under 0.8; the confidence is that measured
precision.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from mboreplay.observer.config import DEFAULT_GAIN
from mboreplay.obstacle_class import CLASSES, LEAD_S, NO_CROSSING, UNCLASSIFIED, classify
from mboreplay.obstacle_class import features as class_features
from mboreplay.results import Provenance, SavedResult
from mboreplay.timegrid import TOL_S

if TYPE_CHECKING:
    from collections.abc import Mapping, Sequence

    from mboreplay.log import JointLog
    from mboreplay.phases import Phases
    from mboreplay.replay import ReplayResult

#: `[events] truth_nm`, the default (Nm): a swing is entangled when its raw hip or knee obstacle
#: torque exceeds this. A contact below the estimate's own noise cannot be told from it at any
#: threshold: on the contact-free swings of logs/free.bag the 99th percentile of |τ̂| is 0.42 Nm
#: (hip) and 0.71 Nm (knee) re-zeroed, 0.63 and 0.72 Nm with `match`; 1 Nm is above both. The
#: obstacles give no gap to choose from: over logs/ the touched swings' raw peaks run on from
#: 0.5 Nm (the wire: 0.52, 0.67 and 1.17 Nm) to 40 Nm, while a cord pressed 8 cm (250 N/m on a
#: ~0.2 m lever) gives ~4 Nm, so 1 Nm keeps every contact the reaction should answer. Measured
#: on logs/ at the 2 Nm threshold, truth_nm 0.5, 1, 2 and 3 Nm give 163, 143, 119 and 105
#: entanglements and a recall of 0.60–0.66 (over the rules), 0.69–0.74, 0.82–0.85 and
#: 0.88–0.90, the three reset rules in the same order at every one.
TRUTH_NM = 1.0
#: The joints whose truth torque makes an entanglement (DOMAIN §4: the reaction watches these).
TRUTH_KINDS = ("hip", "knee")
#: Kinds of swing truth.
ENTANGLED, WEAK, FREE = "entangled", "weak", "free"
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
    t_truth_contact: float | None = None  # entangled: the truth onset; else the first contact
    truth_peak_nm: float | None = None  # the raw truth's peak (hip/knee, positive)
    latency_s: float | None = None  # truth onset → the first point above the threshold after it
    truth_kind: str | None = None  # entangled, weak or free (SwingTruth)
    early: bool | None = None  # entangled, and the first trigger came before the truth onset
    class_reason: str | None = None  # why the class is unclassified
    class_slope_nm_s: float | None = None  # the recovered torque's rise at its crossing
    class_peak_nm: float | None = None  # the recovered torque's peak from that crossing on
    class_speed_rad_s: float | None = None  # the leg's lowest joint speed just after it
    class_knee_peak_nm: float | None = None  # the knee's recovered peak from that crossing on
    class_contact_s: float | None = None  # how long the recovered torque stays up
    class_held_knee_nm: float | None = None  # the knee's recovered torque on a still leg
    class_held_hip_nm: float | None = None  # the hip's, pushing back (−τ_hip), on a still leg
    class_joint: str | None = None  # the joint whose recovered torque crossed first
    class_knee_low_nm: float | None = None  # the knee's lowest recovered torque after it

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
    truth: dict[str, Any] | None = None  # `detection`'s summary at this threshold (with truth)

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
        if self.truth is not None:
            out["truth"] = self.truth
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


@dataclass
class SwingTruth:
    """One log's truth per swing, in the events' order: the same for every policy and threshold.

    Per swing (arrays of the swings' count): its leg and index, the grid range [start, stop)
    from lift-off to touchdown and `after` (the first point after the reset window), its
    kind (ENTANGLED, WEAK, FREE), the raw truth's peak on hip/knee (positive, Nm), the onset
    (grid index and s; −1 and NaN unless entangled), the first obstacle contact (s, NaN if
    none) and whether the leg was commanded to retract in the reset window (the carry-over of a
    stuck touchdown): 1 it was, 0 it was not, −1 unknown (no logged commands for it).
    """

    truth_nm: float
    leg: list[str]
    swing: np.ndarray
    start: np.ndarray
    after: np.ndarray
    stop: np.ndarray
    kind: np.ndarray
    peak_nm: np.ndarray
    onset: np.ndarray
    onset_s: np.ndarray
    first_contact_s: np.ndarray
    starts_retracting: np.ndarray

    def __len__(self) -> int:
        return len(self.leg)


def _spans(t: np.ndarray, legs: Mapping[str, Sequence[str]], phases: Phases,
           window_s: float) -> list[tuple[str, int, int, int, int, float, float]]:
    """Every swing: (leg, index, start, after, stop, lift-off s, touchdown s) on the grid `t`."""
    out = []
    for leg in legs:
        if leg not in phases.legs:
            continue
        for si, (lo, td) in enumerate(phases.legs[leg].swings()):
            end = td if np.isfinite(td) else t[-1] + 1.0 if len(t) else lo + 1.0
            s0, a, b = np.searchsorted(t, [lo - TOL_S, lo + window_s - TOL_S, end - TOL_S])
            out.append((leg, si, int(s0), int(max(a, s0)), int(b), float(lo), float(td)))
    return out


def swing_truth(t: np.ndarray, truth_raw: np.ndarray, joint_names: Sequence[str],
                legs: Mapping[str, Sequence[str]], phases: Phases, window_s: float,
                contact: Any, truth_nm: float = TRUTH_NM,
                retract: tuple[np.ndarray, Mapping[str, np.ndarray]] | None = None,
                ) -> SwingTruth:
    """Each swing's truth (SwingTruth), for every policy and threshold alike.

    From the raw obstacle torque `truth_raw` (M × J on `t`, observer convention), the
    `truth_contact` stream `contact` and, when given, the logged commands' times and each
    leg's retraction flags (`retract`).
    """
    spans = _spans(t, legs, phases, window_s)
    n = len(spans)
    kind = np.full(n, FREE, dtype=object)
    peak = np.zeros(n)
    onset = np.full(n, -1, dtype=np.int64)
    onset_s = np.full(n, np.nan)
    first_s = np.full(n, np.nan)
    starts = np.full(n, -1, dtype=np.int8)
    flags = np.asarray(contact.fields["contact"], dtype=bool) if contact is not None else None
    names = list(joint_names)
    for k, (leg, _si, s0, _a, b, lo, td) in enumerate(spans):
        joints = legs[leg]
        cols = [names.index(joints[JOINT_KINDS.index(kd)]) for kd in TRUTH_KINDS]
        seg = truth_raw[s0:b]
        y = seg[:, cols].max(axis=1) if b > s0 else np.zeros(0)
        touched = bool(b > s0 and np.any(seg[:, [names.index(j) for j in joints]] != 0.0))
        if flags is not None and leg in contact.columns:
            col = flags[:, contact.columns.index(leg)]
            end = td if np.isfinite(td) else np.inf
            i, j = np.searchsorted(contact.t, [lo - TOL_S, end - TOL_S])
            if col[i:j].any():
                touched = True
                first_s[k] = float(contact.t[i + int(np.argmax(col[i:j]))])
        peak[k] = float(y.max()) if len(y) else 0.0
        if peak[k] > truth_nm:
            kind[k] = ENTANGLED
            m = int(np.argmax(y > truth_nm))
            while m > 0 and y[m - 1] > 0.0:  # back to the start of that contact
                m -= 1
            onset[k] = s0 + m
            onset_s[k] = float(t[s0 + m])
        elif touched:
            kind[k] = WEAK
        if retract is not None and leg in retract[1]:
            ticks, by_leg = retract
            i, j = np.searchsorted(ticks, [lo - TOL_S, lo + window_s - TOL_S])
            starts[k] = int(by_leg[leg][i:j].any())
    return SwingTruth(truth_nm, [s[0] for s in spans], np.array([s[1] for s in spans]),
                      np.array([s[2] for s in spans], dtype=np.int64),
                      np.array([s[3] for s in spans], dtype=np.int64),
                      np.array([s[4] for s in spans], dtype=np.int64), kind, peak, onset,
                      onset_s, first_s, starts)


@dataclass
class Detection:
    """One policy's triggers against a SwingTruth, per swing (rows) and threshold (columns).

    `first`: the grid index of the swing's first point above the threshold after the reset
    window; `hit`: of its first point above it from the truth onset on (entangled swings
    only); −1 for none.
    """

    thresholds: np.ndarray
    first: np.ndarray
    hit: np.ndarray


def detection(t: np.ndarray, tau: np.ndarray, joint_names: Sequence[str],
              legs: Mapping[str, Sequence[str]], truth: SwingTruth,
              thresholds: Sequence[float], kinds: Sequence[str] = ("hip", "knee")) -> Detection:
    """One policy's triggers at every threshold at once (Detection).

    Per swing, the running maximum of max(τ̂ over `kinds`) is searched for all thresholds
    together: the first point above a threshold is the first where the running maximum
    exceeds it.
    """
    thr = np.asarray(thresholds, dtype=float)
    n = len(truth)
    first = np.full((n, len(thr)), -1, dtype=np.int64)
    hit = np.full((n, len(thr)), -1, dtype=np.int64)
    names = list(joint_names)
    cols = {leg: [names.index(js[JOINT_KINDS.index(k)]) for k in kinds]
            for leg, js in legs.items()}
    # a masked (NaN) point never triggers
    x_of = {leg: np.nan_to_num(tau[:, c].max(axis=1), nan=-np.inf) if len(c)
            else np.full(len(t), -np.inf) for leg, c in cols.items()}
    for s in range(n):
        a, b = int(truth.after[s]), int(truth.stop[s])
        if b <= a:
            continue
        x = x_of[truth.leg[s]]
        run = np.maximum.accumulate(x[a:b])
        k = np.searchsorted(run, thr, side="right")
        first[s] = np.where(k < b - a, a + k, -1)
        if truth.kind[s] == ENTANGLED:
            o = max(a, int(truth.onset[s]))
            if o < b:
                run = np.maximum.accumulate(x[o:b])
                k = np.searchsorted(run, thr, side="right")
                hit[s] = np.where(k < b - o, o + k, -1)
    return Detection(thr, first, hit)


def detection_summary(t: np.ndarray, truth: SwingTruth, det: Detection,
                      column: int) -> dict[str, Any]:
    """Detection against the truth at one threshold (`det.thresholds[column]`).

    entanglements: the entangled swings (fixed by the truth); detected/missed; early_triggers:
    entangled swings whose first trigger came before the onset; false triggers in free swings,
    also per 100 free swings; precision: of the triggering entangled and free swings, the share
    whose first trigger came at or after the onset; recall: detected / entanglements; latency:
    onset → first point above the threshold after it (s). With logged commands, `by_start`
    splits the free swings, false triggers, entanglements, detections and early triggers by
    whether the swing started in a carry-over retraction (`retracting`, `normal`, and
    `unknown` for swings without commands).
    """
    first, hit = det.first[:, column], det.hit[:, column]
    ent, free, weak = truth.kind == ENTANGLED, truth.kind == FREE, truth.kind == WEAK
    detected = ent & (hit >= 0)
    trig = first >= 0
    early = ent & trig & (first < truth.onset)
    on_time = ent & trig & ~early
    false = free & trig
    lat = t[hit[detected]] - truth.onset_s[detected]
    n_ent, n_free = int(ent.sum()), int(free.sum())
    judged = int(on_time.sum() + early.sum() + false.sum())
    out: dict[str, Any] = {
        "truth_nm": truth.truth_nm,
        "entanglements": n_ent,
        "detected": int(detected.sum()),
        "missed": int((ent & ~detected).sum()),
        "missed_swings": [[truth.leg[s], int(truth.swing[s])]
                          for s in np.flatnonzero(ent & ~detected)],
        "early_triggers": int(early.sum()),
        "contact_free_swings": n_free,
        "false_triggers": int(false.sum()),
        "false_per_100": round(100.0 * int(false.sum()) / n_free, 3) if n_free else None,
        "precision": round(int(on_time.sum()) / judged, 6) if judged else None,
        "recall": round(int(detected.sum()) / n_ent, 6) if n_ent else None,
        "latency_s": {"median": round(float(np.median(lat)), 6) if len(lat) else None,
                      "p95": round(float(np.percentile(lat, 95)), 6) if len(lat) else None},
        "weak_contacts": int(weak.sum()),
        "weak_triggers": int((weak & trig).sum()),
    }
    start = truth.starts_retracting
    if (start >= 0).any():
        groups = [("retracting", start == 1), ("normal", start == 0)]
        if (start < 0).any():  # swings of logs (or legs) without logged commands
            groups.append(("unknown", start < 0))
        out["by_start"] = {
            name: {"swings": int((free & flag).sum()),
                   "false_triggers": int((false & flag).sum()),
                   "entanglements": int((ent & flag).sum()),
                   "detected": int((detected & flag).sum()),
                   "early_triggers": int((early & flag).sum())}
            for name, flag in groups}
    return out


def _merge(parts: Sequence[tuple[np.ndarray, SwingTruth, Detection]]) -> tuple[
        np.ndarray, SwingTruth, Detection]:
    """Several logs' truths and detections as one (grid indices offset into one time axis)."""
    ts, legs, arrays, dets = [], [], [], []
    offset = 0
    for t, tr, det in parts:
        ts.append(t)
        legs += tr.leg
        shift = {"start": offset, "after": offset, "stop": offset}
        arrays.append({"swing": tr.swing, **{k: getattr(tr, k) + v for k, v in shift.items()},
                       "kind": tr.kind, "peak_nm": tr.peak_nm,
                       "onset": np.where(tr.onset >= 0, tr.onset + offset, -1),
                       "onset_s": tr.onset_s, "first_contact_s": tr.first_contact_s,
                       "starts": tr.starts_retracting})
        dets.append((np.where(det.first >= 0, det.first + offset, -1),
                     np.where(det.hit >= 0, det.hit + offset, -1)))
        offset += len(t)
    cat = {k: np.concatenate([a[k] for a in arrays]) for k in arrays[0]}
    truth = SwingTruth(parts[0][1].truth_nm, legs, cat["swing"], cat["start"], cat["after"],
                       cat["stop"], cat["kind"], cat["peak_nm"], cat["onset"], cat["onset_s"],
                       cat["first_contact_s"], cat["starts"])
    det = Detection(parts[0][2].thresholds, np.concatenate([d[0] for d in dets]),
                    np.concatenate([d[1] for d in dets]))
    return np.concatenate(ts), truth, det


def find_events(
    t: np.ndarray, tau: np.ndarray, joint_names: Sequence[str], legs: Mapping[str, Sequence[str]],
    phases: Phases, *, threshold_nm: float = 2.0, kinds: Sequence[str] = ("hip", "knee"),
    window_s: float = 0.030, source: str = "", truth: SwingTruth | None = None,
    gain: np.ndarray | None = None, qd: np.ndarray | None = None,
    tau_class: np.ndarray | None = None,
) -> Events:
    """Events of every leg's swings from τ̂ (M × J on times `t`, observer convention).

    `kinds` picks the leg joints (abad, hip, knee by position in each leg). With `truth` (the
    log's SwingTruth on the same grid), each swing is matched to it and the events carry
    `detection_summary` at this threshold. `gain` (J: K_O, 1/s) is the observer's, for the
    class (mboreplay.obstacle_class); None: the exact preset's. The class is read from
    `tau_class` (M × J on `t`: the un-reset estimate, the `none` policy's τ̂) and `qd` (M × J,
    rad/s: the joints' velocity); without both, events are unclassified.
    """
    gains = np.broadcast_to(np.asarray(DEFAULT_GAIN if gain is None else gain, dtype=float),
                            (tau.shape[1],))
    cols = {leg: [list(joint_names).index(js[JOINT_KINDS.index(k)]) for k in kinds]
            for leg, js in legs.items() if leg in phases.legs}
    spans = _spans(t, {leg: legs[leg] for leg in cols}, phases, window_s)
    if truth is not None and len(truth) != len(spans):
        raise ValueError("the truth's swings are not these phases' swings")
    # the noise floor: |τ̂| on contact-free swing windows (truth-free: untriggered swings)
    floor_by_kind: dict[str, float] = {}
    for ki, kind in enumerate(kinds):
        samples = []
        for s, (leg, _si, _s0, a, b, _lo, _td) in enumerate(spans):
            seg = tau[a:b, cols[leg][ki]]
            free = (truth.kind[s] == FREE) if truth is not None else bool(
                np.all(seg <= threshold_nm))
            if free and len(seg):
                samples.append(np.abs(seg))
        pooled = np.concatenate(samples) if samples else np.zeros(1)
        floor_by_kind[kind] = float(np.quantile(pooled, FLOOR_QUANTILE))
    floors = np.array([floor_by_kind[k] for k in kinds])
    class_cols = {leg: [list(joint_names).index(js[JOINT_KINDS.index(k)])
                        for k in ("hip", "knee")] for leg, js in legs.items() if leg in cols}
    lead = round(LEAD_S / float(np.median(np.diff(t)))) if len(t) > 1 else 0
    events = [_event(t, tau, leg, si, a, b, lo, td, cols[leg], kinds, floors, threshold_nm)
              for leg, si, _s0, a, b, lo, td in spans]
    for ev, (leg, _si, s0, _a, b, lo, _td) in zip(events, spans, strict=True):
        if ev.obstructed:
            _classify(ev, t, tau_class, qd, max(0, s0 - lead), b, lo, class_cols[leg],
                      gains, threshold_nm)
    summary = None
    if truth is not None:
        det = detection(t, tau, joint_names, {leg: legs[leg] for leg in cols}, truth,
                        [threshold_nm], kinds)
        summary = detection_summary(t, truth, det, 0)
        for s, ev in enumerate(events):
            _match(ev, t, truth, det, s)
    return Events(events, threshold_nm, tuple(kinds),
                  {k: round(v, 6) for k, v in floor_by_kind.items()}, source, summary)


def _match(ev: Event, t: np.ndarray, truth: SwingTruth, det: Detection, s: int) -> None:
    """An event's truth fields from its swing's truth and detection (threshold column 0)."""
    kind = str(truth.kind[s])
    ev.truth_kind = kind
    ev.truth_contact = kind != FREE
    ev.truth_peak_nm = round(float(truth.peak_nm[s]), 6)
    if kind == ENTANGLED:
        ev.t_truth_contact = round(float(truth.onset_s[s]), 9)
        first, hit = int(det.first[s, 0]), int(det.hit[s, 0])
        ev.early = bool(0 <= first < truth.onset[s])
        if hit >= 0:
            ev.latency_s = round(float(t[hit] - truth.onset_s[s]), 6)
    elif np.isfinite(truth.first_contact_s[s]):
        ev.t_truth_contact = round(float(truth.first_contact_s[s]), 9)


def _rounded(value: float | None, digits: int) -> float | None:
    return None if value is None else round(value, digits)


def _classify(ev: Event, t: np.ndarray, tau_class: np.ndarray | None, qd: np.ndarray | None,
              s0: int, b: int, lo: float, cols: list[int], gains: np.ndarray,
              threshold: float) -> None:
    """An obstructed event's class from the un-reset estimate on [s0, b) (lead-in included)."""
    if tau_class is None or qd is None:
        ev.cls, ev.confidence = UNCLASSIFIED, None
        ev.class_reason = "no un-reset estimate (the none policy) to read the class from"
        return
    f = (class_features(t[s0:b], tau_class[s0:b][:, cols], gains[cols], threshold,
                        qd[s0:b][:, cols], lo) if b > s0 else NO_CROSSING)
    ev.cls, ev.confidence, ev.class_reason = classify(f)
    ev.class_slope_nm_s = _rounded(f.slope_nm_s, 3)
    ev.class_peak_nm = _rounded(f.peak_nm, 6)
    ev.class_speed_rad_s = _rounded(f.speed_rad_s, 6)
    ev.class_knee_peak_nm = _rounded(f.knee_peak_nm, 6)
    ev.class_contact_s = _rounded(f.contact_s, 6)
    ev.class_held_knee_nm = _rounded(f.held_knee_nm, 6)
    ev.class_held_hip_nm = _rounded(f.held_hip_nm, 6)
    ev.class_joint = f.joint
    ev.class_knee_low_nm = _rounded(f.knee_low_nm, 6)


def _event(t: np.ndarray, tau: np.ndarray, leg: str, si: int, a: int, b: int, lo: float,
           td: float, cols: list[int], kinds: Sequence[str], floors: np.ndarray,
           threshold: float) -> Event:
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
    return ev


def label_events(log: JointLog, *, estimates: str = "replayed", policy: str = "swing",
                 threshold_nm: float = 2.0, kinds: Sequence[str] = ("hip", "knee"),
                 truth_nm: float = TRUTH_NM, **replay_options: Any) -> Events:
    """Events of a log from a replayed policy's τ̂ (mboreplay.replay) or the logged one."""
    return events_by_policy(log, estimates=estimates, policies=(policy,),
                            threshold_nm=threshold_nm, kinds=kinds, truth_nm=truth_nm,
                            **replay_options)[policy]


def events_by_policy(log: JointLog, *, estimates: str = "replayed",
                     policies: Sequence[str] = ("swing",), threshold_nm: float = 2.0,
                     kinds: Sequence[str] = ("hip", "knee"), truth_nm: float = TRUTH_NM,
                     **replay_options: Any) -> dict[str, Events]:
    """The events of several reset policies from one replay (or of the logged estimate)."""
    prepared = prepare(log, estimates=estimates, policies=policies, truth_nm=truth_nm,
                       **replay_options)
    return {pol: prepared.events(pol, threshold_nm, kinds) for pol in prepared.tau}


@dataclass
class Prepared:
    """One log's estimates, phases and truth, ready for events at any threshold."""

    log: JointLog
    t: np.ndarray
    joints: tuple[str, ...]
    legs: dict[str, tuple[str, ...]]
    phases: Phases
    tau: dict[str, np.ndarray]  # policy (or "logged") → M × J, observer convention
    # policy → the obstacle truth through the observer's filter with that policy's resets
    # (what the policy would ideally show: Fig. 6 draws it)
    truth_tau: dict[str, np.ndarray] | None
    window_s: float
    source: str
    truth_raw: np.ndarray | None = None  # M × J: the raw obstacle truth on `t`, observer conv.
    truth_nm: float = TRUTH_NM
    gain: np.ndarray | None = None  # K_O per joint (1/s): the replay's
    qd: np.ndarray | None = None  # M × J joint velocity (rad/s) on `t`
    # M × J on `t`: the un-reset (`none`) estimate the classes are read from (None: not replayed)
    tau_class: np.ndarray | None = None
    _truth: SwingTruth | None = field(default=None, repr=False, compare=False)

    def swing_truth(self) -> SwingTruth | None:
        """The log's SwingTruth (computed once), or None without truth."""
        if self._truth is None and self.truth_raw is not None:
            from mboreplay.decisions import retracting

            flags = retracting(self.log, self.legs)
            cmd = self.log.stream("command")
            retract = (None if not flags or cmd is None
                       else (np.asarray(cmd.t, dtype=float), flags))
            self._truth = swing_truth(self.t, self.truth_raw, self.joints, self.legs,
                                      self.phases, self.window_s,
                                      self.log.stream("truth_contact"), self.truth_nm, retract)
        return self._truth

    def events(self, policy: str, threshold_nm: float, kinds: Sequence[str]) -> Events:
        """The events of one policy at one threshold."""
        return find_events(self.t, self.tau[policy], self.joints, self.legs, self.phases,
                           threshold_nm=threshold_nm, kinds=kinds, window_s=self.window_s,
                           source=f"{self.source}:{policy}", truth=self.swing_truth(),
                           gain=self.gain, qd=self.qd, tau_class=self.tau_class)


def prepare(log: JointLog, *, estimates: str = "replayed", policies: Sequence[str] = ("swing",),
            truth_nm: float = TRUTH_NM, **replay_options: Any) -> Prepared:
    """Replay (or read the logged estimate) once, for events at any threshold and policy.

    The `none` policy is replayed too (the classes are read from it), whether asked or not.
    """
    from mboreplay.replay import replay

    res = replay(log, policies=list(dict.fromkeys(("none", *policies))), **replay_options)
    return prepared_from(log, res, estimates=estimates, policies=policies, truth_nm=truth_nm)


def prepared_from(log: JointLog, res: ReplayResult, *, estimates: str = "replayed",
                  policies: Sequence[str] = ("swing",),
                  truth_nm: float = TRUTH_NM) -> Prepared:
    """`prepare` on a replay already made (`res`, of `log`, with every policy of `policies`).

    Without the `none` policy in `res`, events are unclassified (no un-reset estimate).
    """
    from mboreplay.errors import ReplayError
    from mboreplay.metrics import filtered_truth, held_truth

    est, phases = res.estimate, res.phases
    tau_class = est.tau_ext.get("none")
    if phases is None:
        raise ReplayError(f"{log.meta.path or 'the log'}: events need gait phases (legs)")
    truth_stream = log.stream("truth_tau_ext")
    truth_tau: dict[str, np.ndarray] | None = None
    raw: np.ndarray | None = None
    if truth_stream is not None and len(truth_stream):
        raw, _ = held_truth(est, truth_stream, "truth_tau_ext")
        # the obstacle torque as each policy would ideally see it (its resets included)
        truth_tau = {pol: filtered_truth(est, raw, phases, pol) for pol in policies}
    if estimates == "logged":
        logged = log.stream("observer_logged")
        if logged is None or len(logged) == 0:
            raise ReplayError(f"{log.meta.path or 'the log'}: no logged estimates")
        # the logged estimate on its own ticks, and the truth on the replay's grid held there
        t = np.asarray(logged.t, dtype=float)
        cols = [logged.columns.index(j) for j in est.joints]
        tau = {"logged": np.asarray(logged.fields["tau"], dtype=float)[:, cols]}
        idx = np.clip(np.searchsorted(est.t, t + TOL_S, side="right") - 1, 0, len(est.t) - 1)
        tau_class = None if tau_class is None else tau_class[idx]
        if truth_tau is not None and raw is not None:
            robot = truth_tau.get("swing", next(iter(truth_tau.values())))  # the robot's rule
            truth_tau = {"logged": robot[idx]}
            raw = raw[idx]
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
                    tau, truth_tau, est.config.window_s, source, raw, truth_nm,
                    gain=est.config.gain, qd=qd, tau_class=tau_class)


def sweep(prepared: Sequence[Prepared], thresholds: Sequence[float],
          kinds: Sequence[str] = ("hip", "knee")) -> list[dict[str, Any]]:
    """Per threshold and policy, over all logs with truth: `detection_summary`.

    One pass per log and policy covers every threshold (`detection`); the truth, and so
    `entanglements`, is the same in every row.
    """
    with_truth = [p for p in prepared if p.swing_truth() is not None]
    order = {pol: k for k, pol in enumerate(("none", "swing", "match"))}
    policies = sorted({pol for p in with_truth for pol in p.tau},
                      key=lambda pol: (order.get(pol, len(order)), pol))
    per_policy: dict[str, tuple[np.ndarray, SwingTruth, Detection]] = {}
    for pol in policies:
        parts = []
        for p in with_truth:
            truth = p.swing_truth()
            if pol in p.tau and truth is not None:
                cols = {leg: js for leg, js in p.legs.items() if leg in p.phases.legs}
                parts.append((p.t, truth, detection(p.t, p.tau[pol], p.joints, cols, truth,
                                                    thresholds, kinds)))
        if parts:
            per_policy[pol] = _merge(parts)
    rows = []
    for k, thr in enumerate(thresholds):
        for pol, (t, truth, det) in per_policy.items():
            rows.append({"threshold_nm": round(float(thr), 6), "policy": pol,
                         **detection_summary(t, truth, det, k)})
    return rows

"""Fig. 6: one leg's τ̂ over gait cycles under the three reset rules, and a weak obstacle.

What is drawn, chosen deterministically:
- the free-walking log: the first (by name) whose bench scenario is `free`; else the walking
  log with the fewest obstructed swings (swing policy, at the threshold), then by name;
- the leg: the one whose hip or knee τ̂ without re-zeroing is largest in the first reset window
  (30 ms) after lift-off, as the median over its swings after the start-up (where the leak
  shows most; ties go to the first leg in the log's order);
- the window: from 0.15 s before that leg's first lift-off after the start-up, `cycles` gait
  periods long (the period is the median time between its lift-offs);
- panels (a), (b), (c): that leg and window with the rules none, swing and match;
- panel (d): the first log (by name) whose truth has a `wire` obstacle (a weak one, that breaks
  at 3 N), its first obstacle contact's leg, and the window of the same length that starts
  0.15 s before the lift-off one period before that contact; swing policy.
Each panel shades the planned stance, draws the threshold, marks the offline triggers (the
events' threshold crossings) and the retractions the controller logged, and overlays the truth
(the obstacle torque through the observer's filter with the panel's resets) dashed. The
caption's numbers are `panel_claims` of the samples drawn (data/fig6.csv).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from mboreplay.outcome import obstacles_of
from mboreplay.performance import runs
from mboreplay.report.files import DataTable
from mboreplay.report.style import (
    JOINT_COLORS,
    RETRACTION_COLOR,
    STANCE_COLOR,
    THRESHOLD_STYLE,
    Drawn,
    new_figure,
    style,
)

if TYPE_CHECKING:
    from collections.abc import Sequence

    from matplotlib.axes import Axes

    from mboreplay.report.analysis import LogAnalysis

LEAD_S = 0.15  # the window starts this long before a lift-off
#: The panels' lower limits (Nm): the stance torques (to about −11 Nm on Spirit) go below, so
#: that the swing, where the threshold acts, is readable; the weak panel is zoomed further.
FLOOR_NM, WEAK_FLOOR_NM = -4.0, -1.5
JOINTS = ("hip", "knee")
WEAK_KIND = "wire"


def _walking(analyses: Sequence[LogAnalysis]) -> list[LogAnalysis]:
    return sorted((a for a in analyses if a.walking and a.prepared is not None),
                  key=lambda a: a.name)


def pick_free_log(analyses: Sequence[LogAnalysis]) -> LogAnalysis | None:
    """The free-walking log (see the module docstring)."""
    walking = _walking(analyses)
    free = [a for a in walking if a.truth is not None and a.truth["scenario"] == "free"]
    if free:
        return free[0]

    def obstructed(a: LogAnalysis) -> int:
        return sum(e.obstructed for e in a.events["swing"].events)

    return min(walking, key=lambda a: (obstructed(a), a.name)) if walking else None


def _cols(a: LogAnalysis, leg: str) -> list[int]:
    assert a.prepared is not None
    joints = a.prepared.legs[leg]
    return [a.prepared.joints.index(joints[1]), a.prepared.joints.index(joints[2])]


def pick_leg(a: LogAnalysis) -> str:
    """The leg whose early-swing τ̂ without re-zeroing is largest (see the module docstring)."""
    p = a.prepared
    assert p is not None and a.performance is not None
    start = a.performance.walking_from_s
    best, best_value = next(iter(p.legs)), -1.0
    for leg in p.legs:
        tau = p.tau["none"][:, _cols(a, leg)]
        peaks = []
        for lo in p.phases.legs[leg].lift_off_s:
            if lo >= start:
                i, j = np.searchsorted(p.t, [lo, lo + p.window_s])
                if j > i:
                    peaks.append(float(np.nanmax(np.abs(tau[i:j]))))
        value = float(np.median(peaks)) if peaks else 0.0
        if value > best_value:
            best, best_value = leg, value
    return best


def period_s(a: LogAnalysis, leg: str) -> float:
    """The leg's gait period: the median time between its planned lift-offs (s)."""
    assert a.prepared is not None
    lifts = a.prepared.phases.legs[leg].lift_off_s
    return float(np.median(np.diff(lifts))) if len(lifts) > 1 else 0.54


def _first_lift_after(a: LogAnalysis, leg: str, t_s: float) -> float:
    assert a.prepared is not None
    lifts = a.prepared.phases.legs[leg].lift_off_s
    later = lifts[lifts >= t_s]
    return float(later[0]) if len(later) else float(lifts[0]) if len(lifts) else 0.0


def pick_weak(analyses: Sequence[LogAnalysis]) -> tuple[LogAnalysis, str, float] | None:
    """The weak-obstacle log, leg and first contact time (s), or None."""
    for a in _walking(analyses):
        obstacles = obstacles_of(a.log) or []
        contact = a.log.stream("truth_contact")
        if not any(ob["kind"] == WEAK_KIND for ob in obstacles) or contact is None:
            continue
        flags = np.asarray(contact.fields["contact"], dtype=bool)
        hits = [(float(contact.t[np.argmax(flags[:, k])]), leg)
                for k, leg in enumerate(contact.columns) if flags[:, k].any()]
        if hits:
            t_c, leg = min(hits)
            return a, leg, t_c
    return None


def _panel(a: LogAnalysis, leg: str, policy: str, start: float, length: float,
           threshold: float, label: str) -> tuple[DataTable, DataTable]:
    """The samples and the markers of one panel."""
    p = a.prepared
    assert p is not None
    i, j = np.searchsorted(p.t, [start, start + length])
    t = p.t[i:j]
    cols = _cols(a, leg)
    tau = p.tau[policy][i:j][:, cols]
    truth = None if p.truth_tau is None else p.truth_tau[policy][i:j][:, cols]
    stance = p.phases.legs[leg].stance_at(t)
    samples = DataTable(["panel", "log", "leg", "policy", "t_s", "stance", "hip_nm", "knee_nm",
                         "truth_hip_nm", "truth_knee_nm"])
    for k in range(len(t)):
        samples.rows.append([label, a.name, leg, policy, round(float(t[k]), 6), bool(stance[k]),
                             float(tau[k, 0]), float(tau[k, 1]),
                             None if truth is None else float(truth[k, 0]),
                             None if truth is None else float(truth[k, 1])])
    markers = DataTable(["panel", "log", "leg", "marker", "joint", "t_s", "t_end_s",
                         "value_nm"])
    end = start + length
    for e in a.events[policy].events:
        if e.leg == leg and e.t_trigger is not None and start <= e.t_trigger < end:
            k = int(np.searchsorted(p.t, e.t_trigger))
            value = float(p.tau[policy][min(k, len(p.t) - 1), cols[JOINTS.index(str(e.joint))]])
            markers.rows.append([label, a.name, leg, "offline trigger", e.joint,
                                 e.t_trigger, None, value])
    for lo, hi in a.retractions.get(leg, []):
        if hi > start and lo < end:
            markers.rows.append([label, a.name, leg, "logged retraction", None, lo, hi, None])
    contact = a.log.stream("truth_contact")
    if contact is not None and leg in contact.columns:
        flags = np.asarray(contact.fields["contact"], dtype=bool)[:, contact.columns.index(leg)]
        for lo, hi in runs(np.asarray(contact.t, dtype=float), flags):
            if hi >= start and lo < end:
                markers.rows.append([label, a.name, leg, "truth contact", None, lo, hi, None])
    return samples, markers


def _draw(ax: Axes, samples: DataTable, markers: DataTable, threshold: float, title: str,
          floor_nm: float) -> None:
    rows = samples.records()
    t = np.array([r["t_s"] for r in rows])
    stance = np.array([r["stance"] for r in rows], dtype=bool)
    for k, (a, b) in enumerate(runs(t, stance)):
        ax.axvspan(a, b, color=STANCE_COLOR, lw=0, label=None if k else "planned stance")
    for joint in JOINTS:
        ax.plot(t, [r[f"{joint}_nm"] for r in rows], color=JOINT_COLORS[joint],
                label=f"{joint} τ̂")
        truth = [r[f"truth_{joint}_nm"] for r in rows]
        if truth and truth[0] is not None:
            ax.plot(t, truth, color=JOINT_COLORS[joint], linestyle=(0, (4, 2)), linewidth=1.0,
                    label=f"{joint} truth (filtered)")
    ax.axhline(threshold, **THRESHOLD_STYLE, label=f"threshold {threshold:g} Nm")
    bands = {"logged retraction": (0.93, 1.0, RETRACTION_COLOR),
             "truth contact": (0.0, 0.07, "k")}
    shown = set()
    for m in markers.records():
        kind = m["marker"]
        if kind == "offline trigger":
            ax.plot(m["t_s"], m["value_nm"], marker="v", color="k", markersize=7,
                    linestyle="none", label=None if kind in shown else kind)
        else:
            lo, hi, color = bands[kind]
            ax.axvspan(max(m["t_s"], t[0]), min(m["t_end_s"], t[-1]) + 0.002, ymin=lo,
                       ymax=hi, color=color, alpha=0.7, lw=0,
                       label=None if kind in shown else kind)
        shown.add(kind)
    ax.set_xlim(t[0], t[-1])
    swing = [max(r["hip_nm"], r["knee_nm"]) for r in rows if not r["stance"]]
    ax.set_ylim(floor_nm, max(1.6 * threshold, *(v + 0.4 for v in swing)))
    ax.set_ylabel("τ̂ (Nm, obstruction +)")
    ax.set_title(title, loc="left")


CAPTION = ("Hip and knee τ̂ of one leg (observer convention: an obstacle ahead pushes "
           "positive) under the three reset rules, and a weak obstacle. Grey: planned stance. "
           "The axes stop below at −4 Nm (−1.5 Nm in the weak-obstacle panel): the stance "
           "torques continue beyond. Dashed: the obstacle truth through the observer's filter "
           "with the panel's resets; black band at the bottom: the truth's obstacle contact on "
           "that leg; red band at the top: a retraction the controller logged. Chosen: the "
           "first log of the bench's free scenario (else the walking log with the fewest "
           "obstructed swings); the leg whose τ̂ without re-zeroing is largest in the first "
           "30 ms of swing; the window from 0.15 s before its first lift-off after the "
           "start-up, for whole gait periods; the weak panel around the first contact with a "
           "wire.")
EARLY_S = 0.030  # the reset window: what a rule does there is what the panels compare


def panel_claims(samples: DataTable, threshold: float) -> dict[str, dict[str, Any]]:
    """What the caption says of each panel, from the samples drawn.

    Over the swings that start in the panel: their count; the median of each swing's largest
    |τ̂| (hip, knee) in its first 30 ms; after that, how many swings have τ̂ above the
    threshold and the largest τ̂ (Nm); and the largest filtered truth.
    """
    out: dict[str, dict[str, Any]] = {}
    rows = samples.records()
    for label in sorted({r["panel"] for r in rows}):
        mine = [r for r in rows if r["panel"] == label]
        t = np.array([r["t_s"] for r in mine])
        stance = np.array([r["stance"] for r in mine], dtype=bool)
        tau = np.array([[r["hip_nm"], r["knee_nm"]] for r in mine])
        truth = np.array([[r["truth_hip_nm"] or 0.0, r["truth_knee_nm"] or 0.0] for r in mine])
        lifts = np.flatnonzero(stance[:-1] & ~stance[1:]) + 1
        early, late, crossed = [], [], 0
        for k in lifts:
            stop = k + int(np.argmax(stance[k:])) if stance[k:].any() else len(t)
            head = (t >= t[k]) & (t < t[k] + EARLY_S) & ~stance
            tail = (np.arange(len(t)) >= k) & (np.arange(len(t)) < stop) & ~head
            early.append(float(np.max(np.abs(tau[head]))))
            if tail.any():
                late.append(float(np.max(tau[tail])))
                crossed += bool(np.max(tau[tail]) > threshold)
        out[label] = {"swings": len(lifts),
                      "early_median_nm": round(float(np.median(early)), 2) if early else None,
                      "crossed": crossed,
                      "late_max_nm": round(max(late), 2) if late else None,
                      "truth_max_nm": round(float(truth.max()), 2) if len(truth) else None}
    return out


def _claims_text(claims: dict[str, dict[str, Any]], threshold: float) -> str:
    names = {"a": "(a) none", "b": "(b) swing", "c": "(c) match", "d": "(d) the weak obstacle"}
    parts = []
    for label, c in claims.items():
        if not c["swings"] or c["late_max_nm"] is None:
            continue  # nothing measured: nothing claimed
        if label == "d":
            parts.append(f"{names[label]}: the filtered truth peaks at "
                         f"{c['truth_max_nm']:.2f} Nm and τ̂ crosses {threshold:g} Nm after "
                         f"the first 30 ms in {c['crossed']} of {c['swings']} swings")
            continue
        parts.append(f"{names[label]}: over its {c['swings']} swings, the largest |τ̂| in the "
                     f"first 30 ms has a median of {c['early_median_nm']:.2f} Nm; after them "
                     f"τ̂ rises to at most {c['late_max_nm']:.2f} Nm and crosses "
                     f"{threshold:g} Nm in {c['crossed']} of {c['swings']} swings")
    return "Measured on the panels: " + "; ".join(parts) + "." if parts else ""


def draw_fig6(analyses: Sequence[LogAnalysis], threshold: float, cycles: float) -> Drawn:
    """Fig. 6 (see the module docstring)."""
    drawn = Drawn("fig6", "Fig. 6 — τ̂ over gait cycles under the reset rules none, swing, "
                  "match", CAPTION)
    free = pick_free_log(analyses)
    if free is None:
        drawn.missing = "no walking log to draw"
        return drawn
    leg = pick_leg(free)
    period = period_s(free, leg)
    length = cycles * period
    assert free.performance is not None
    start = _first_lift_after(free, leg, free.performance.walking_from_s) - LEAD_S
    panels = [("a", free, leg, "none", start, FLOOR_NM,
               f"(a) no re-zeroing (reset none): {free.name}, leg {leg}"),
              ("b", free, leg, "swing", start, FLOOR_NM,
               f"(b) re-zeroed for 30 ms after lift-off (reset swing): {free.name}, leg {leg}"),
              ("c", free, leg, "match", start, FLOOR_NM,
               f"(c) p̂ = p at lift-off (reset match): {free.name}, leg {leg}")]
    weak = pick_weak(analyses)
    if weak is not None:
        wa, wleg, t_c = weak
        w_start = _first_lift_after(wa, wleg, t_c - period_s(wa, wleg)) - LEAD_S
        panels.append(("d", wa, wleg, "swing", w_start, WEAK_FLOOR_NM,
                       f"(d) weak obstacle (a wire that breaks at 3 N): {wa.name}, leg {wleg}, "
                       "reset swing"))
    samples = DataTable([])
    markers = DataTable([])
    with style():
        fig = new_figure(10.0, 2.7 * len(panels) + 0.4)
        axes = fig.subplots(len(panels), 1, squeeze=False)[:, 0]
        handles: dict[str, Any] = {}
        for ax, (label, a, pleg, policy, p_start, floor, title) in zip(axes, panels,
                                                                       strict=True):
            s, m = _panel(a, pleg, policy, p_start, length, threshold, label)
            samples.columns, markers.columns = s.columns, m.columns
            samples.rows += s.rows
            markers.rows += m.rows
            _draw(ax, s, m, threshold, title, floor)
            drawn.panels.append(title)
            for h, lab in zip(*ax.get_legend_handles_labels(), strict=True):
                handles.setdefault(lab, h)
        axes[-1].set_xlabel("t (s from the log's start)")
        fig.legend(list(handles.values()), list(handles), loc="outside lower center",
                   ncols=4)
    drawn.figure = fig
    drawn.data = {"fig6": samples, "fig6_markers": markers}
    info: dict[str, Any] = {"log": free.name, "leg": leg, "window_s": [round(start, 6),
                                                                      round(start + length, 6)],
                            "period_s": round(period, 6)}
    if weak is not None:
        info["weak"] = {"log": weak[0].name, "leg": weak[1], "first_contact_s": weak[2]}
    else:
        drawn.panels.append("(d) no log with a weak obstacle (a bench `wire` scenario)")
    claims = panel_claims(samples, threshold)
    info["claims"] = claims
    drawn.caption = f"{CAPTION} {_claims_text(claims, threshold)}"
    drawn.info = info
    return drawn

"""Fig. 8: front-leg τ̂ aligned at the first contact with each type of obstacle.

One trace per obstacle type, of the front leg (FL or FR) that touched. With the bench's truth,
the contact is the first front-leg swing that the truth calls an entanglement (its raw obstacle
torque exceeds `[events] truth_nm`, as the events count it) and whose obstacle torque through
the observer's filter (the swing policy's ideal output, after the reset window) exceeds the
threshold, so that the trace can show a crossing; t = 0 is its truth onset, and the type is
the kind of the obstacle nearest that leg's hip along the aisle then
(`mboreplay.outcome.nearest_obstacle`). Of the logs that hold a type, the one drawn is the
first (by name) run by the underbrush controller in a scenario of that type alone, else the
first run by it, else the first. A log without truth contributes its detected event classes
instead (the first front-leg event of each class, t = 0 at its onset), labelled as detected.
The swing policy's τ̂ (re-zeroed at swing start) of that leg's hip and knee is drawn from
0.05 s before to 0.35 s after, within the swing (from its lift-off to its planned touchdown),
with the threshold and the offline triggers (the events' crossings).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from mboreplay.outcome import leg_along_travel, nearest_obstacle, obstacles_of
from mboreplay.paper import REACTION_CONTROLLER
from mboreplay.report.files import DataTable
from mboreplay.report.style import KIND_COLORS, THRESHOLD_STYLE, Drawn, new_figure, style

if TYPE_CHECKING:
    from collections.abc import Sequence

    from mboreplay.events import Event
    from mboreplay.report.analysis import LogAnalysis

FRONT = ("FL", "FR")
BEFORE_S, AFTER_S = 0.05, 0.35
JOINTS = ("hip", "knee")


#: t = 0, the front leg, its lift-off and its touchdown (s)
Contact = tuple[float, str, float, float]


def first_entanglements(a: LogAnalysis, threshold: float) -> dict[str, Contact]:
    """Obstacle kind → the first front-leg entanglement with one (see the module docstring)."""
    obstacles = obstacles_of(a.log)
    out: dict[str, Contact] = {}
    if not obstacles:
        return out
    for e in a.events["swing"].events:
        if (e.leg not in FRONT or e.leg not in a.hips or e.truth_kind != "entangled"
                or e.t_truth_contact is None or _filtered_peak(a, e) <= threshold):
            continue
        x = leg_along_travel(a.log, a.hips[e.leg], np.array([e.t_truth_contact]))[0]
        k = nearest_obstacle(obstacles, float(x))
        if k is None:
            continue
        kind = str(obstacles[k]["kind"])
        if kind not in out or e.t_truth_contact < out[kind][0]:
            out[kind] = (e.t_truth_contact, e.leg, e.t_liftoff, _end(e.t_touchdown))
    return out


def _filtered_peak(a: LogAnalysis, e: Event) -> float:
    """The swing policy's filtered truth's peak on the swing's hip/knee after the window (Nm)."""
    p = a.prepared
    if p is None or p.truth_tau is None:
        return 0.0
    joints = p.legs[e.leg]
    cols = [p.joints.index(joints[1]), p.joints.index(joints[2])]
    i, j = np.searchsorted(p.t, [e.t_liftoff + p.window_s, _end(e.t_touchdown)])
    return float(p.truth_tau["swing"][i:j][:, cols].max()) if j > i else 0.0


def _end(t_touchdown: float | None) -> float:
    return float("inf") if t_touchdown is None else float(t_touchdown)


def first_events(a: LogAnalysis) -> dict[str, Contact]:
    """Detected class → the first front-leg event of that class (t = 0 at its onset)."""
    out: dict[str, Contact] = {}
    for e in a.events["swing"].events:
        if (e.leg in FRONT and e.obstructed and e.cls not in (None, "unclassified")
                and e.t_onset is not None):
            key = f"{e.cls} (detected)"
            if key not in out or e.t_onset < out[key][0]:
                out[key] = (float(e.t_onset), e.leg, e.t_liftoff, _end(e.t_touchdown))
    return out


def choose(analyses: Sequence[LogAnalysis],
           threshold: float) -> dict[str, tuple[LogAnalysis, Contact]]:
    """Obstacle type → (log, its contact), as the module docstring says."""
    found: dict[str, list[tuple[tuple[bool, bool, str], LogAnalysis, Contact]]] = {}
    for a in sorted(analyses, key=lambda a: a.name):
        if not a.walking or a.prepared is None:
            continue
        truth = a.truth
        firsts = first_entanglements(a, threshold) if truth is not None else first_events(a)
        for kind, contact in firsts.items():
            alone = truth is not None and truth["scenario"] == kind
            ours = truth is not None and truth.get("controller") == REACTION_CONTROLLER
            found.setdefault(kind, []).append(((not (alone and ours), not ours, a.name), a,
                                               contact))
    return {kind: (best[1], best[2]) for kind, items in sorted(found.items())
            for best in [min(items, key=lambda item: item[0])]}


def crossings_ms(samples: DataTable, threshold: float) -> dict[str, float | None]:
    """Per trace, when max(hip, knee) τ̂ first exceeds the threshold at t ≥ 0 (ms), or None."""
    out: dict[str, float | None] = {}
    rows = samples.records()
    for kind in dict.fromkeys(r["kind"] for r in rows):
        peak: dict[float, float] = {}
        for r in rows:
            if r["kind"] == kind and r["t_rel_s"] >= 0:
                peak[r["t_rel_s"]] = max(peak.get(r["t_rel_s"], -np.inf), r["tau_nm"])
        above = [t for t in sorted(peak) if peak[t] > threshold]
        out[kind] = 1000.0 * above[0] if above else None
    return out


def draw_fig8(analyses: Sequence[LogAnalysis], threshold: float) -> Drawn:
    """Fig. 8 (see the module docstring)."""
    drawn = Drawn("fig8", "Fig. 8 — a front leg at first contact, by obstacle type",
                  "Hip and knee τ̂ (re-zeroed at swing start) of the front leg that touched, "
                  "aligned at its first entanglement with each type of obstacle (t = 0: the "
                  "truth onset), up to its touchdown. The paper's: a rigid beam triggers at "
                  "once; a soft bungee rises slowly and triggers late; a rope stays flat "
                  "while slack, then rises sharply. Each trace is the first front-leg swing "
                  "the truth calls an entanglement with that type (raw obstacle torque above "
                  "truth_nm) whose filtered truth crosses the threshold (a log of the "
                  "underbrush reaction on that type alone first); without truth, the first "
                  "front-leg event of each detected class.")
    chosen = choose(analyses, threshold)
    if not chosen:
        drawn.missing = ("no log has a front-leg entanglement (truth) or a detected "
                         "front-leg event")
        return drawn
    samples = DataTable(["kind", "log", "t0_s", "leg", "joint", "t_rel_s", "tau_nm"])
    markers = DataTable(["kind", "log", "leg", "joint", "t_rel_s", "value_nm"])
    with style():
        fig = new_figure(10.0, 4.4)
        axes = fig.subplots(1, 2, sharey=True, squeeze=False)[0]
        for kind, (a, (t0, leg, liftoff, touchdown)) in chosen.items():
            p = a.prepared
            assert p is not None
            color = KIND_COLORS.get(kind.split(" ")[0], None)
            i, j = np.searchsorted(p.t, [max(t0 - BEFORE_S, liftoff),
                                         min(t0 + AFTER_S, touchdown)])
            joints = p.legs[leg]
            for c, joint in enumerate(JOINTS):
                col = p.joints.index(joints[c + 1])
                t_rel = p.t[i:j] - t0
                tau = p.tau["swing"][i:j, col]
                samples.rows += [[kind, a.name, round(t0, 6), leg, joint, round(float(x), 6),
                                  float(y)] for x, y in zip(t_rel, tau, strict=True)]
                ax = axes[c]
                ax.plot(t_rel, tau, color=color, label=f"{kind}: {a.name}, {leg}")
                for e in a.events["swing"].events:
                    if (e.leg == leg and e.joint == joint and e.t_trigger is not None
                            and -BEFORE_S <= e.t_trigger - t0 < AFTER_S):
                        k = min(int(np.searchsorted(p.t, e.t_trigger)), len(p.t) - 1)
                        value = float(p.tau["swing"][k, col])
                        ax.plot(e.t_trigger - t0, value, marker="o", color=color,
                                markeredgecolor="k", linestyle="none")
                        markers.rows.append([kind, a.name, leg, joint,
                                             round(e.t_trigger - t0, 6), value])
        for c, joint in enumerate(JOINTS):
            ax = axes[c]
            ax.axhline(threshold, **THRESHOLD_STYLE)
            ax.axvline(0.0, color="k", linewidth=0.8)
            ax.set_title(f"front leg {joint}", loc="left")
            ax.set_xlabel("t − first contact (s)")
            ax.set_xlim(-BEFORE_S, AFTER_S)
        axes[0].set_ylabel("τ̂ (Nm, obstruction +)")
        from matplotlib.lines import Line2D

        handles, labels = axes[0].get_legend_handles_labels()
        handles += [Line2D([], [], **THRESHOLD_STYLE),
                    Line2D([], [], marker="o", color="0.5", markeredgecolor="k",
                           linestyle="none")]
        labels += [f"threshold {threshold:g} Nm", "offline trigger"]
        fig.legend(handles, labels, loc="outside lower center", ncols=3)
    drawn.figure = fig
    drawn.data = {"fig8": samples, "fig8_markers": markers}
    crossing = crossings_ms(samples, threshold)
    drawn.caption += " Measured on these traces, τ̂ (hip or knee) first exceeds " + (
        f"{threshold:g} Nm after t = 0 at " + ", ".join(
            f"{'never' if ms is None else f'{ms:.0f} ms'} ({kind})"
            for kind, ms in crossing.items()) + ".")
    drawn.info = {kind: {"log": a.name, "t0_s": round(t0, 6), "leg": leg}
                  for kind, (a, (t0, leg, _lo, _td)) in chosen.items()}
    return drawn

"""The threshold sweep: detections and false triggers against the threshold, per reset policy.

`mboreplay.events.sweep` over the walking logs with truth: at each threshold, the share of the
entanglements (swings whose filtered obstacle truth exceeds the threshold) that were detected,
and the false triggers per 100 contact-free swings. Fig. 6's argument in numbers.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from mboreplay.report.files import DataTable
from mboreplay.report.style import POLICY_COLORS, THRESHOLD_STYLE, Drawn, new_figure, style

if TYPE_CHECKING:
    from collections.abc import Sequence

    from mboreplay.report.analysis import LogAnalysis

COLUMNS = ["threshold_nm", "policy", "entanglements", "detected", "missed",
           "contact_free_swings", "false_triggers", "false_per_100", "latency_median_s",
           "latency_p95_s", "weak_contacts"]


def sweep_rows(analyses: Sequence[LogAnalysis], thresholds: Sequence[float]) -> list[dict[str,
                                                                                          Any]]:
    """The sweep's rows over the walking logs with truth (events.sweep)."""
    from mboreplay.events import sweep

    prepared = [a.prepared for a in sorted(analyses, key=lambda a: a.name)
                if a.walking and a.prepared is not None
                and a.log.stream("truth_contact") is not None]
    return sweep([p for p in prepared if p is not None], thresholds) if prepared else []


def draw_sweep(rows: Sequence[dict[str, Any]], threshold: float, logs: Sequence[str]) -> Drawn:
    """Detected share and false triggers against the threshold, one line per policy."""
    drawn = Drawn("sweep", "Threshold sweep — detections and false triggers",
                  "Over the walking logs with truth: the share of entanglements detected "
                  "(left) and the false triggers per 100 contact-free swings (right), per "
                  "reset policy. The dashed line is the reaction's threshold.")
    table = DataTable(COLUMNS)
    for r in rows:
        table.rows.append([r["threshold_nm"], r["policy"], r["entanglements"], r["detected"],
                           r["missed"], r["contact_free_swings"], r["false_triggers"],
                           r["false_per_100"], r["latency_s"]["median"], r["latency_s"]["p95"],
                           r["weak_contacts"]])
    drawn.data = {"sweep": table}
    drawn.info = {"logs": list(logs)}
    if not rows:
        drawn.missing = "no walking log with truth (the sweep counts against the truth)"
        return drawn
    with style():
        fig = new_figure(10.0, 3.6)
        left, right = fig.subplots(1, 2)
        for policy in sorted({r["policy"] for r in rows}):
            mine = [r for r in rows if r["policy"] == policy]
            x = [r["threshold_nm"] for r in mine]
            share = [100.0 * r["detected"] / r["entanglements"] if r["entanglements"]
                     else float("nan") for r in mine]
            false = [r["false_per_100"] if r["false_per_100"] is not None else float("nan")
                     for r in mine]
            color = POLICY_COLORS.get(policy)
            left.plot(x, share, marker="o", markersize=3.5, color=color, label=f"reset {policy}")
            right.plot(x, false, marker="o", markersize=3.5, color=color,
                       label=f"reset {policy}")
        for ax in (left, right):
            ax.axvline(threshold, **THRESHOLD_STYLE)
            ax.set_xlabel("threshold (Nm)")
            ax.legend(loc="best")
        left.set_ylabel("entanglements detected (%)")
        right.set_ylabel("false triggers per 100 free swings")
        left.set_ylim(-3, 103)
    drawn.figure = fig
    return drawn

"""The page's event-class section: the confusion matrix measured on the report's own logs.

Computed where the report computes, from the logs it is given that carry the bench's truth
(a scenario of rigid, rope, soft or bungee; a bungee cord counts as soft): every detected
entanglement of the swing policy (a swing with a truth contact, triggered at or after it) is
counted by its obstacle type and its class. Logs without truth, and scenarios that mix
obstacle types, do not enter it.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from mboreplay.numbers import cell
from mboreplay.obstacle_class import (
    CLASSES,
    MEASURED,
    MIN_PRECISION,
    SCENARIO_CLASS,
    UNCLASSIFIED,
    Confusion,
    counts_in,
    precision,
)
from mboreplay.report.files import DataTable
from mboreplay.report.page import Section, bullets, para, table

if TYPE_CHECKING:
    from collections.abc import Sequence

    from mboreplay.report.analysis import LogAnalysis

COLUMNS = ["obstacle", *CLASSES, UNCLASSIFIED, "events", "recall"]
POLICY = "swing"


def confusion(walking: Sequence[LogAnalysis]) -> tuple[Confusion, list[str],
                                                     dict[str, dict[str, int]]]:
    """The confusion matrix over the logs with a single-type scenario, and the logs it used.

    Also, per class, how many of its wrong events each log gave.
    """
    m = Confusion.empty()
    used = []
    wrong: dict[str, dict[str, int]] = {c: {} for c in CLASSES}
    for a in sorted(walking, key=lambda a: a.name):
        scenario = (a.truth or {}).get("scenario")
        events = a.events.get(POLICY)
        if scenario not in SCENARIO_CLASS or events is None:
            continue
        used.append(a.name)
        for e in events.events:
            if counts_in(e):
                truth, cls = SCENARIO_CLASS[str(scenario)], e.cls or UNCLASSIFIED
                m.add(truth, cls)
                if cls in wrong and cls != truth:
                    wrong[cls][a.name] = wrong[cls].get(a.name, 0) + 1
    return m, used, wrong


def below_bar(m: Confusion, wrong: dict[str, dict[str, int]]) -> list[str]:
    """Sentences for each class these logs give right less often than the bar asks."""
    out = []
    for c in CLASSES:
        p, given = m.precision(c), m.given(c)
        if p is None or p >= MIN_PRECISION:
            continue
        right, (m_right, m_given) = m.counts[c][c], MEASURED[c]
        where = ", ".join(f"{n} in {name}" for name, n in sorted(wrong[c].items()))
        out.append(f"On these logs {c} is right {right} of {given} ({cell(p, 'ratio')}), under "
                   f"the {MIN_PRECISION:.2f} bar. It is still reported because the bar is "
                   f"applied to the bench runs that measured it, where it was right {m_right} "
                   f"of {m_given} ({cell(m_right / m_given, 'ratio')}), pooled over "
                   f"controllers: a log does not say which controller ran. The wrong ones here: "
                   f"{where}.")
    return out


def classes_section(walking: Sequence[LogAnalysis]) -> tuple[Section, DataTable,
                                                              dict[str, Any]]:
    """The section, its data table and its record (report.json)."""
    m, used, wrong = confusion(walking)
    data = DataTable(COLUMNS)
    for t in CLASSES:
        row = m.counts[t]
        data.rows.append([t, *(row[c] for c in (*CLASSES, UNCLASSIFIED)), sum(row.values()),
                          None if m.recall(t) is None else round(float(m.recall(t) or 0), 3)])
    data.rows.append(["precision", *(None if m.precision(c) is None else
                                     round(float(m.precision(c) or 0), 3) for c in CLASSES),
                      None, None, None])
    sec = Section("classes", "Event classes — measured against the obstacle type")
    sec.parts.append(para(
        "Each detected entanglement of the swing policy (a swing with a truth obstacle "
        "contact, triggered at or after it) on the logs whose bench scenario is one obstacle "
        "type, by that type (rows; a bungee cord counts as soft) and by the class the events "
        "gave it (columns). The class is read from the torque recovered from the un-reset "
        "estimate (the none policy's τ̂ + τ̂′/K_O, smoothed over 16 ms), which runs on through "
        "the reset window: rigid when the knee keeps 8 Nm or more, or the hip pushes back 7 "
        "Nm or more, on a leg that barely moves (a beam stops the leg; a bungee gives ~4 Nm), "
        "or on a short steep impact, with the knee loaded as in stance when the hip leads it "
        "(mboreplay/obstacle_class.py). A class whose precision, "
        f"measured on fresh bench runs, is under {MIN_PRECISION:.2f} is reported as "
        "unclassified."))
    if not used:
        sec.parts.append(para("No log here has a single-type bench scenario (rigid, rope, soft "
                              "or bungee): nothing to measure the classes against.", "note"))
    def unit(row: int, col: int) -> str:
        if col == 0:
            return "text"
        return "ratio" if row == len(CLASSES) or col == len(COLUMNS) - 1 else "count"

    shown = [[cell(v, unit(i, j)) for j, v in enumerate(r)] for i, r in enumerate(data.rows)]
    sec.parts.append(table(["obstacle \\ class", *CLASSES, UNCLASSIFIED, "events",
                            "recall"], shown, numeric=tuple(range(1, len(COLUMNS))),
                           row_classes=[None] * len(CLASSES) + ["total"]))
    sec.parts.extend(para(text, "note") for text in below_bar(m, wrong))
    notes = [f"logs: {', '.join(used)}" if used else "logs: none"]
    for c in CLASSES:
        right, given = MEASURED[c]
        p = precision(c)
        verdict = ("reported" if p is not None and p >= MIN_PRECISION
                   else "reported as unclassified")
        notes.append(f"{c}: {right} of {given} right on the measured bench runs (precision "
                     f"{cell(p, 'ratio')}; mboreplay.obstacle_class.MEASURED): {verdict}")
    sec.parts.append(bullets(notes, "note"))
    record = {"policy": POLICY, "logs": used, **m.to_dict(), "wrong_by_log": wrong,
              "measured": {c: {"right": MEASURED[c][0], "given": MEASURED[c][1]}
                           for c in CLASSES}, "min_precision": MIN_PRECISION}
    return sec, data, record

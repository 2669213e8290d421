"""Tables I and II from the runs' measures, each row beside the paper's.

Table I has one row per controller (the bench's `controller`, else the log's file stem) over
the bungee-cord logs (Table I's scenario), and every walking log without truth (a robot's
own log) as a row of its own kind. Table II has the underbrush reaction's success per obstacle
type (the bench's scenario; for a log without truth, the class of its detected events: one
class, or "mixed"; a log without truth or events is left out), the paper's five types first
(the net has no sample: the bench has no net), then any other type the logs hold. A row's
values are the mean of its logs' values (each log one trial, as the paper averages its
trials); success counts only the logs that could be judged (`mboreplay.outcome`), and every
row lists its logs.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from mboreplay.paper import (
    REACTION_CONTROLLER,
    TABLE_I,
    TABLE_I_SCENARIO,
    TABLE_II,
    TABLE_II_TOTAL,
    TableIRow,
)

if TYPE_CHECKING:
    from collections.abc import Sequence

    from mboreplay.outcome import Outcome
    from mboreplay.performance import Performance

NO_TRUTH_NOTE = ("no truth: success is not judged from a robot's own log (the paper's success "
                 "is the operator's judgement)")
MEASURES = ("power_free_w", "power_obstacles_w", "speed_free_mps", "speed_obstacles_mps")
#: Decimals kept in the tables' data (W, m/s).
DECIMALS = {"power_free_w": 2, "power_obstacles_w": 2, "speed_free_mps": 4,
            "speed_obstacles_mps": 4}


@dataclass
class Run:
    """What the tables need of one walking log."""

    name: str
    stem: str
    scenario: str | None  # None: no truth
    controller: str | None
    performance: Performance | None
    outcome: Outcome | None
    classes: Counter[str] = field(default_factory=Counter)  # obstructed events per class
    variant: str | None = None  # the robot estimator's variant a bench log records

    @property
    def strategy(self) -> str:
        """Table I's row key: the controller, else the file stem."""
        return self.controller or self.stem

    @property
    def obstacle_type(self) -> str | None:
        """Table II's row key: the scenario, else the detected events' class (None: none)."""
        if self.scenario is not None:
            return self.scenario
        kinds = sorted(c for c, n in self.classes.items() if n and c != "unclassified")
        return None if not kinds else kinds[0] if len(kinds) == 1 else "mixed"


def _mean(runs: Sequence[Run], key: str) -> float | None:
    values = [getattr(r.performance, key) for r in runs if r.performance is not None]
    values = [v for v in values if v is not None]
    return round(float(np.mean(values)), DECIMALS[key]) if values else None


def _success(runs: Sequence[Run]) -> dict[str, Any]:
    outcomes = [r.outcome for r in runs if r.outcome is not None]
    judged = [o for o in outcomes if o.success is not None]
    notes = [f"{r.name}: {r.outcome.why}" for r in runs
             if r.outcome is not None and r.outcome.success is None]
    notes += [f"{r.name}: {NO_TRUTH_NOTE}" for r in runs if r.outcome is None]
    return {
        "success": f"{sum(bool(o.success) for o in judged)}/{len(judged)}" if judged else None,
        "judged": len(judged),
        "not_judged": len(runs) - len(judged),
        "cleared": (f"{sum(o.cleared for o in outcomes)}/{sum(o.total for o in outcomes)}"
                    if outcomes else None),
        "not_reached": sum(o.not_reached for o in outcomes) if outcomes else None,
        "notes": notes,
    }


def _spread(runs: Sequence[Run], key: str) -> float | None:
    """The sample standard deviation (ddof 1) over the logs; None for fewer than two."""
    values = [getattr(r.performance, key) for r in runs if r.performance is not None]
    values = [v for v in values if v is not None]
    return round(float(np.std(values, ddof=1)), DECIMALS[key]) if len(values) > 1 else None


def variant_order(names: set[str]) -> list[str]:
    """Estimator variants as tables list them: as coded first, then by how much they change."""
    return sorted(names, key=lambda v: (v != "as-coded", v.count("+"), v))


def _paper_i(row: TableIRow | None) -> dict[str, Any] | None:
    if row is None:
        return None
    return {"success": row.success, "cleared": row.cleared, "power_free_w": row.power_free_w,
            "power_obstacles_w": row.power_obstacles_w, "speed_free_mps": row.speed_free_mps,
            "speed_obstacles_mps": row.speed_obstacles_mps}


def table_i(runs: Sequence[Run]) -> list[dict[str, Any]]:
    """Table I's rows: per strategy, success, cleared, P_f, P_o, v_f, v_o and the paper's.

    Bench logs are grouped by the robot estimator's variant too (one block of rows per
    variant, as coded first; a robot's own log has none), with the spread over the logs.
    """
    chosen = [r for r in runs if r.scenario in (TABLE_I_SCENARIO, None)]
    groups: dict[tuple[str, str], list[Run]] = {}
    for r in sorted(chosen, key=lambda r: r.name):
        groups.setdefault((r.variant or "", r.strategy), []).append(r)
    variants = [*variant_order({v for v, _ in groups if v}), ""]
    order = []
    for v in variants:
        keys = {k for w, k in groups if w == v}
        order += [(v, k) for k in TABLE_I if k in keys]
        order += [(v, k) for k in sorted(keys - set(TABLE_I))]
    rows = []
    for variant, key in order:
        members = groups[(variant, key)]
        paper = TABLE_I.get(key) if members[0].scenario is not None else None
        rows.append({
            "variant": variant or None,
            "strategy": key,
            "label": paper.label if paper else key,
            "logs": [r.name for r in members],
            "split": sorted({r.performance.split for r in members if r.performance}),
            **_success(members),
            **{k: _mean(members, k) for k in MEASURES},
            "spread": {k: _spread(members, k) for k in MEASURES},
            "paper": _paper_i(paper),
        })
    return rows


def table_ii(runs: Sequence[Run]) -> list[dict[str, Any]]:
    """Table II's rows: the reaction's success per obstacle type, the paper's beside it.

    The row "total" sums the paper's five types (so that it compares with the paper's 14/16);
    the other types follow the paper's, marked `in_paper` False, and when there are any a last
    row, "total, every type", sums every row. Totals are sums of the rows (`total_row`).
    """
    chosen = [r for r in runs if r.controller == REACTION_CONTROLLER or r.scenario is None]
    groups: dict[str, list[Run]] = {}
    for r in sorted(chosen, key=lambda r: r.name):
        kind = r.obstacle_type
        if kind is not None:  # a log without truth and without events met no obstacle
            groups.setdefault(kind, []).append(r)
    rows = []
    for key in [*TABLE_II, *sorted(k for k in groups if k not in TABLE_II)]:
        members = groups.get(key, [])
        rows.append({"obstacle": key, "in_paper": key in TABLE_II, "total": False,
                     "logs": [r.name for r in members],
                     **(_success(members) if members else
                        {"success": None, "judged": 0, "not_judged": 0, "cleared": None,
                         "not_reached": None,
                         "notes": ["no log" + (" (the bench has no net)" if key == "net"
                                               else "")]}),
                     "paper": TABLE_II.get(key)})
    paper_rows = [r for r in rows if r["in_paper"]]
    rows.append(total_row(paper_rows, "total", TABLE_II_TOTAL))
    if len(paper_rows) < len(rows) - 1:  # types the paper's table has not: a total of all
        rows.append(total_row(rows[:-1], "total, every type", None))
    return rows


def _fraction_sum(cells: Sequence[str | None]) -> str | None:
    """"k/n" cells summed ("3/4" + "2/2" → "5/6"); None when no cell has a value."""
    given = [c for c in cells if c]
    if not given:
        return None
    k = sum(int(c.split("/")[0]) for c in given)
    n = sum(int(c.split("/")[1]) for c in given)
    return f"{k}/{n}"


def total_row(rows: Sequence[dict[str, Any]], name: str, paper: str | None) -> dict[str, Any]:
    """A total of Table II rows: every count and "k/n" the sum of the rows' own values.

    `success` sums the judged logs' wins and counts, `cleared` the obstacles cleared and met,
    `not_reached` the obstacles the logs never reached; so the total adds up to its rows.
    """
    reached = [r["not_reached"] for r in rows if r["not_reached"] is not None]
    return {"obstacle": name, "in_paper": paper is not None, "total": True,
            "logs": [n for r in rows for n in r["logs"]],
            "success": _fraction_sum([r["success"] for r in rows]),
            "judged": sum(r["judged"] for r in rows),
            "not_judged": sum(r["not_judged"] for r in rows),
            "cleared": _fraction_sum([r["cleared"] for r in rows]),
            "not_reached": sum(reached) if reached else None, "notes": [], "paper": paper}


def runs_table(runs: Sequence[Run]) -> list[dict[str, Any]]:
    """One row per walking log: its scenario, controller, judgement and measures."""
    out = []
    for r in sorted(runs, key=lambda r: r.name):
        o, p = r.outcome, r.performance
        out.append({
            "log": r.name, "scenario": r.scenario, "controller": r.controller,
            "success": None if o is None else o.success,
            "why": NO_TRUTH_NOTE if o is None else o.why,
            "cleared": None if o is None else f"{o.cleared}/{o.total}",
            "obstacles": None if o is None else "; ".join(
                f"{s.name} at {s.x_m:g} m: {s.status}" for s in o.obstacles),
            "distance_m": None if o is None else o.distance_m,
            "stopped": None if o is None else o.stopped,
            "split": None if p is None else p.split,
            "walking_from_s": None if p is None else p.walking_from_s,
            "free_s": None if p is None else p.free_s,
            "obstacles_s": None if p is None else p.obstacles_s,
            "power_note": None if p is None else p.power_note,
            **{k: None if p is None or getattr(p, k) is None
               else round(float(getattr(p, k)), DECIMALS[k]) for k in MEASURES},
        })
    return out

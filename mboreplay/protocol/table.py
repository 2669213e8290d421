"""Table I (and Table II) per estimator variant, from the protocol's run records.

Per variant and strategy: successes and cords cleared over the seeds, and P_f, P_o (W), v_f,
v_o (m/s) as the mean over the seeds with their spread (the sample standard deviation, ddof 1;
None for one seed) and each seed's value; the paper's row beside it; every failed run with its
cause. Success counts the runs that can be judged: a run that ends before it has passed an
obstacle (not a failure to clear it) is counted in `not_judged` instead. The measures are the
bench's (mboreplay.sim.run.summarize: electrical power at the physics' 2 kHz, the torso's true
speed, free and near-obstacle split by the truth contact).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from mboreplay.paper import TABLE_I, TABLE_I_SCENARIO, TABLE_II

MEASURES = ("power_free_w", "power_obstacles_w", "speed_free_mps", "speed_obstacles_mps")
#: Decimals kept (W, m/s): the seeds' spread is several W and a few cm/s.
DECIMALS = {"power_free_w": 1, "power_obstacles_w": 1, "speed_free_mps": 3,
            "speed_obstacles_mps": 3}


def _stats(values: list[float | None], decimals: int) -> dict[str, Any]:
    vals = [float(v) for v in values if v is not None]
    mean = round(float(np.mean(vals)), decimals) if vals else None
    spread = round(float(np.std(vals, ddof=1)), decimals) if len(vals) > 1 else None
    return {"mean": mean, "spread": spread, "seeds": values}


def judged(summary: dict[str, Any]) -> bool:
    """Whether a run can be judged (not one whose time ran out before it passed an obstacle).

    That is the bench's "not a failure to clear"; the report leaves such a log not judged too.
    """
    return bool(summary["success"]) or not str(summary["why"]).startswith("not a failure")


def _row(records: list[dict[str, Any]]) -> dict[str, Any]:
    sums = [r["summary"] for r in records]
    ok = [s for s in sums if judged(s)]
    return {
        "runs": len(records),
        "seeds": [r["trial"]["seed"] for r in records],
        "success": f"{sum(bool(s['success']) for s in ok)}/{len(ok)}",
        "not_judged": len(sums) - len(ok),
        "cleared": (f"{sum(s['obstacles']['cleared'] for s in sums)}/"
                    f"{sum(s['obstacles']['total'] for s in sums)}"),
        **{k: _stats([s[k] for s in sums], DECIMALS[k]) for k in MEASURES},
        # obstructed swings over the seeds, and those τ̂ found (in time for a retraction)
        "detection": {k: sum(int((r.get("detection") or {}).get(k) or 0) for r in records)
                      for k in ("obstructed", "detected", "in_time")},
        "failed": [{"log": r["log"], "why": (r.get("cause") or {}).get("why")
                    or r["summary"]["why"]} for r in records if not r["summary"]["success"]],
        "logs": [r["log"] for r in records],
    }


def protocol_tables(records: list[dict[str, Any]], variants: list[str]) -> dict[str, Any]:
    """{"table_i": [...], "table_ii": [...]}: one block per variant, in `variants`' order."""
    by: dict[tuple[str, str, str], list[dict[str, Any]]] = {}
    for r in sorted(records, key=lambda r: r["trial"]["seed"]):
        t = r["trial"]
        by.setdefault((t["variant"], t["scenario"], t["strategy"]), []).append(r)
    table_i, table_ii = [], []
    for v in variants:
        rows = []
        for s in TABLE_I:
            members = by.get((v, TABLE_I_SCENARIO, s))
            if members:
                p = TABLE_I[s]
                rows.append({"strategy": s, "label": p.label, **_row(members),
                             "paper": {"success": p.success, "cleared": p.cleared,
                                       "power_free_w": p.power_free_w,
                                       "power_obstacles_w": p.power_obstacles_w,
                                       "speed_free_mps": p.speed_free_mps,
                                       "speed_obstacles_mps": p.speed_obstacles_mps}})
        if rows:
            table_i.append({"variant": v, "rows": rows})
        rows = []
        for sc, paper in TABLE_II.items():
            members = by.get((v, sc, "underbrush"))
            if members:
                rows.append({"obstacle": sc, **_row(members), "paper": paper})
        if rows:
            table_ii.append({"variant": v, "rows": rows})
    return {"table_i": table_i, "table_ii": table_ii}

"""Measure the event classes on fresh bench runs: the confusion matrix against the obstacle type.

    python tests/measure_classes.py --seeds 3 4 5 [--duration 8] [--controllers underbrush default]
    python tests/measure_classes.py --seeds 3 4 5 --keep DIR   (simulate into DIR, reuse logs there)
    python tests/measure_classes.py LOG ...      (bench logs already made)

Simulates rigid, rope, soft and bungee (a bungee cord counts as soft) for each controller and
seed (truth seed = seed + 1; logs/ ships seed 0, truth seed 1), replays each log as the report
does (the model's own parameters, exact preset, swing policy, 2 Nm; the classes are read from
the un-reset `none` estimate, replayed with it), and prints JSON on stdout: the confusion matrix
of the reported classes over the detected entanglements, `candidates`, that of the rule before
the measured-precision gate (what mboreplay.obstacle_class.MEASURED records), and
`entanglements`, every truth-entangled swing per obstacle type (detected or not). The tables go
to stderr.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

SCENARIOS = ("rigid", "rope", "soft", "bungee")
THRESHOLD_NM = 2.0  # the reaction's tau_contact_start (DOMAIN §4)


def _simulate(job: tuple[str, str, int, float, str]) -> str:
    from mboreplay.sim.run import RunOptions, simulate

    scenario, controller, seed, duration, out = job
    simulate(RunOptions(scenario, controller, duration_s=duration, seed=seed,
                        truth_seed=seed + 1), Path(out), "bag")
    return out


def measure(paths: list[Path]) -> dict[str, object]:
    """The confusion matrices (reported classes and candidates) over bench logs."""
    from mboreplay.events import prepare
    from mboreplay.ingest import ingest
    from mboreplay.obstacle_class import SCENARIO_CLASS, Confusion, counts_in, event_candidate

    reported, candidates = Confusion.empty(), Confusion.empty()
    entanglements = dict.fromkeys(SCENARIO_CLASS.values(), 0)
    logs = []
    for path in paths:
        log = ingest(path)
        scenario = (log.meta.truth_params or {}).get("scenario")
        if scenario not in SCENARIO_CLASS:
            continue
        truth = SCENARIO_CLASS[scenario]
        ev = prepare(log, policies=("swing",)).events("swing", THRESHOLD_NM, ("hip", "knee"))
        n = 0
        entanglements[truth] += int((ev.truth or {}).get("entanglements", 0))
        for e in ev.events:
            if counts_in(e):
                n += 1
                reported.add(truth, e.cls or "unclassified")
                candidates.add(truth, event_candidate(e) or "unclassified")
        logs.append({"log": path.name, "scenario": scenario,
                     "controller": log.meta.truth_params.get("controller"), "events": n})
    return {"logs": logs, "reported": reported.to_dict(), "candidates": candidates.to_dict(),
            "entanglements": entanglements}


def _table(name: str, m: dict[str, object]) -> str:
    from mboreplay.obstacle_class import CLASSES, UNCLASSIFIED

    cols = (*CLASSES, UNCLASSIFIED)
    counts = m["counts"]
    assert isinstance(counts, dict)
    lines = [f"{name}: truth \\ class  " + "  ".join(f"{c:>12}" for c in cols) + "   recall"]
    recall, prec = m["recall"], m["precision"]
    assert isinstance(recall, dict) and isinstance(prec, dict)
    for t in CLASSES:
        r = recall[t]
        lines.append(f"{t:>24}  " + "  ".join(f"{counts[t][c]:>12d}" for c in cols)
                     + ("      —" if r is None else f"   {r:6.3f}"))
    lines.append(f"{'precision':>24}  " + "  ".join(
        f"{'—' if prec.get(c) is None else format(prec[c], '.3f'):>12}" for c in CLASSES))
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("logs", nargs="*", type=Path)
    parser.add_argument("--seeds", nargs="*", type=int, default=[3, 4, 5])
    parser.add_argument("--duration", type=float, default=8.0)
    parser.add_argument("--controllers", nargs="*", default=["underbrush", "default"])
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--keep", type=Path, default=None,
                        help="simulate into DIR and keep the logs (a log already there is reused)")
    args = parser.parse_args()
    paths = list(args.logs)
    with tempfile.TemporaryDirectory() as tmp:
        if not paths:
            out_dir = args.keep if args.keep is not None else Path(tmp)
            out_dir.mkdir(parents=True, exist_ok=True)
            jobs = [(s, c, seed, args.duration, str(out_dir / f"{s}-{c}-{seed}.bag"))
                    for c in args.controllers for seed in args.seeds for s in SCENARIOS]
            todo = [j for j in jobs if not Path(j[4]).exists()]
            with ProcessPoolExecutor(args.workers) as pool:
                list(pool.map(_simulate, todo))
            paths = [Path(j[4]) for j in jobs]
        result = measure(paths)
    for name in ("reported", "candidates"):
        m = result[name]
        assert isinstance(m, dict)
        print(_table(name, m), file=sys.stderr)
    ent = result["entanglements"]
    assert isinstance(ent, dict)
    print("entanglements (detected or not): " + ", ".join(f"{k} {v}" for k, v in ent.items()),
          file=sys.stderr)
    print(json.dumps(result, sort_keys=True))


if __name__ == "__main__":
    main()

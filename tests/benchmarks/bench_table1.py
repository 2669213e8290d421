"""Table I on the bench: four bungee cords, each strategy over several seeds.

Run: python tests/benchmarks/bench_table1.py [--seeds 3] [--duration 14] [--jobs 2] [--tiny]
Prints the simulated table beside the paper's (DOMAIN.md §5) and checks the ordering the
issue asks for, then the wall time and the peak memory (this process's and the largest
worker's). Slow (about a minute per run per core), so it is a benchmark, not a test.

`--tiny` (the suite's run, a few seconds): one seed of 1.6 s per strategy, so that the free
power and speed have 0.1 s of walking after the 1.5 s start-up; no cord is reached that soon, so
the checks are printed as not judged.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from mboreplay.sim.run import RunOptions, simulate

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the checkout, for tests.*

from tests.benchmarks.peak_memory import peak_memory_line

STRATEGIES = ("default", "high-step", "knee-forward", "always-retract", "underbrush")
#: success, cleared, P_f W, P_o W, v_f m/s, v_o m/s (DOMAIN.md §5)
PAPER = {
    "default": ("0/3", "0/12", 87, 133, 0.49, 0.0),
    "high-step": ("0/3", "2/12", 126, 191, 0.46, 0.0),
    "knee-forward": ("0/3", "6/12", 94, 106, 0.43, 0.0),
    "always-retract": ("3/3", "12/12", 170, 173, 0.41, 0.42),
    "underbrush": ("3/3", "12/12", 87, 157, 0.35, 0.17),
}


def _run(job: tuple[str, int, float, str]) -> tuple[str, dict[str, Any]]:
    controller, seed, duration, tmp = job
    opts = RunOptions("bungee", controller, duration_s=duration, seed=seed, truth_seed=seed + 1)
    return controller, simulate(opts, Path(tmp) / f"{controller}-{seed}.bag")


def _mean(rows: list[dict[str, Any]], key: str) -> float:
    values = [r[key] for r in rows if r[key] is not None]
    return float(np.mean(values)) if values else float("nan")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--duration", type=float, default=14.0)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--tiny", action="store_true",
                        help="a run of a few seconds: --seeds 1 --duration 1.6 (explicit sizes "
                             "still win); the checks are not judged")
    if parser.parse_known_args()[0].tiny:
        parser.set_defaults(seeds=1, duration=1.6)
    args = parser.parse_args()
    start = time.perf_counter()
    results: dict[str, list[dict[str, Any]]] = {s: [] for s in STRATEGIES}
    with tempfile.TemporaryDirectory() as tmp, ProcessPoolExecutor(args.jobs) as pool:
        jobs = [(s, seed, args.duration, tmp) for s in STRATEGIES for seed in range(args.seeds)]
        for controller, summary in pool.map(_run, jobs):
            results[controller].append(summary)
    print(
        f"{'strategy':<16}{'success':>9}{'cleared':>9}{'P_f W':>8}{'P_o W':>8}{'v_f':>7}"
        f"{'v_o':>7}   | paper: success cleared P_f P_o v_f v_o"
    )
    for s in STRATEGIES:
        rows = results[s]
        ok = sum(r["success"] for r in rows)
        n_cleared = sum(r["obstacles"]["cleared"] for r in rows)
        total = sum(r["obstacles"]["total"] for r in rows)
        print(
            f"{s:<16}{f'{ok}/{len(rows)}':>9}{f'{n_cleared}/{total}':>9}"
            f"{_mean(rows, 'power_free_w'):>8.0f}{_mean(rows, 'power_obstacles_w'):>8.0f}"
            f"{_mean(rows, 'speed_free_mps'):>7.2f}{_mean(rows, 'speed_obstacles_mps'):>7.2f}"
            f"   | {' '.join(str(v) for v in PAPER[s])}"
        )
    d, u = results["default"], results["underbrush"]
    a, h = results["always-retract"], results["high-step"]

    def cleared(rows: list[dict[str, Any]]) -> int:
        return sum(r["obstacles"]["cleared"] for r in rows)

    checks = {
        "default gets stuck and clears fewer cords than underbrush": all(
            r["stuck_at_s"] is not None for r in d
        )
        and cleared(d) < cleared(u),
        "underbrush clears all 4 in every run": all(r["obstacles"]["cleared"] == 4 for r in u),
        "always-retract clears them, at a free power clearly above default's": all(
            r["obstacles"]["cleared"] == 4 for r in a
        )
        and _mean(a, "power_free_w") > 1.2 * _mean(d, "power_free_w"),
        "high-step costs more power than default when free": _mean(h, "power_free_w")
        > _mean(d, "power_free_w"),
    }
    for text, holds in checks.items():
        print(f"{'NOT JUDGED (--tiny)' if args.tiny else 'HOLDS' if holds else 'FAILS'}: {text}")
    print(f"{len(jobs)} runs of {args.duration:g} s in {time.perf_counter() - start:.1f} s "
          f"with {args.jobs} workers")
    print(peak_memory_line(children="the pool's workers"))


if __name__ == "__main__":
    main()

"""Benchmark: `mboreplay report` over 6 bench logs of 10 s each (issue 12).

    python tests/benchmarks/bench_report.py [--logs DIR] [--repeats 2]

The logs (bungee with the underbrush reaction and with the default controller, rigid, soft,
rope, free; 10 s each) are simulated once into DIR (default ~/.cache/mboreplay-bench/report)
and reused. It times, in the same run, the whole report twice: cold (decoding every log, an
empty ingest cache) and warm (the logs decoded before, as on a second run), with the stages:
reading, the per-log analysis (replay, events, check, measures) and the rest (tables, figures,
files). Target (printed, never asserted): the cold report ≤ 30 s; ratio = time / target.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from mboreplay.sim.run import RunOptions, simulate

TARGET_S = 30.0
RUNS = {
    "bungee_underbrush.bag": ("bungee", "underbrush"),
    "bungee_default.bag": ("bungee", "default"),
    "rigid.bag": ("rigid", "underbrush"),
    "soft.bag": ("soft", "underbrush"),
    "rope.bag": ("rope", "underbrush"),
    "free.bag": ("free", "default"),
}


def make_logs(directory: Path, duration_s: float = 10.0) -> None:
    """Simulate the runs that are not there yet."""
    directory.mkdir(parents=True, exist_ok=True)
    for name, (scenario, controller) in RUNS.items():
        if not (directory / name).is_file():
            print(f"simulating {name} ({duration_s:g} s) …", flush=True)
            simulate(RunOptions(scenario, controller, duration_s=duration_s), directory / name)


def one_report(logs: Path, out: Path) -> dict[str, float]:
    """A report over `logs`, its wall time and the time per stage (s)."""
    from mboreplay.ingest import ingest
    from mboreplay.report.build import BuildOptions, build_report

    reading = 0.0
    marks: list[float] = []

    def read(path: Path) -> object:
        nonlocal reading
        t0 = time.perf_counter()
        log = ingest(path)
        reading += time.perf_counter() - t0
        return log

    t0 = time.perf_counter()
    build_report([logs], out, read, BuildOptions(), step=lambda _n: marks.append(
        time.perf_counter()))
    total = time.perf_counter() - t0
    per_logs = marks[-1] - t0
    return {"total": total, "reading": reading, "analysis": per_logs - reading,
            "tables, figures, files": total - per_logs}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--logs", type=Path,
                        default=Path.home() / ".cache" / "mboreplay-bench" / "report")
    parser.add_argument("--repeats", type=int, default=2, help="warm runs (best is shown)")
    args = parser.parse_args()
    make_logs(args.logs)
    with tempfile.TemporaryDirectory() as tmp:
        os.environ["MBOREPLAY_CACHE_DIR"] = str(Path(tmp) / "cache")
        cold = one_report(args.logs, Path(tmp) / "cold")
        warm = min((one_report(args.logs, Path(tmp) / "warm") for _ in range(args.repeats)),
                   key=lambda r: r["total"])
    print(f"report over {len(RUNS)} logs of 10 s (target ≤ {TARGET_S:g} s, cold)")
    for label, r in (("cold (decoding every log)", cold), ("warm (ingest cache)", warm)):
        stages = ", ".join(f"{k} {v:.2f} s" for k, v in r.items() if k != "total")
        print(f"  {label:28s} {r['total']:6.2f} s  ratio {r['total'] / TARGET_S:.3f}  "
              f"({stages})")


if __name__ == "__main__":
    main()

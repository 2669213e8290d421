"""Benchmark: `mboreplay report` over 6 bench logs of 10 s each (issue 12).

    python tests/benchmarks/bench_report.py [--logs DIR] [--repeats 2] [--shipped NAME,...]
                                            [--tiny]

The logs (bungee with the underbrush reaction and with the default controller, rigid, soft,
rope, free; 10 s each) are simulated once into DIR (default ~/.cache/mboreplay-bench/report)
and reused; `--shipped` takes the named logs of logs/ instead. It times, in the same run, the
whole report twice: cold (decoding every log, an empty ingest cache) and warm (the logs decoded
before, as on a second run), with the stages: reading, the per-log analysis (replay, events,
check, measures) and the rest (tables, figures, files). Target (printed, never asserted): the
cold report over the 6 simulated logs ≤ 30 s; ratio = time / target. It ends with the
process's peak memory.

`--tiny` (the suite's run, a few seconds): two shipped logs (high_step.bag 5 s, rope.bag
5.5 s), nothing simulated, one warm run; the target is not judged (it is set for the 6 logs).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

from mboreplay.sim.run import RunOptions, simulate

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the checkout, for tests.*

from tests.benchmarks.peak_memory import peak_memory_line

TARGET_S = 30.0
SHIPPED = Path(__file__).resolve().parents[2] / "logs"
RUNS = {
    "bungee_underbrush.bag": ("bungee", "underbrush"),
    "bungee_default.bag": ("bungee", "default"),
    "rigid.bag": ("rigid", "underbrush"),
    "soft.bag": ("soft", "underbrush"),
    "rope.bag": ("rope", "underbrush"),
    "free.bag": ("free", "default"),
}


def make_logs(directory: Path, duration_s: float = 10.0) -> list[Path]:
    """Simulate the runs that are not there yet; all the runs' paths."""
    directory.mkdir(parents=True, exist_ok=True)
    for name, (scenario, controller) in RUNS.items():
        if not (directory / name).is_file():
            print(f"simulating {name} ({duration_s:g} s) …", flush=True)
            simulate(RunOptions(scenario, controller, duration_s=duration_s), directory / name)
    return [directory / name for name in RUNS]


def one_report(logs: Sequence[Path], out: Path) -> dict[str, float]:
    """A report over `logs`, its wall time and the time per stage (s)."""
    from mboreplay.ingest import ingest
    from mboreplay.log import JointLog
    from mboreplay.report.build import BuildOptions, build_report

    reading = 0.0
    marks: list[float] = []

    def read(path: Path) -> JointLog:
        nonlocal reading
        t0 = time.perf_counter()
        log = ingest(path)
        reading += time.perf_counter() - t0
        return log

    t0 = time.perf_counter()
    build_report(logs, out, read, BuildOptions(), step=lambda _n: marks.append(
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
    parser.add_argument("--shipped", type=lambda text: text.split(","), default=None,
                        help="comma-separated names of logs/ to report on instead")
    parser.add_argument("--tiny", action="store_true",
                        help="a run of a few seconds: --shipped high_step.bag,rope.bag "
                             "--repeats 1 (explicit sizes still win); the target is not judged")
    if parser.parse_known_args()[0].tiny:
        parser.set_defaults(shipped=["high_step.bag", "rope.bag"], repeats=1)
    args = parser.parse_args()
    logs = (make_logs(args.logs) if args.shipped is None
            else [SHIPPED / name for name in args.shipped])
    with tempfile.TemporaryDirectory() as tmp:
        os.environ["MBOREPLAY_CACHE_DIR"] = str(Path(tmp) / "cache")
        cold = one_report(logs, Path(tmp) / "cold")
        warm = min((one_report(logs, Path(tmp) / "warm") for _ in range(args.repeats)),
                   key=lambda r: r["total"])
    what = (f"{len(RUNS)} simulated logs of 10 s" if args.shipped is None
            else f"{len(logs)} shipped logs ({', '.join(p.name for p in logs)})")
    judged = args.shipped is None and not args.tiny
    target = (f"target ≤ {TARGET_S:g} s, cold" if judged else
              f"target ≤ {TARGET_S:g} s for the cold report over the {len(RUNS)} simulated logs; "
              "not judged here")
    print(f"report over {what} ({target})")
    for label, r in (("cold (decoding every log)", cold), ("warm (ingest cache)", warm)):
        stages = ", ".join(f"{k} {v:.2f} s" for k, v in r.items() if k != "total")
        print(f"  {label:28s} {r['total']:6.2f} s  ratio {r['total'] / TARGET_S:.3f}  "
              f"({stages})")
    print(peak_memory_line())


if __name__ == "__main__":
    main()

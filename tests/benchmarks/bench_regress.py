"""Benchmark: `regress` on a corpus with 1 and 2 worker processes, cold and from the cache.

    python tests/benchmarks/bench_regress.py [--simulate 3] [--seconds 10] [--repeats 3]
                                             [--cold-repeats 2] [--dir DIR]
                                             [--shipped NAME,...] [--tiny]

The corpus is every shipped log (logs/: 13 logs, 91 s; or the --shipped ones) plus --simulate
bench runs of --seconds each (underbrush on rope, rigid, soft, ... with their own seeds),
simulated once into --dir (default: a folder under the system's temp directory, reused by
later runs). It times the work `mboreplay regress` does (mboreplay.regress.parallel.run_tasks:
read, replay, events, decisions, check, τ̂ quantiles per log; the pool's start included, the
interpreter's not):
- cold: an empty ingest cache, every log decoded (and cached);
- warm: the same again, every log loaded from the cache;
each with --workers 1 (in process, the baseline) and --workers 2 (a process pool reused across
the logs), interleaved, best of --cold-repeats (cold) and --cold-repeats × --repeats (warm).
It prints the wall times, the time per hour of log, the speed-up of 2 workers over 1 and the
load average (another process on the machine takes cores from the pool), then the peak
memory of this process (the 1-worker runs) and of the largest pool worker. Target (printed,
never asserted): a speed-up ≥ 1.8 on a 2-core machine.

`--tiny` (the suite's run, a few seconds): two shipped logs of 5 s (high_step.bag,
knee_forward.bag), none simulated, one cold and one warm run per worker count; the target is
not judged (with two short logs the pool's start and warm-up weigh too much).
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

from mboreplay.config import load_config
from mboreplay.corpus import expand
from mboreplay.regress.parallel import run_tasks
from mboreplay.regress.stages import Reading, Stages

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the checkout, for tests.*

from tests.benchmarks.peak_memory import peak_memory_line

LOGS = Path(__file__).resolve().parents[2] / "logs"
SCENARIOS = ("rope", "rigid", "soft", "mixed", "bungee", "wire")
TARGET = 1.8


def corpus(directory: Path, extra: int, seconds: float,
           shipped: list[str] | None = None) -> list[Path]:
    """The shipped logs (or those named) and `extra` simulated ones (made once in `directory`)."""
    from mboreplay.sim.run import RunOptions, simulate

    made = []
    for k in range(extra):
        directory.mkdir(parents=True, exist_ok=True)
        path = directory / f"{SCENARIOS[k % len(SCENARIOS)]}-{k}-{seconds:g}s.bag"
        if not path.is_file():
            print(f"simulating {path.name} ({seconds:g} s)", flush=True)
            simulate(RunOptions(SCENARIOS[k % len(SCENARIOS)], "underbrush", duration_s=seconds,
                                seed=k, truth_seed=k + 1), path, "bag")
        made.append(path)
    return expand([*([LOGS] if shipped is None else [LOGS / name for name in shipped]), *made])


def timed(logs: list[Path], stages: Stages, workers: int) -> tuple[float, float]:
    """Wall time of one run over the corpus and the hours of log it read; all must succeed."""
    t0 = time.perf_counter()
    outcomes = run_tasks(logs, stages, workers=workers)
    wall = time.perf_counter() - t0
    failed = [o for o in outcomes if o.error]
    if failed:
        raise SystemExit(f"{failed[0].log}: {failed[0].error}")
    return wall, sum(o.summary["duration_s"] for o in outcomes if o.summary) / 3600.0


def main() -> None:
    """Print the figures (see the module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--simulate", type=int, default=3, help="extra simulated logs")
    ap.add_argument("--seconds", type=float, default=10.0, help="length of each, s")
    ap.add_argument("--repeats", type=int, default=3, help="warm runs per cold run")
    ap.add_argument("--cold-repeats", type=int, default=2)
    ap.add_argument("--dir", type=Path,
                    default=Path(tempfile.gettempdir()) / "mboreplay-bench-regress")
    ap.add_argument("--shipped", type=lambda text: text.split(","), default=None,
                    help="comma-separated names of the shipped logs to use (default: all)")
    ap.add_argument("--tiny", action="store_true",
                    help="a run of a few seconds: --simulate 0 --shipped high_step.bag,"
                         "knee_forward.bag --cold-repeats 1 --repeats 1 (explicit sizes still "
                         "win); the target is not judged")
    if ap.parse_known_args()[0].tiny:
        ap.set_defaults(simulate=0, shipped=["high_step.bag", "knee_forward.bag"],
                        cold_repeats=1, repeats=1)
    args = ap.parse_args()
    logs = corpus(args.dir, args.simulate, args.seconds, args.shipped)
    stages = Stages.from_config(load_config(), Reading())
    load = os.getloadavg()[0]
    cold: dict[int, list[float]] = {1: [], 2: []}
    warm: dict[int, list[float]] = {1: [], 2: []}
    hours = 0.0
    # interleaved, best of each: another process on the machine slows some runs, not all
    for _ in range(args.cold_repeats):
        for workers in (1, 2):
            cache = Path(tempfile.mkdtemp(prefix="mboreplay-bench-cache-"))
            os.environ["MBOREPLAY_CACHE_DIR"] = str(cache)  # read by every ingest (and worker)
            try:
                wall, hours = timed(logs, stages, workers)
                cold[workers].append(wall)
                if workers == 2:  # the cache is full: warm runs, interleaved
                    for _ in range(args.repeats):
                        for w in (1, 2):
                            warm[w].append(timed(logs, stages, w)[0])
            finally:
                shutil.rmtree(cache, ignore_errors=True)
    print(f"{len(logs)} logs, {hours * 3600:.1f} s of log; {os.cpu_count()} cores; load "
          f"average {load:.2f} before, {os.getloadavg()[0]:.2f} after (other processes)")
    for kind, runs in (("cold", cold), ("warm", warm)):
        one, two = min(runs[1]), min(runs[2])
        print(f"{kind}: --workers 1 {one:7.2f} s ({one / hours:6.1f} s per hour of log), "
              f"--workers 2 {two:7.2f} s ({two / hours:6.1f} s per hour of log); "
              f"speed-up {one / two:.2f}x (target >= {TARGET}x"
              f"{', not judged at --tiny' if args.tiny else ''}; best of {len(runs[1])})")
    print(peak_memory_line(children="the pool's workers"))


if __name__ == "__main__":
    main()

"""Benchmark: wall time per simulated second of the bench (target ≤ 1.5 s on this machine).

Run: python tests/benchmarks/bench_sim.py [--duration S] [--tiny]
Each case writes its log to a temporary directory; the time includes the recording (and the
model's build, a fixed cost per run). It ends with the process's peak memory.

`--tiny` (the suite's run, a few seconds): every case for 0.5 s; the target is not judged
(the fixed cost per run weighs on so short a run).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

from mboreplay.sim.run import RunOptions, simulate

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the checkout, for tests.*

from tests.benchmarks.peak_memory import peak_memory_line

TARGET_S_PER_S = 1.5
CASES = (
    ("free", "default"),
    ("bungee", "default"),
    ("bungee", "underbrush"),
    ("excitation", "default"),
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--duration", type=float, default=6.0, help="simulated s per case")
    parser.add_argument("--tiny", action="store_true",
                        help="a run of a few seconds: --duration 0.5 (an explicit duration "
                             "still wins); the target is not judged")
    if parser.parse_known_args()[0].tiny:
        parser.set_defaults(duration=0.5)
    args = parser.parse_args()
    print(
        f"{'scenario':<12}{'controller':<14}{'sim s':>7}{'wall s':>9}{'wall/sim':>10}"
        f"{'vs target':>11}"
    )
    with tempfile.TemporaryDirectory() as tmp:
        for scenario, controller in CASES:
            t0 = time.perf_counter()
            simulate(
                RunOptions(scenario, controller, duration_s=args.duration),
                Path(tmp) / f"{scenario}-{controller}.bag",
            )
            wall = time.perf_counter() - t0
            ratio = wall / args.duration
            print(
                f"{scenario:<12}{controller:<14}{args.duration:>7.1f}{wall:>9.2f}{ratio:>10.2f}"
                f"{TARGET_S_PER_S / ratio:>10.2f}x"
            )
    print(
        f"target: ≤ {TARGET_S_PER_S} s of wall time per simulated second "
        "('vs target' > 1 means faster than the target)"
        + (" (not judged at --tiny)" if args.tiny else "")
    )
    print(peak_memory_line())


if __name__ == "__main__":
    main()

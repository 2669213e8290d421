"""Benchmark: wall time per simulated second of the bench (target ≤ 1.5 s on this machine).

Run: python tests/benchmarks/bench_sim.py [--duration S]
Each case writes its log to a temporary directory; the time includes the recording.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from mboreplay.sim.run import RunOptions, simulate

TARGET_S_PER_S = 1.5
CASES = (
    ("free", "default"),
    ("bungee", "default"),
    ("bungee", "underbrush"),
    ("excitation", "default"),
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--duration", type=float, default=6.0)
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
    )


if __name__ == "__main__":
    main()

"""The full damaged-log corpus (issue 15): every format × damage × seed through the real CLI.

Prints, per format and damage kind, how many runs gave exit 0 with the undamaged results
(`same`), exit 0 with a warning (`warned`), exit 2 with one line (`refused`), and anything else
(`broken`: a traceback, a hang, another exit code, memory over twice the clean run's, a changed
input or a left-over output). The target is 0 broken. Against the baseline, the undamaged
log's run of the same command: the slowest damaged run's time and the largest peak memory as a
ratio of the clean run's (the contract allows twice its memory). Then this process's peak memory
and the largest CLI run's.

    python tests/benchmarks/bench_damage.py [--seeds 12] [--commands info,replay,identify]
                                            [--formats bag,...] [--damages cut,...] [--tiny]

`--tiny` (the suite's run, a few seconds): the ROS 1 bag only, `info` only, seed 0, two kinds
of damage (cut, zeroed-span): one clean and two damaged CLI runs.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from collections import Counter, defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from tests import mutations as mut
from tests.benchmarks.peak_memory import peak_memory_line

KINDS = ("same", "warned", "refused", "broken")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=12)
    ap.add_argument("--commands", default="info,replay,identify")
    ap.add_argument("--formats", default=",".join(mut.FORMATS))
    ap.add_argument("--damages", default=",".join(d.name for d in mut.DAMAGE))
    ap.add_argument("--show", type=int, default=10, help="broken cases to print in full")
    ap.add_argument("--tiny", action="store_true",
                    help="a run of a few seconds: --seeds 1 --commands info --formats bag "
                         "--damages cut,zeroed-span (explicit sizes still win)")
    if ap.parse_known_args()[0].tiny:
        ap.set_defaults(seeds=1, commands="info", formats="bag", damages="cut,zeroed-span")
    args = ap.parse_args()
    commands = args.commands.split(",")
    damages = set(args.damages.split(","))
    unknown = damages - {d.name for d in mut.DAMAGE}
    if unknown:
        ap.error(f"unknown damage {sorted(unknown)}: choose from "
                 f"{', '.join(d.name for d in mut.DAMAGE)}")
    table: dict[tuple[str, str], Counter[str]] = defaultdict(Counter)
    broken: list[str] = []
    # the slowest and the most memory-hungry damaged run, each as a ratio of its clean run's
    worst_time, worst_rss = (0.0, ""), (0.0, "")
    start = time.perf_counter()
    n = 0
    with tempfile.TemporaryDirectory() as tmp:
        work = Path(tmp)
        clean_runs: dict[tuple[str, str], mut.Outcome] = {}
        for fmt in args.formats.split(","):
            clean = mut.write_clean(work, fmt)
            for cmd in commands:
                clean_runs[(fmt, cmd)] = mut.run(cmd, clean, work)
        for fmt, damage, seed, path in mut.corpus(work / "damaged", args.formats.split(","),
                                                  range(args.seeds)):
            if damage not in damages:
                continue
            for cmd in commands:
                outcome = mut.run(cmd, path, work)
                clean_run = clean_runs[(fmt, cmd)]
                kind = mut.classify(outcome, clean_run)
                what = f"{fmt} {damage} seed {seed} {cmd}"
                worst_time = max(worst_time, (outcome.seconds / clean_run.seconds, what))
                if clean_run.max_rss_kb:
                    worst_rss = max(worst_rss, (outcome.max_rss_kb / clean_run.max_rss_kb, what))
                table[(fmt, damage)][kind] += 1
                n += 1
                if kind == "broken":
                    tail = (outcome.stderr.strip().splitlines() or ["(no stderr)"])[-1][:160]
                    broken.append(f"{what}: exit {outcome.code}, "
                                  f"{outcome.seconds:.1f} s, {outcome.max_rss_kb} kB, "
                                  f"changed={outcome.input_changed} left={outcome.leftovers}: "
                                  f"{tail}")
            print(f"\r{n} runs, {time.perf_counter() - start:.0f} s", end="", file=sys.stderr)
    print(file=sys.stderr)
    print(f"{'format':<16} {'damage':<17} " + " ".join(f"{k:>8}" for k in KINDS))
    total: Counter[str] = Counter()
    for (fmt, damage), counts in sorted(table.items()):
        total.update(counts)
        print(f"{fmt:<16} {damage:<17} " + " ".join(f"{counts[k]:>8}" for k in KINDS))
    print(f"{'all':<16} {'':<17} " + " ".join(f"{total[k]:>8}" for k in KINDS))
    print(f"{sum(total.values())} runs on {n // max(1, len(commands))} damaged logs in "
          f"{time.perf_counter() - start:.0f} s")
    print(f"slowest damaged run: {worst_time[0]:.2f} × its clean run's time ({worst_time[1]})")
    print(f"largest peak memory of a damaged run: {worst_rss[0]:.2f} × its clean run's "
          f"({worst_rss[1]}; broken above 2 × + 64 MB)")
    print(peak_memory_line(children="the CLI runs"))
    for line in broken[: args.show]:
        print("BROKEN", line)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""The full damaged-log corpus (issue 15): every format × damage × seed through the real CLI.

Prints, per format and damage kind, how many runs gave exit 0 with the undamaged results
(`same`), exit 0 with a warning (`warned`), exit 2 with one line (`refused`), and anything else
(`broken`: a traceback, a hang, another exit code, memory over twice the clean run's, a changed
input or a left-over output). The target is 0 broken.

    python tests/benchmarks/bench_damage.py [--seeds 12] [--commands info,replay,identify]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from collections import Counter, defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import mutations as mut

KINDS = ("same", "warned", "refused", "broken")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=12)
    ap.add_argument("--commands", default="info,replay,identify")
    ap.add_argument("--formats", default=",".join(mut.FORMATS))
    ap.add_argument("--show", type=int, default=10, help="broken cases to print in full")
    args = ap.parse_args()
    commands = args.commands.split(",")
    table: dict[tuple[str, str], Counter[str]] = defaultdict(Counter)
    broken: list[str] = []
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
            for cmd in commands:
                outcome = mut.run(cmd, path, work)
                kind = mut.classify(outcome, clean_runs[(fmt, cmd)])
                table[(fmt, damage)][kind] += 1
                n += 1
                if kind == "broken":
                    tail = (outcome.stderr.strip().splitlines() or ["(no stderr)"])[-1][:160]
                    broken.append(f"{fmt} {damage} seed {seed} {cmd}: exit {outcome.code}, "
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
    for line in broken[: args.show]:
        print("BROKEN", line)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

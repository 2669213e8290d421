"""Benchmark: the threshold sweep in one pass against the per-threshold event builder.

    python tests/benchmarks/bench_sweep.py [--minutes 5] [--repeats 3] [--tiny]

The log is the shipped underbrush bungee log (logs/bungee.bag, a 10 s bench log with truth)
tiled in time to the length asked for (bench_check.tile). It is replayed once with the rules
none, swing and match; then, best of --repeats and in the same run, over the report's 15
thresholds (0.5–4 Nm in steps of 0.25):
- baseline: the old path, every swing's events built once per threshold and policy
  (`Prepared.events`, as the sweep did before: one per-swing event builder call per swing,
  threshold and policy), and counted against the truth;
- new: `mboreplay.events.sweep`, one pass per policy over all thresholds.
Both are checked to give the same detected count per row before the times are printed. It prints
both times, their ratio, the per-hour figures and the peak RSS. `--tiny`: the 10 s log once,
one repeat (a few seconds).
"""

from __future__ import annotations

import argparse
import resource
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from mboreplay.events import ENTANGLED, prepared_from, sweep
from mboreplay.ingest import ingest
from mboreplay.replay import replay
from tests.benchmarks.bench_check import LOG, best, tile

THRESHOLDS = [0.5 + 0.25 * k for k in range(15)]
POLICIES = ("none", "swing", "match")


def old_path(prepared, thresholds) -> list[int]:  # type: ignore[no-untyped-def]
    """Detected entanglements per (threshold, policy), one event build per threshold."""
    out = []
    for thr in thresholds:
        for pol in POLICIES:
            ev = prepared.events(pol, float(thr), ("hip", "knee"))
            out.append(sum(e.truth_kind == ENTANGLED and e.latency_s is not None
                           for e in ev.events))
    return out


def peak_rss_gb() -> float:
    """Peak resident set size of this process (ru_maxrss is KiB on Linux)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1e6


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=5.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--tiny", action="store_true", help="the 10 s log, once")
    args = ap.parse_args()
    base = ingest(LOG)
    times = 1 if args.tiny else max(1, round(args.minutes * 60 / base.duration_s))
    repeats = 1 if args.tiny else args.repeats
    log = tile(base, times)
    t0 = time.perf_counter()
    res = replay(log, policies=list(POLICIES))
    prepared = prepared_from(log, res, policies=POLICIES)
    t_replay = time.perf_counter() - t0
    truth = prepared.swing_truth()
    assert truth is not None
    swings = len(truth)
    print(f"log: {LOG.name} tiled to {log.duration_s / 60:.1f} min, {swings} swings, "
          f"{int((truth.kind == ENTANGLED).sum())} entangled; {len(THRESHOLDS)} thresholds × "
          f"{len(POLICIES)} policies; replay (once, not in the figures) {t_replay:.2f} s")
    t_old, old = best(repeats, lambda: old_path(prepared, THRESHOLDS))
    t_new, rows = best(repeats, lambda: sweep([prepared], THRESHOLDS))
    new = [r["detected"] for r in rows]
    if new != old:
        print(f"MISMATCH: old {old} new {new}")
        return 1
    hours = log.duration_s / 3600.0
    print(f"old: per-threshold events  {t_old:8.3f} s  ({t_old / hours:7.1f} s per hour of log; "
          f"{swings * len(THRESHOLDS) * len(POLICIES)} event-builder calls)")
    print(f"new: one-pass sweep        {t_new:8.3f} s  ({t_new / hours:7.1f} s per hour of log)")
    print(f"ratio new / old: {t_new / t_old:.3f} (speed-up {t_old / t_new:.1f}×); same detected "
          "count in every row")
    print(f"peak memory (process RSS, log and replay included): {peak_rss_gb():.2f} GB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Benchmark: `events` and `check` on a 10 min log against the replay itself (issue 11).

    python tests/benchmarks/bench_check.py [--minutes 10] [--repeats 3] [--tiny]

The log is the shipped underbrush bungee log (logs/bungee.bag, 10 s, with its plan, commands,
logged estimates and truth) tiled in time to the length asked for: every stream shifted by the
log's span, the plan's state stamps too. It times, best of --repeats, in the same run:
- the replay (`mboreplay.replay.replay`, quad-sdk preset, the robot's `swing` policy): the
  baseline;
- `check` with the logged estimates (the offline reaction on every 500 Hz control tick);
- `events` from the replayed `swing` estimate (its own replay excluded: it reuses the one above).
Target (printed, never asserted): events + check ≤ 1.5 × the replay. It ends with the
process's peak memory.

`--tiny` (the suite's run, a few seconds): the 10 s log itself (not tiled), one repeat.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import TypeVar

import numpy as np

from mboreplay.check import check, logged_estimates
from mboreplay.events import Prepared
from mboreplay.ingest import ingest
from mboreplay.log import JointLog, Stream
from mboreplay.quadsdk import JOINT_NAMES, legs_of
from mboreplay.replay import replay

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the checkout, for tests.*

from tests.benchmarks.peak_memory import peak_memory_line

T = TypeVar("T")
LOG = Path(__file__).resolve().parents[2] / "logs" / "bungee.bag"


def tile(log: JointLog, times: int) -> JointLog:
    """`log` repeated `times` times back to back (one sample period apart)."""
    span = float(log.t[-1] + np.median(np.diff(log.t)))
    span_ns = round(span * 1e9)
    shifts = np.arange(times) * span

    def cat(arrays: list[np.ndarray]) -> np.ndarray:
        return np.concatenate(arrays)

    streams = {}
    for name, s in log.streams.items():
        fields = {}
        for key, arr in s.fields.items():
            parts = [arr + k * span_ns if key == "state_ns" else arr for k in range(times)]
            fields[key] = cat(parts)
        streams[name] = Stream(cat([s.t + d for d in shifts]), fields, s.columns, s.source,
                               s.time_base)
    return JointLog(cat([log.t + d for d in shifts]), log.start_ns, log.joints,
                    cat([log.q] * times), cat([log.qd] * times), cat([log.tau] * times),
                    streams, replace(log.meta, gaps=[]))


def best(repeats: int, fn: Callable[[], T]) -> tuple[float, T]:
    """The shortest wall time of `repeats` calls (at least one), and the last call's result."""
    times = []
    for _ in range(max(1, repeats)):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return min(times), out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--tiny", action="store_true",
                    help="a run of a few seconds: --minutes 0 (the 10 s log, untiled) "
                         "--repeats 1 (explicit sizes still win)")
    if ap.parse_known_args()[0].tiny:
        ap.set_defaults(minutes=0.0, repeats=1)
    args = ap.parse_args()
    base = ingest(LOG)
    times = max(1, round(args.minutes * 60 / base.duration_s))
    log = tile(base, times)
    legs = legs_of(JOINT_NAMES)
    command = log.stream("command")
    print(f"log: {LOG.name} {f'tiled {times} times' if times > 1 else '(not tiled)'}, "
          f"{log.duration_s / 60:.1f} min "
          f"({len(log)} joint samples, {0 if command is None else len(command)} control ticks)")
    t_replay, res = best(args.repeats, lambda: replay(log, preset="quad-sdk",
                                                      policies=["swing"]))
    est = res.estimate
    if res.phases is None:
        raise SystemExit(f"{LOG}: the replay found no gait phases")
    t_check, rec = best(args.repeats, lambda: check(log, legs, logged_estimates(log, legs)))
    prepared = Prepared(log, est.t, est.joints, {k: tuple(v) for k, v in est.legs.items()},
                        res.phases, {"swing": est.tau_ext["swing"]}, None,
                        est.config.window_s, "replayed quad-sdk")
    t_events, ev = best(args.repeats, lambda: prepared.events("swing", 2.0, ("hip", "knee")))
    print(f"replay (baseline)   {t_replay:7.3f} s")
    print(f"check (logged)      {t_check:7.3f} s   agreement {rec['agreement']}")
    print(f"events (swing)      {t_events:7.3f} s   {len(ev.events)} swings")
    total = t_check + t_events
    print(f"events + check      {total:7.3f} s = {total / t_replay:.2f} × the replay "
          f"(target ≤ 1.5 ×)")
    print(peak_memory_line())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

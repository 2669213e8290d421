"""Benchmark: `mboreplay.ingest.ingest` against a plain rosbags read-and-deserialize loop.

Run it as a script (pytest does not collect it: it defines no `test_*` functions):

    python tests/benchmarks/bench_ingest.py [--messages N] [--format bag] [--tiny]

It writes one log of N `quad_msgs/msg/RobotState` messages (12 joints, 500 Hz) on
`/robot_1/state/ground_truth` into a temporary directory, then times, on that same file and in
the same run, each as the best of `--repeats` runs after one untimed warm-up read of the file:

- the baseline: `AnyReader` + `deserialize` for every message, nothing else;
- the same loop also collecting position/velocity/effort (for reference only);
- `ingest(path, use_cache=False)`: cold, no cache read or write;
- `ingest(path)` with an empty cache: cold, plus hashing the file and writing the cache entry;
- `ingest(path)` on the filled cache.

Targets (printed, never asserted): cold ingestion at least as fast as the baseline loop, and a
cache hit at least 20x faster than it. The exit code reflects correctness only: 1 when the
ingested joint arrays differ from what was written, else 0. `--tiny` (the suite's run, a few
seconds): 2000 messages, one timed run per case.
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader

from mboreplay.ingest import ingest
from mboreplay.ingest.typestore import make_store
from mboreplay.log import JointLog
from mboreplay.quadsdk import JOINT_NAMES, Builders
from mboreplay.record import FORMATS, Format, LogWriter

TOPIC = "/robot_1/state/ground_truth"
MSGTYPE = "quad_msgs/msg/RobotState"
RATE_HZ = 500
START_NS = 1_700_000_000 * 10**9
COLD_TARGET = 1.0  # cold ingestion speed / baseline speed must be at least this
CACHE_TARGET = 20.0  # baseline time / cache time must be at least this


@dataclass(frozen=True)
class Samples:
    """What the log holds: header stamps (= log times, ns) and q, qd, tau (n x 12)."""

    stamps: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    tau: np.ndarray


def make_samples(n: int, seed: int = 7) -> Samples:
    """Smooth joint motion plus noise, so no two rows agree."""
    rng = np.random.default_rng(seed)
    stamps = START_NS + np.arange(n, dtype=np.int64) * (10**9 // RATE_HZ)
    t = np.arange(n)[:, None] / RATE_HZ
    phase = rng.uniform(0, 2 * np.pi, size=(1, len(JOINT_NAMES)))
    q = 0.4 * np.sin(2 * np.pi * 2.0 * t + phase) + rng.normal(0, 1e-3, (n, len(JOINT_NAMES)))
    qd = 5.0 * np.cos(2 * np.pi * 2.0 * t + phase) + rng.normal(0, 1e-2, (n, len(JOINT_NAMES)))
    tau = rng.normal(0, 5.0, (n, len(JOINT_NAMES)))
    return Samples(stamps, q, qd, tau)


def write_log(path: Path, fmt: Format, s: Samples) -> Path:
    """Write the samples as RobotState messages, stamped and logged at the same time."""
    with LogWriter(path, fmt) as w:
        build = Builders(w.store)
        topic = w.topic(TOPIC, MSGTYPE)
        for k, ns in enumerate(s.stamps.tolist()):
            msg = build.robot_state(ns, JOINT_NAMES, s.q[k], s.qd[k], s.tau[k])
            w.write_raw(topic, ns, w.serialize(msg, MSGTYPE))
    return path


def log_files(path: Path) -> list[Path]:
    """The files a log consists of (one file, or a rosbag2 directory's files)."""
    return sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]


def warm_page_cache(path: Path) -> int:
    """Read every byte of the log once (untimed), so each timed run reads from the page cache."""
    total = 0
    for f in log_files(path):
        with f.open("rb") as fh:
            while chunk := fh.read(1 << 22):
                total += len(chunk)
    return total


def decoded_messages(path: Path, fmt: Format, store: Any) -> Iterator[Any]:
    """Every message, deserialized by rosbags, one at a time.

    AnyReader reads ROS 1 bags, rosbag2 and ROS 2 MCAP. It refuses a ROS 1-profile MCAP
    ("Profile is not ros2"), so there the raw records come from the mcap reader and rosbags'
    `deserialize_ros1` decodes them: the same per-message decode.
    """
    if fmt == "mcap-ros1":
        with path.open("rb") as fh:
            for _schema, _channel, message in make_reader(fh).iter_messages():
                yield store.deserialize_ros1(message.data, MSGTYPE)
        return
    with AnyReader([path], default_typestore=store) as r:
        for conn, _t, raw in r.messages():
            yield r.deserialize(raw, conn.msgtype)


def baseline_loop(path: Path, fmt: Format, store: Any) -> int:
    """The bare rosbags loop: read and deserialize every message."""
    count = 0
    for _msg in decoded_messages(path, fmt, store):
        count += 1
    return count


def baseline_collect(path: Path, fmt: Format, store: Any) -> int:
    """The rosbags loop, also collecting position/velocity/effort into lists (then stacked)."""
    pos: list[np.ndarray] = []
    vel: list[np.ndarray] = []
    eff: list[np.ndarray] = []
    for msg in decoded_messages(path, fmt, store):
        pos.append(msg.joints.position)
        vel.append(msg.joints.velocity)
        eff.append(msg.joints.effort)
    arrays = [np.asarray(a) for a in (pos, vel, eff)]
    return len(arrays[0])


def best_of(repeats: int, run: Callable[[], object]) -> tuple[float, object]:
    """The shortest wall time of `repeats` runs, and the last run's result."""
    best = float("inf")
    result: object = None
    for _ in range(repeats):
        t0 = time.perf_counter()
        result = run()
        best = min(best, time.perf_counter() - t0)
    return best, result


def check_log(log: JointLog, what: str, s: Samples) -> list[str]:
    """Differences between an ingested log and the written samples (empty when exact)."""
    problems = []
    if log.joints != JOINT_NAMES:
        problems.append(f"{what}: joints {log.joints}, expected {JOINT_NAMES}")
    for name, want in (("q", s.q), ("qd", s.qd), ("tau", s.tau)):
        got = getattr(log, name)
        if got.shape != want.shape or not np.array_equal(got, want):
            bad = (
                int(np.count_nonzero(np.any(got != want, axis=1)))
                if got.shape == want.shape
                else "all"
            )
            problems.append(
                f"{what}: {name} differs from what was written (shape {got.shape} vs"
                f" {want.shape}, rows differing: {bad})"
            )
    if log.start_ns != int(s.stamps[0]):
        problems.append(f"{what}: start_ns {log.start_ns}, expected {int(s.stamps[0])}")
    t_want = (s.stamps - s.stamps[0]) * 1e-9
    if log.t.shape != t_want.shape or not np.array_equal(log.t, t_want):
        problems.append(f"{what}: the time vector differs from the written stamps")
    return problems


def peak_rss_mib() -> float:
    """Peak resident set size of this process (ru_maxrss is KiB on Linux, bytes on macOS)."""
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return rss / (1 << 20) if sys.platform == "darwin" else rss / 1024


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    """Command-line options."""
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--messages", type=int, default=100_000, help="messages to write")
    parser.add_argument("--format", choices=FORMATS, default="bag", help="log format")
    parser.add_argument("--repeats", type=int, default=3, help="timed runs per case (best of)")
    parser.add_argument("--tiny", action="store_true",
                        help="a run of a few seconds: --messages 2000 --repeats 1 (explicit "
                             "sizes still win)")
    if parser.parse_known_args(argv)[0].tiny:
        parser.set_defaults(messages=2000, repeats=1)
    args = parser.parse_args(argv)
    if args.messages < 2 or args.repeats < 1:
        parser.error("--messages must be at least 2 and --repeats at least 1")
    return args


def main(argv: list[str] | None = None) -> int:
    """Write the log, run the cases, print the table; 1 when the ingested data are wrong."""
    args = parse_args(argv)
    n: int = args.messages
    fmt: Format = args.format
    store = make_store("ros1" if fmt in ("bag", "mcap-ros1") else "ros2")
    samples = make_samples(n)
    problems: list[str] = []
    with tempfile.TemporaryDirectory(prefix="bench-ingest-") as tmp:
        root = Path(tmp)
        suffix = {"bag": ".bag", "mcap-ros1": ".mcap", "mcap-ros2": ".mcap"}.get(fmt, "")
        path = root / f"robot_state{suffix}"
        print(
            f"log: {n} {MSGTYPE} messages, {len(JOINT_NAMES)} joints, {RATE_HZ} Hz,"
            f" topic {TOPIC}, format {fmt}"
        )
        t0 = time.perf_counter()
        write_log(path, fmt, samples)
        write_s = time.perf_counter() - t0
        size = sum(f.stat().st_size for f in log_files(path))
        print(
            f"written in {write_s:.1f} s ({n / write_s:,.0f} msg/s), {size / 2**20:.1f} MiB"
            " (not part of the comparison)"
        )
        warm_page_cache(path)
        print(
            f"timings: best of {args.repeats} runs each, after one untimed warm-up read of the"
            " whole file (OS page cache warm)"
        )

        base_s, count = best_of(args.repeats, lambda: baseline_loop(path, fmt, store))
        if count != n:
            problems.append(f"baseline read {count} messages, expected {n}")
        collect_s, _ = best_of(args.repeats, lambda: baseline_collect(path, fmt, store))

        cold_s, cold = best_of(args.repeats, lambda: ingest(path, use_cache=False))
        assert isinstance(cold, JointLog)
        problems += check_log(cold, "cold ingest", samples)
        if cold.meta.decoded_by_rosbags:
            print(
                f"note: {cold.meta.decoded_by_rosbags} messages were decoded by rosbags"
                " (not the columnar fast path)"
            )

        runs = iter(range(args.repeats))
        saved_env = os.environ.get("MBOREPLAY_CACHE_DIR")

        def fill_fresh_cache() -> JointLog:
            os.environ["MBOREPLAY_CACHE_DIR"] = str(root / f"cache-{next(runs)}")
            return ingest(path)

        try:
            miss_s, miss = best_of(args.repeats, fill_fresh_cache)
            assert isinstance(miss, JointLog)
            if miss.meta.cache != "miss":
                problems.append(f"empty cache: meta cache is {miss.meta.cache!r}")
            problems += check_log(miss, "cold ingest, empty cache", samples)
            hit_s, hit = best_of(args.repeats, lambda: ingest(path))
            assert isinstance(hit, JointLog)
            if hit.meta.cache != "hit":
                problems.append(f"filled cache: meta cache is {hit.meta.cache!r}")
            problems += check_log(hit, "from the cache", samples)
        finally:
            if saved_env is None:
                os.environ.pop("MBOREPLAY_CACHE_DIR", None)
            else:
                os.environ["MBOREPLAY_CACHE_DIR"] = saved_env

    reader = "mcap reader" if fmt == "mcap-ros1" else "AnyReader"
    rows = [
        (f"baseline: {reader} + deserialize", base_s),
        ("  reference: + collect pos/vel/eff", collect_s),
        ("ingest, cold (use_cache=False)", cold_s),
        ("ingest, cold, empty cache (hash+write)", miss_s),
        ("ingest, from the cache", hit_s),
    ]
    print()
    print(f"{'case':<40} {'time s':>9} {'msg/s':>14} {'vs baseline':>12}")
    for label, secs in rows:
        print(f"{label:<40} {secs:>9.4f} {n / secs:>14,.0f} {base_s / secs:>11.2f}x")
    cold_ratio = base_s / cold_s  # = (msg/s of cold ingest) / (msg/s of the baseline)
    cache_ratio = base_s / hit_s
    print()
    print(f"ingest_cold / baseline (speed ratio, msg/s over msg/s): {cold_ratio:.2f}")
    print(f"ingest_cold_empty_cache / baseline (speed ratio): {base_s / miss_s:.2f}")
    print(f"baseline_time / cache_time: {cache_ratio:.1f}")
    print(
        f"target 'cold at least as fast as the baseline loop': "
        f"{'MET' if cold_ratio >= COLD_TARGET else 'NOT MET'} ({cold_ratio:.2f}x)"
    )
    print(
        f"target 'cache at least 20x faster than the baseline loop': "
        f"{'MET' if cache_ratio >= CACHE_TARGET else 'NOT MET'} ({cache_ratio:.1f}x)"
    )
    print(f"peak RSS: {peak_rss_mib():.0f} MiB (whole process, for information)")
    if problems:
        print("\nCORRECTNESS FAILURES:", file=sys.stderr)
        for p in problems:
            print(f"  {p}", file=sys.stderr)
        return 1
    print("correctness: ingested joints, q, qd, tau and time equal what was written (exact)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

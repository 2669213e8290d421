"""Benchmark: cold ingestion of a bench log's full topic mix, in four container forms.

Run it as a script (pytest does not collect it: it defines no `test_*` functions):

    python tests/benchmarks/bench_ingest.py [--seconds 60] [--memory-seconds 300] [--tiny]

The log is `mboreplay simulate mixed` (every topic the bench records: RobotState, the 14 kB
RobotPlan at 333 Hz, commands, GRFs, the observer, ground truth), simulated once per length
and kept in `--dir` (default: the temp dir), then copied into four forms, message bytes
unchanged: an uncompressed ROS 1 bag, an LZ4 ROS 1 bag, a zstd-chunked MCAP (ROS 1 encoding)
and a rosbag2 directory with MCAP storage (CDR, converted by rosbags). `--tiny` uses a 1.5 s
synthetic Quad-SDK log instead of a simulation, to finish in seconds.

For each form, in the same run, best of `--repeats` (load average beside each), the read, the
decoding and both ingests taken in turn, round after round, so each sees the same page cache:
- `read()` of every byte of the file(s) into one reused buffer: the read limit;
- rosbags' `AnyReader` + `deserialize` of every message (for the ROS 1 MCAP, which AnyReader
  refuses, mcap's reader + `deserialize_ros1`): the per-message baseline (run once: it is slow);
- `ingest(path, use_cache=False)` and `ingest(path)` into an empty cache directory (hashing the
  file and writing the entry): cold. The page cache is warm (one untimed read first); no
  mboreplay cache is.
Printed as GB/s of the file, GB/s of decompressed chunk bytes where compressed, and as ratios
against the two baselines. Peak resident memory of a cold ingest of the `--memory-seconds` log
is measured in a fresh subprocess (Linux: VmHWM, reset through /proc/self/clear_refs), against
that interpreter's resident size before it (after a warm-up ingest of a tiny log, so lazy
imports count there) and the returned JointLog's array bytes.

Targets (printed, never asserted): uncompressed ROS 1 at least 1 GB/s on an idle machine, 25x
rosbags and within 6x a plain read; LZ4 ROS 1 and zstd MCAP at least 0.5 GB/s decompressed;
peak memory at most baseline + 1.5x the JointLog. Exit code 1 only when the forms' JointLogs
disagree (joints, q, qd, tau): the four forms hold the same messages.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np

from mboreplay.ingest import ingest
from mboreplay.log import JointLog

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the checkout, for tests.*

from tests.benchmarks.peak_memory import peak_memory_line

FORMS = ("ros1-none", "ros1-lz4", "mcap-zstd", "rosbag2-mcap")
READ_BUFFER = 16 << 20


def _files(path: Path) -> list[Path]:
    return sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]


def size_of(path: Path) -> int:
    """Bytes of the log on disk (all of a rosbag2 directory's files)."""
    return sum(f.stat().st_size for f in _files(path))


def plain_read(path: Path) -> int:
    """Every byte of the log read into one reused buffer: what the disk and page cache give."""
    buf = bytearray(READ_BUFFER)
    view = memoryview(buf)
    total = 0
    for f in _files(path):
        with f.open("rb", buffering=0) as fh:
            while n := fh.readinto(view):
                total += n
    return total


def source_log(directory: Path, seconds: float, tiny: bool) -> Path:
    """The bench's log of `seconds` (simulated once and kept), or a tiny synthetic one."""
    directory.mkdir(parents=True, exist_ok=True)
    if tiny:
        from mboreplay.sim.synthetic import write_synthetic_log

        path = directory / f"synthetic-{seconds:g}s.bag"
        if not path.exists():
            write_synthetic_log(path, "bag", duration_s=seconds, seed=3, compression="lz4")
        return path
    path = directory / f"mixed-{seconds:g}s.bag"
    if not path.exists():
        from mboreplay.sim.run import RunOptions, simulate

        print(f"simulating {seconds:g} s of `mixed` once into {path} ...", file=sys.stderr)
        part = path.with_suffix(".part.bag")
        simulate(RunOptions("mixed", "default", duration_s=seconds, seed=3), part)
        part.rename(path)
    return path


def _ros1_connections(src: Path) -> tuple[list[Any], Any]:
    from rosbags.rosbag1 import Reader

    reader = Reader(src)
    reader.open()
    return list(reader.connections), reader


def make_form(src: Path, form: str, directory: Path) -> Path:
    """`src` (a ROS 1 bag) rewritten as `form`, message bytes unchanged (rosbag2: CDR)."""
    suffix = {"ros1-none": ".bag", "ros1-lz4": ".bag", "mcap-zstd": ".mcap"}.get(form, "")
    out = directory / f"{src.stem}.{form}{suffix}"
    if out.exists():
        return out
    part = directory / f"{out.name}.part"
    conns, reader = _ros1_connections(src)
    try:
        if form.startswith("ros1"):
            from rosbags.rosbag1 import Writer

            w = Writer(part)
            if form == "ros1-lz4":
                w.set_compression(Writer.CompressionFormat.LZ4)
            w.open()
            mine = {c.id: w.add_connection(c.topic, c.msgtype, msgdef=c.msgdef.data,
                                           md5sum=c.digest) for c in conns}
            for c, t_ns, raw in reader.messages():
                w.write(mine[c.id], t_ns, raw)
            w.close()
        elif form == "mcap-zstd":
            from mcap.writer import CompressionType
            from mcap.writer import Writer as McapWriter

            with part.open("wb") as f:
                mw = McapWriter(f, compression=CompressionType.ZSTD)
                mw.start(profile="ros1", library="bench_ingest")
                ids = {}
                for c in conns:
                    sid = mw.register_schema(c.msgtype.replace("/msg/", "/"), "ros1msg",
                                             c.msgdef.data.encode())
                    ids[c.id] = mw.register_channel(c.topic, "ros1", sid)
                for c, t_ns, raw in reader.messages():
                    mw.add_message(ids[c.id], log_time=t_ns, data=raw, publish_time=t_ns)
                mw.finish()
        else:  # rosbags' own ROS 1 → ROS 2 conversion (CDR; Header loses seq)
            from rosbags.convert import convert

            convert([src], part, dst_storage="mcap", dst_version=9, compress=None,
                    compress_mode="file", default_typestore=None, typestore=None,
                    exclude_topics=(), include_topics=(), exclude_msgtypes=(),
                    include_msgtypes=())
    finally:
        reader.close()
    part.rename(out)
    return out


def decompressed_bytes(path: Path, form: str) -> int | None:
    """The chunks' uncompressed bytes, for the compressed forms (None: not compressed)."""
    if form == "ros1-lz4":
        import mmap

        from mboreplay.ingest.bagindex import read_index

        with path.open("rb") as f, mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as mm:
            index = read_index(mm)
            total = sum(c.size for c in index.chunks)
            del index
        return total
    if form == "mcap-zstd":
        from mcap.reader import make_reader

        with path.open("rb") as f:
            summary = make_reader(f).get_summary()
        return sum(ci.uncompressed_size for ci in summary.chunk_indexes) if summary else None
    return None


def rosbags_baseline(path: Path, form: str) -> int:
    """Read and deserialize every message with rosbags, one at a time."""
    count = 0
    if form == "mcap-zstd":
        from mcap.reader import make_reader
        from rosbags.typesys import Stores, get_types_from_msg, get_typestore

        store = get_typestore(Stores.ROS1_NOETIC)
        with path.open("rb") as fh:
            reader = make_reader(fh)
            summary = reader.get_summary()
            assert summary is not None
            for schema in summary.schemas.values():
                name = schema.name if "/msg/" in schema.name else schema.name.replace("/", "/msg/")
                store.register(get_types_from_msg(schema.data.decode(), name))
            for found, _channel, message in reader.iter_messages(log_time_order=False):
                assert found is not None
                store.deserialize_ros1(message.data, found.name.replace("/", "/msg/"))
                count += 1
        return count
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE)) as r:
        for conn, _t, raw in r.messages():
            r.deserialize(raw, conn.msgtype)
            count += 1
    return count


def timed(run: Callable[[], object], repeats: int) -> tuple[float, float, object]:
    """Best wall time of `repeats` runs, the 1-min load average after the best, its result."""
    return interleaved({"run": run}, repeats)["run"]


def interleaved(runs: dict[str, Callable[[], object]], repeats: int
                ) -> dict[str, tuple[float, float, object]]:
    """`timed` of several runs taken in turn, round after round, so that each sees the same
    page-cache and machine state as the others (this VM's page cache is trimmed in the
    background: a read of the same file ran at 1.5 to 14 GB/s in one session)."""
    best: dict[str, tuple[float, float, object]] = {k: (float("inf"), 0.0, None) for k in runs}
    for _ in range(repeats):
        for name, run in runs.items():
            t0 = time.perf_counter()
            result = run()
            dt = time.perf_counter() - t0
            if dt < best[name][0]:
                best[name] = (dt, os.getloadavg()[0], result)
    return best


def log_bytes(log: JointLog) -> int:
    """Bytes of every array a JointLog holds (joints and streams)."""
    total = sum(a.nbytes for a in (log.t, log.q, log.qd, log.tau))
    for s in log.streams.values():
        total += s.t.nbytes + sum(v.nbytes for v in s.fields.values())
    return total


_MEMORY_CHILD = """
import json, sys
from pathlib import Path
from mboreplay.ingest import ingest

def status(key):
    for line in open("/proc/self/status"):
        if line.startswith(key):
            return int(line.split()[1]) * 1024
ingest(Path(sys.argv[2]), use_cache=False)  # warm-up: lazy imports, first allocations
base = status("VmRSS:")
with open("/proc/self/clear_refs", "w") as f:
    f.write("5")  # resets the peak (VmHWM) to the current resident size
log = ingest(Path(sys.argv[1]), use_cache=False)
peak = status("VmHWM:")
arrays = sum(a.nbytes for a in (log.t, log.q, log.qd, log.tau))
arrays += sum(s.t.nbytes + sum(v.nbytes for v in s.fields.values()) for s in log.streams.values())
print(json.dumps({"base": base, "peak": peak, "log": arrays, "samples": len(log.t)}))
"""


def memory(path: Path, warmup: Path) -> dict[str, int]:
    """Peak RSS of a cold ingest of `path` in a fresh interpreter, its baseline and log bytes."""
    out = subprocess.run([sys.executable, "-c", _MEMORY_CHILD, str(path), str(warmup)],
                         check=True, capture_output=True, text=True)
    return dict(json.loads(out.stdout.strip().splitlines()[-1]))


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    """Command-line options."""
    p = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    p.add_argument("--seconds", type=float, default=60.0, help="log length for the timings")
    p.add_argument("--memory-seconds", type=float, default=300.0,
                   help="log length for the memory figure")
    p.add_argument("--repeats", type=int, default=5, help="timed runs per case (best of)")
    p.add_argument("--forms", default=",".join(FORMS), help="comma-separated subset of forms")
    p.add_argument("--dir", type=Path, default=Path(tempfile.gettempdir()) / "mboreplay-bench",
                   help="where the simulated logs and their forms are kept between runs")
    p.add_argument("--tiny", action="store_true", help="a 1.5 s synthetic log, 1 repeat")
    args = p.parse_args(argv)
    if args.tiny:
        args.seconds, args.memory_seconds, args.repeats = 1.5, 1.5, 1
    return args


def main(argv: list[str] | None = None) -> int:
    """Make the forms, time them, measure memory, print the table; 1 if the forms disagree."""
    args = parse_args(argv)
    forms = [f for f in args.forms.split(",") if f]
    src = source_log(args.dir, args.seconds, args.tiny)
    paths = {f: make_form(src, f, args.dir) for f in forms}
    rows = []
    logs: dict[str, JointLog] = {}
    for form, path in paths.items():
        size = size_of(path)
        plain_read(path)  # untimed: the page cache is warm for every case alike
        base_s, base_load, count = timed(partial(rosbags_baseline, path, form), 1)

        def cold(p: Path = path) -> JointLog:
            return ingest(p, use_cache=False)

        def empty_cache(p: Path = path) -> JointLog:
            with tempfile.TemporaryDirectory(prefix="bench-cache-") as tmp:
                os.environ["MBOREPLAY_CACHE_DIR"] = tmp
                try:
                    return ingest(p)
                finally:
                    os.environ.pop("MBOREPLAY_CACHE_DIR", None)

        def decode(p: Path = path) -> JointLog:
            from mboreplay.ingest.assemble import read_container

            return read_container(p, None)[0]

        best = interleaved({"read": partial(plain_read, path), "decode": decode, "cold": cold,
                            "miss": empty_cache}, args.repeats)
        read_s, read_load, _ = best["read"]
        decode_s = best["decode"][0]
        cold_s, cold_load, log = best["cold"]
        miss_s, miss_load, _ = best["miss"]
        assert isinstance(log, JointLog)
        logs[form] = log
        rows.append((form, size, decompressed_bytes(path, form), count, read_s, read_load,
                     base_s, base_load, cold_s, cold_load, miss_s, miss_load,
                     log.meta.decoded_by_rosbags, decode_s))
    print(f"log: {src.name} ({args.seconds:g} s), {rows[0][3]:,} messages; page cache warm, "
          "no mboreplay cache (cold); best of "
          f"{args.repeats} (rosbags: 1 run); {os.cpu_count()} cores")
    print(f"{'form':<13} {'MB':>7} {'read GB/s':>10} {'rosbags s':>10} {'ingest s':>9} "
          f"{'GB/s':>6} {'GB/s dec':>8} {'x rosbags':>9} {'x read t':>8} {'+cache s':>8} "
          f"{'decode s':>8} {'load':>5}")
    for (form, size, dec, _count, read_s, read_load, base_s, base_load, cold_s, cold_load,
         miss_s, miss_load, slow, decode_s) in rows:
        dec_gbs = f"{dec / cold_s / 1e9:8.2f}" if dec else f"{'-':>8}"
        load = max(read_load, base_load, cold_load, miss_load)
        print(f"{form:<13} {size / 1e6:7.1f} {size / read_s / 1e9:10.2f} {base_s:10.2f} "
              f"{cold_s:9.3f} {size / cold_s / 1e9:6.2f} {dec_gbs} {base_s / cold_s:9.1f} "
              f"{cold_s / read_s:8.1f} {miss_s:8.3f} {decode_s:8.3f} {load:5.1f}"
              + (f"  ({slow} messages decoded by rosbags)" if slow else ""))
    print("ingest s: ingest(path, use_cache=False), which still hashes the file (XXH3-128 in a"
          " thread, for the log's provenance); +cache s: ingest(path) into an empty cache (entry"
          " written); decode s: the decoding alone (assemble.read_container, no hash);"
          " x read t: ingest time / plain read() time; load: the highest 1-min load average"
          " after a best run")
    warm = source_log(args.dir / "warmup", 0.2, True)
    mem_src = src if args.memory_seconds == args.seconds else source_log(
        args.dir, args.memory_seconds, args.tiny)
    for form in ("ros1-lz4", "ros1-none"):
        if form not in forms:
            continue
        mem_path = make_form(mem_src, form, args.dir)
        m = memory(mem_path, warm)
        extra = m["peak"] - m["base"]
        print(f"memory, {form} {args.memory_seconds:g} s ({size_of(mem_path) / 1e6:.0f} MB):"
              f" peak RSS {m['peak'] / 1e6:.0f} MB = interpreter baseline {m['base'] / 1e6:.0f}"
              f" MB + {extra / 1e6:.0f} MB; JointLog arrays {m['log'] / 1e6:.0f} MB;"
              f" extra / JointLog = {extra / m['log']:.2f} (target at most 1.5)")
    problems = []
    first = next(iter(logs.values()))
    for form, log in logs.items():
        same = (log.joints == first.joints and all(
            np.array_equal(getattr(log, k), getattr(first, k)) for k in ("t", "q", "qd", "tau")))
        if not same:
            problems.append(form)
    if problems:
        print(f"CORRECTNESS: {', '.join(problems)} differ from {next(iter(logs))}",
              file=sys.stderr)
        return 1
    print(f"correctness: joints, t, q, qd and tau equal across {', '.join(logs)}")
    print(peak_memory_line())  # this process (the timings); the memory runs are above
    return 0


if __name__ == "__main__":
    sys.exit(main())

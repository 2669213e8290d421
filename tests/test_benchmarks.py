"""Every benchmark runs: each tests/benchmarks/bench_*.py at `--tiny` exits 0 with its figures.

Nothing else ran the benchmarks, so they rotted (one crashed on any input). The scripts are
found by glob, so a new benchmark is covered without editing this file. Each runs in a
subprocess with this interpreter, from an empty working directory (no mboreplay.toml, nothing
written into the checkout), with the test's own ingest cache. Speed is never asserted: only the
exit code, figures on stdout (numbers beyond the memory line) and the peak-memory line.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

BENCHMARKS = sorted((Path(__file__).resolve().parent / "benchmarks").glob("bench_*.py"))
# A tiny run takes 1–15 s on an idle 2-core machine; five engineers' tests on the same two cores
# have made them up to three times slower. Ten times the slowest is a hang, not a slow machine.
TIME_LIMIT_S = 150.0
# the line every benchmark ends with (peak_memory.py's, or its own: "peak RSS: 58 MiB")
PEAK_MEMORY = re.compile(r"^peak (memory|RSS)\b.*?\d+(\.\d+)? ?(KiB|MiB|GiB|kB|MB|GB)\b",
                         re.IGNORECASE | re.MULTILINE)
NUMBER = re.compile(r"\d+(\.\d+)?")


def test_every_benchmark_is_collected() -> None:
    """The glob finds the scripts (an empty parametrisation would pass vacuously)."""
    names = {p.stem for p in BENCHMARKS}
    assert {"bench_replay", "bench_ingest", "bench_sim"} <= names, names


@pytest.mark.parametrize("script", BENCHMARKS, ids=lambda p: p.stem)
def test_benchmark_runs_at_tiny_size(script: Path, tmp_path: Path) -> None:
    proc = subprocess.run([sys.executable, str(script), "--tiny"], cwd=tmp_path,
                          env={**os.environ, "MPLBACKEND": "Agg"}, capture_output=True,
                          text=True, timeout=TIME_LIMIT_S, check=False)
    tail = f"\nstdout:\n{proc.stdout[-1500:]}\nstderr:\n{proc.stderr[-3000:]}"
    assert proc.returncode == 0, f"{script.name} --tiny exited {proc.returncode}{tail}"
    assert PEAK_MEMORY.search(proc.stdout), f"{script.name}: no peak-memory line{tail}"
    figures = [ln for ln in proc.stdout.splitlines()
               if NUMBER.search(ln) and not PEAK_MEMORY.match(ln)]
    assert figures, f"{script.name}: no figures on stdout besides the memory line{tail}"
    assert not list(tmp_path.iterdir()), f"{script.name} left files in its working directory"

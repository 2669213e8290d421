"""Peak resident memory of a benchmark: its own process, and the children it waited for.

The benchmarks print one line from here (`peak memory: ...`), which tests/test_benchmarks.py
looks for. The figures are the kernel's high-water marks (`getrusage` ru_maxrss): for the
children, that of the largest child process that has ended and been waited for (a pool's
workers once the pool is shut down, a CLI run once it exited), not their sum.
"""

from __future__ import annotations

import resource
import sys


def _mib(maxrss: int) -> float:
    """ru_maxrss in MiB (Linux reports KiB, macOS bytes)."""
    return maxrss / (1 << 20) if sys.platform == "darwin" else maxrss / 1024


def peak_rss_mib(children: bool = False) -> float:
    """Peak RSS of this process, or of its largest waited-for child (MiB)."""
    who = resource.RUSAGE_CHILDREN if children else resource.RUSAGE_SELF
    return _mib(resource.getrusage(who).ru_maxrss)


def peak_memory_line(children: str | None = None) -> str:
    """The line to print: this process's peak RSS and, when `children` names them, theirs."""
    line = f"peak memory: {peak_rss_mib():.0f} MiB (this process's peak RSS)"
    if children is not None:
        line += f"; {peak_rss_mib(children=True):.0f} MiB (largest of {children}, peak RSS)"
    return line

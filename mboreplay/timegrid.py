"""Time grids: the one gap rule, "at or before / at or after" lookups, aligned scratch arrays.

Every stage that puts one time series on another's grid uses these: ingestion reports the gaps
in the joint samples (`find_gaps`), the phases put contact events on the joint samples or the
observer's ticks (`first_at_or_after`, `latest_at_or_before`), and the observer restarts after
every gap (`segment_starts`) and treats a tick whose latest sample is older than the longest
step that is not a gap as stale (`max_step_s`). Times are float seconds from the log start;
stamps are whole nanoseconds, so "at" uses a 0.25 ns tolerance (`TOL_S`).

`aligned_empty` allocates the cache-line-aligned scratch arrays of the observer's and the batch
dynamics' passes along such grids.
"""

from __future__ import annotations

from collections.abc import Iterable

import numpy as np
from numpy.typing import ArrayLike

TOL_S = 0.25e-9  # s; stamps are whole ns, so this separates "at" from "just before"
#: A step longer than this many times the median sample period is a gap.
GAP_FACTOR = 2.5
_ALIGN = 64  # bytes: a cache line, and one AVX-512 register


def first_at_or_after(grid: np.ndarray, times: ArrayLike) -> np.ndarray:
    """Per time, the index of the first grid point at or after it (len(grid) if none)."""
    return np.searchsorted(grid, np.asarray(times, dtype=float) - TOL_S, side="left")


def latest_at_or_before(grid: np.ndarray, times: ArrayLike) -> np.ndarray:
    """Per time, the index of the last grid point at or before it (−1 if none)."""
    return np.searchsorted(grid, np.asarray(times, dtype=float) + TOL_S, side="right") - 1


def median(x: np.ndarray) -> float:
    """float(np.median(x)) of a 1-D array, without partitioning all of a long one.

    The middle order statistics are bracketed by quantiles of a strided sample, and only the
    values inside the bracket are partitioned; np.median itself when the bracket misses them
    (or x holds NaN). The same value either way: the same elements, averaged the same way.
    The median step of an hour-long log is needed on every replay, so this saves real time.
    """
    n = len(x)
    if n < 1 << 16:
        return float(np.median(x))
    sample = np.sort(x[:: n >> 12])
    k = len(sample)
    low, high = sample[k // 2 - k // 64], sample[k // 2 + k // 64]
    under, over = x < low, x > high
    below = int(np.count_nonzero(under))
    under |= over
    np.logical_not(under, out=under)
    inside = x[under]  # NaN, neither below nor above, lands here
    ranks = [(n - 1) // 2 - below, n // 2 - below]
    if ranks[0] < 0 or ranks[1] >= len(inside) or np.isnan(inside).any():
        return float(np.median(x))
    middle = np.partition(inside, ranks)[ranks]
    return float(np.mean(middle)) if n % 2 == 0 else float(middle[0])


def max_step_s(t: np.ndarray) -> float:
    """The longest step between samples that is not a gap: GAP_FACTOR × the median step.

    Infinite for fewer than two samples (no step to measure).
    """
    dt = np.diff(t)
    return GAP_FACTOR * median(dt) if len(dt) else np.inf


def gap_ends(t: np.ndarray) -> tuple[np.ndarray, float]:
    """The gap rule: where a step is longer than GAP_FACTOR × the median step.

    Returns the indices of the first sample after each such step, and the median step (s). No
    gaps with fewer than three samples, or when the median step is not positive.
    """
    if len(t) < 3:
        return np.zeros(0, dtype=np.intp), np.nan
    dt = np.diff(t)
    step = median(dt)
    if not step > 0:
        return np.zeros(0, dtype=np.intp), step
    return np.flatnonzero(dt > GAP_FACTOR * step) + 1, step


def find_gaps(t: np.ndarray, what: str) -> tuple[list[tuple[float, float]], list[str]]:
    """Spans (last sample before, first after) where the sampling of `what` stops for a while.

    With the warning that reports them (ingestion never repairs silently).
    """
    ends, step = gap_ends(t)
    gaps = [(float(t[i - 1]), float(t[i])) for i in ends]
    if not gaps:
        return [], []
    longest = max(b - a for a, b in gaps)
    return gaps, [
        f"{what}: {len(gaps)} gaps in the samples (longest {longest:.3f} s,"
        f" median period {step * 1e3:.2f} ms)"
    ]


def segment_starts(
    t: np.ndarray, known: Iterable[tuple[float, float]] | None = None
) -> tuple[np.ndarray, list[tuple[float, float]]]:
    """Indices of the samples that start a gap-free segment (0 first), and the gap spans.

    Gaps are those of the gap rule and the `known` spans (e.g. JointLog.meta.gaps): a known
    gap ends at the first sample at or after its end.
    """
    starts = {0}
    ends, _ = gap_ends(t)
    starts.update(ends.tolist())
    for gap in known or []:
        i = int(first_at_or_after(t, np.array([float(gap[1])]))[0])
        if 0 < i < len(t):
            starts.add(i)
    idx = np.array(sorted(starts), dtype=int)
    spans = [(float(t[i - 1]), float(t[i])) for i in idx[1:]]
    return idx, spans


def aligned_empty(rows: int, cols: int, *, pad: int = 0, shift: int = 0) -> np.ndarray:
    """An uninitialised rows × cols float64 array, element `shift` of its rows on a cache line.

    numpy's large arrays start 16 bytes past a page, so that every load of an elementwise loop
    straddles cache lines; aligned rows make the passes over them about 15 % faster. With
    `pad` = 0 the array is C-contiguous (only the first row is aligned unless cols is a
    multiple of 8); with `pad` > 0 the rows are at least `cols + pad` apart, rounded up to a
    whole number of cache lines (a view, so that rows 2^k apart do not alias in the cache).
    """
    lane = _ALIGN // 8
    stride = cols
    if pad:
        stride = cols + pad
        stride += -stride % lane
    raw = np.empty(rows * stride + lane)
    start = ((-raw.ctypes.data % _ALIGN) // 8 - shift) % lane
    return raw[start:start + rows * stride].reshape(rows, stride)[:, :cols]

"""mboreplay.timegrid: the one gap rule as ingestion and the observer see it, and the aligned
scratch arrays."""

from __future__ import annotations

import numpy as np

from mboreplay.timegrid import (
    GAP_FACTOR,
    aligned_empty,
    find_gaps,
    gap_ends,
    max_step_s,
    segment_starts,
)


def test_gaps_by_the_rule_and_known_ones() -> None:
    t = np.arange(100) * 0.002
    t[40:] += 0.010  # a 12 ms step: 6 periods, a gap
    t[70:] += 0.0025  # a 4.5 ms step: 2.25 periods, not a gap
    ends, step = gap_ends(t)
    assert ends.tolist() == [40] and step == np.median(np.diff(t))
    spans, warnings = find_gaps(t, "joints")
    assert spans == [(float(t[39]), float(t[40]))]
    assert len(warnings) == 1 and warnings[0].startswith("joints: 1 gaps")
    assert max_step_s(t) == GAP_FACTOR * step
    # a known gap (ingest's meta) ends at the first sample at or after its end
    starts, gaps = segment_starts(t, [(float(t[60]), float(t[70]) - 1e-4)])
    assert starts.tolist() == [0, 40, 70] and gaps[1] == (float(t[69]), float(t[70]))
    # too few samples, or no positive median step: no gaps
    assert find_gaps(t[:2], "x") == ([], [])
    assert gap_ends(np.zeros(10))[0].size == 0
    assert max_step_s(t[:1]) == np.inf


def test_aligned_empty_starts_rows_on_cache_lines() -> None:
    for rows, cols in ((3, 8192), (5, 1001)):
        a = aligned_empty(rows, cols)
        assert a.shape == (rows, cols) and a.flags.c_contiguous and a.ctypes.data % 64 == 0
        shifted = aligned_empty(rows, cols, shift=1)
        assert shifted.flags.c_contiguous and (shifted.ctypes.data + 8) % 64 == 0
        padded = aligned_empty(rows, cols, pad=8)
        assert padded.shape == (rows, cols)
        assert padded.strides[0] % 64 == 0 and padded.strides[0] >= 8 * (cols + 8)
        assert all(padded[i].ctypes.data % 64 == 0 for i in range(rows))

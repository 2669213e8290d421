"""The observer's output grid: every joint sample, or fixed-rate ticks on the latest sample.

The exact preset runs on the joint samples themselves. A fixed-rate preset runs on ticks (the
logged observer's stamps, or a uniform grid from the first sample) and reads at each the latest
joint sample at or before it, as the robot's estimator does; a tick whose sample is older than
the longest step that is not a gap is stale (not valid). Every policy restarts at the first
valid point, after every stale stretch and wherever two consecutive points read from different
gap-free segments of the joint samples (mboreplay.timegrid's gap rule).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from mboreplay.timegrid import TOL_S, latest_at_or_before, max_step_s

if TYPE_CHECKING:
    from mboreplay.log import JointLog


@dataclass
class ObserverGrid:
    """The observer's output points, and how they map onto the joint samples."""

    t: np.ndarray  # (M,) s from the log start
    sample: np.ndarray  # (M,) the joint sample each point reads
    valid: np.ndarray  # (M,) False where that sample is stale (inside a gap)
    restarts: np.ndarray  # point indices where every policy restarts
    kind: str  # "samples", "ticks:logged" or "ticks:uniform"


def observer_grid(log: JointLog, rate_hz: float | None, ticks: np.ndarray | None,
                  seg_starts: np.ndarray) -> ObserverGrid:
    """The grid for a rate (None: every sample) and optional logged ticks (s).

    `seg_starts` are the joint samples that start a gap-free segment (timegrid.segment_starts).
    """
    seg = np.zeros(len(log.t), dtype=int)
    seg[seg_starts[1:]] = 1
    seg = np.cumsum(seg)
    if rate_hz is None:
        return ObserverGrid(log.t, np.arange(len(log.t)), np.ones(len(log.t), dtype=bool),
                            seg_starts.copy(), "samples")
    if ticks is not None and len(ticks):
        t, kind = np.asarray(ticks, dtype=float), "ticks:logged"
    else:
        n = int(np.floor((log.t[-1] - log.t[0]) * rate_hz + 1e-9)) + 1
        t, kind = log.t[0] + np.arange(n) / rate_hz, "ticks:uniform"
    sample = latest_at_or_before(log.t, t)
    keep = sample >= 0
    t, sample = t[keep], sample[keep]
    valid = (t - log.t[sample]) <= max_step_s(log.t) + TOL_S
    # restart at the first valid tick, at every valid tick after an invalid one, and wherever
    # consecutive valid ticks read samples from different gap-free segments
    prev_ok = np.concatenate([[False], valid[:-1]])
    prev_seg = np.concatenate([[-1], seg[sample][:-1]])
    restart = valid & (~prev_ok | (seg[sample] != prev_seg))
    return ObserverGrid(t, sample, valid, np.flatnonzero(restart), kind)

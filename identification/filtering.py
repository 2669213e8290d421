"""Zero-phase filtering and differentiation of joint logs, offline, for the regressor.

The regressor needs q̈, which no log holds, and a q̇ cleaner than a logged one. Both come from
non-causal (zero-phase) filters, so the filtered signals are not delayed against each other
or against the torque: a Butterworth low-pass run forwards and backwards (`sosfiltfilt`), or
a Savitzky–Golay fit with its analytic derivatives. The torque gets the same filter as the
positions, so that the equation τ = Y(q, q̇, q̈)·θ stays balanced within the pass band.

Logs are split at gaps, resampled onto a uniform grid (the filters assume one), filtered per
segment, trimmed where the filter's edge effects live, and decimated: after the low-pass,
samples closer than a few per cutoff period repeat the same information.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy import signal

from identification.errors import IdentificationError
from identification.options import FilterSpec
from mboreplay.errors import ConfigError

__all__ = ["FilterSpec", "Filtered", "filter_log", "split_segments"]

_MIN_SEGMENT_SAMPLES = 16


@dataclass
class Filtered:
    """Uniformly sampled, filtered joint signals (N × joints), concatenated over segments.

    `coulomb` is sign(q̇) passed through the same filter as τ: the Coulomb torque c·sign(q̇)
    jumps where q̇ changes sign, and the filtered torque shows that jump smoothed, so the
    regressor's Coulomb column must be smoothed the same way. `segment` numbers each sample's
    segment; `rate_hz` is the grid rate before decimation.
    """

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    tau: np.ndarray
    coulomb: np.ndarray
    segment: np.ndarray
    rate_hz: float
    velocity_source: str
    warnings: list[str] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.t)


def split_segments(t: np.ndarray, max_gap_factor: float) -> list[slice]:
    """Slices of `t` between gaps longer than `max_gap_factor` × the median period."""
    if len(t) < 2:
        return [slice(0, len(t))]
    dt = np.diff(t)
    period = float(np.median(dt))
    cuts = np.flatnonzero(dt > max_gap_factor * period) + 1
    bounds = [0, *cuts.tolist(), len(t)]
    return [slice(a, b) for a, b in itertools.pairwise(bounds)]


def _resample(t: np.ndarray, x: np.ndarray, grid: np.ndarray) -> np.ndarray:
    """Linear interpolation of the columns of x from t onto grid."""
    idx = np.clip(np.searchsorted(t, grid, side="right") - 1, 0, len(t) - 2)
    w = ((grid - t[idx]) / (t[idx + 1] - t[idx]))[:, None]
    return x[idx] * (1.0 - w) + x[idx + 1] * w


def _filter_segment(
    q: np.ndarray, qd: np.ndarray, tau: np.ndarray, fs: float, spec: FilterSpec, use_log: bool
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Filtered q, q̇, q̈, τ and the filtered sign(q̇) of one uniformly sampled segment."""
    dt = 1.0 / fs
    if spec.kind == "butter":
        if spec.cutoff_hz >= 0.5 * fs:
            raise ConfigError(
                f"filter cutoff {spec.cutoff_hz:g} Hz is not below the Nyquist rate "
                f"{0.5 * fs:g} Hz of a {fs:g} Hz log"
            )
        sos = signal.butter(spec.order, spec.cutoff_hz, fs=fs, output="sos")
        pad = min(len(q) - 1, 3 * (2 * len(sos) + 1))

        def lp(x: np.ndarray) -> np.ndarray:
            return signal.sosfiltfilt(sos, x, axis=0, padlen=pad)

        qf = lp(q)
        qdf = lp(qd) if use_log else np.gradient(qf, dt, axis=0)
        qddf = np.gradient(qdf, dt, axis=0)
        return qf, qdf, qddf, lp(tau), lp(np.sign(qdf))
    n = round(spec.window_s * fs) | 1
    if n <= spec.polyorder + 1:
        raise ConfigError(
            f"Savitzky-Golay window {spec.window_s:g} s is {n} samples at {fs:g} Hz; it needs "
            f"more than polyorder + 1 = {spec.polyorder + 1}"
        )

    def sg(x: np.ndarray, deriv: int = 0) -> np.ndarray:
        return signal.savgol_filter(
            x, n, spec.polyorder, deriv=deriv, delta=dt, axis=0, mode="interp"
        )

    qdf = sg(qd) if use_log else sg(q, 1)
    qddf = sg(qd, 1) if use_log else sg(q, 2)
    return sg(q), qdf, qddf, sg(tau), sg(np.sign(qdf))


def filter_log(
    t: np.ndarray,
    q: np.ndarray,
    qd: np.ndarray,
    tau: np.ndarray,
    spec: FilterSpec,
    *,
    unwrap: Sequence[int] = (),
) -> Filtered:
    """Filter one log's joint arrays (N × joints); `unwrap` columns are continuous angles.

    Raises IdentificationError when no segment is long enough to survive the edge
    trimming, ConfigError when the filter does not fit the log's rate.
    """
    q = np.array(q, dtype=float, copy=True)
    if len(unwrap):
        cols = list(unwrap)
        q[:, cols] = np.unwrap(q[:, cols], axis=0)
    use_log = spec.velocity == "log" or (spec.velocity == "auto" and bool(np.any(qd != 0)))
    out: dict[str, list[np.ndarray]] = {
        k: [] for k in ("t", "q", "qd", "qdd", "tau", "coulomb", "seg")
    }
    warnings: list[str] = []
    rates = []
    for k, sl in enumerate(split_segments(t, spec.max_gap_factor)):
        ts = t[sl]
        if len(ts) < _MIN_SEGMENT_SAMPLES:
            warnings.append(f"segment {k} has {len(ts)} samples; skipped")
            continue
        fs = 1.0 / float(np.median(np.diff(ts)))
        grid = ts[0] + np.arange(int(np.floor((ts[-1] - ts[0]) * fs)) + 1) / fs
        qs, qds, taus = (_resample(ts, x[sl], grid) for x in (q, qd, tau))
        qf, qdf, qddf, tauf, coul = _filter_segment(qs, qds, taus, fs, spec, use_log)
        keep = (grid >= grid[0] + spec.edge_trim_s) & (grid <= grid[-1] - spec.edge_trim_s)
        step = max(1, round(fs / spec.decimate_hz)) if spec.decimate_hz > 0 else 1
        idx = np.flatnonzero(keep)[::step]
        if not idx.size:
            warnings.append(f"segment {k} ({ts[-1] - ts[0]:.3f} s) is shorter than the edge trim")
            continue
        rates.append(fs)
        arrays = (
            ("t", grid),
            ("q", qf),
            ("qd", qdf),
            ("qdd", qddf),
            ("tau", tauf),
            ("coulomb", coul),
        )
        for key, arr in arrays:
            out[key].append(arr[idx])
        out["seg"].append(np.full(idx.size, k))
    if not out["t"]:
        raise IdentificationError(
            f"no part of the log ({t[-1] - t[0] if len(t) else 0:.3f} s) is long enough to filter "
            f"with {spec.edge_trim_s:g} s trimmed from each end"
        )
    nj = q.shape[1]

    def cat(key: str) -> np.ndarray:
        return np.concatenate(out[key]) if out[key] else np.empty((0, nj))

    return Filtered(
        cat("t"),
        cat("q"),
        cat("qd"),
        cat("qdd"),
        cat("tau"),
        cat("coulomb"),
        cat("seg"),
        float(np.median(rates)),
        "log" if use_log else "diff",
        warnings,
    )

"""Time-base choice and repairs: out-of-order and duplicate stamps, NaN rows.

Nothing is repaired silently: every function returns the warnings that describe what it did.
Gaps are found by the one gap rule of `mboreplay.timegrid.find_gaps`.
"""

from __future__ import annotations

import numpy as np


def stamps_ns(
    sec: np.ndarray | None, nsec: np.ndarray | None, log_ns: np.ndarray, what: str
) -> tuple[np.ndarray, str, list[str]]:
    """Header stamps where the messages have them, else the log's receive times.

    Returns (ns, time base "header" or "log", warnings). Messages whose header stamp is zero
    (never set) among others that are set take their log time, and are counted.
    """
    if sec is None or nsec is None or len(sec) == 0:
        return log_ns.astype(np.int64), "log", []
    ns = sec.astype(np.int64) * 1_000_000_000 + nsec.astype(np.int64)
    unset = ns == 0
    if unset.all():
        return log_ns.astype(np.int64), "log", []
    warnings = []
    if unset.any():
        ns = np.where(unset, log_ns, ns)
        warnings.append(
            f"{what}: {int(unset.sum())} messages with an unset header stamp took their log time"
        )
    return ns, "header", warnings


def order_and_dedupe(ns: np.ndarray, what: str) -> tuple[np.ndarray, list[str]]:
    """Row indices that sort `ns` (stably) and keep the last of each duplicated stamp."""
    warnings: list[str] = []
    n = len(ns)
    if n == 0:
        return np.zeros(0, dtype=np.int64), warnings
    backwards = int(np.count_nonzero(np.diff(ns) < 0))
    if backwards:
        order = np.argsort(ns, kind="stable")
        warnings.append(f"{what}: {backwards} stamps went backwards; samples sorted by stamp")
    else:
        order = np.arange(n)
    sorted_ns = ns[order]
    last = np.ones(n, dtype=bool)
    last[:-1] = sorted_ns[1:] != sorted_ns[:-1]
    dups = n - int(last.sum())
    if dups:
        warnings.append(f"{what}: {dups} samples with a duplicate stamp dropped (last kept)")
    return order[last], warnings


def finite_rows(arrays: list[np.ndarray], what: str) -> tuple[np.ndarray, list[str]]:
    """Mask of rows where every value of every array is finite."""
    n = len(arrays[0])
    ok = np.ones(n, dtype=bool)
    for arr in arrays:
        if arr.dtype.kind == "f" and arr.size:
            ok &= np.isfinite(arr.reshape(n, -1)).all(axis=1)
    bad = n - int(ok.sum())
    return ok, [f"{what}: {bad} samples with NaN or inf dropped"] if bad else []

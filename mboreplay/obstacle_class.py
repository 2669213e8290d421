"""The obstacle class of an event (rigid, rope, soft, or unclassified), from τ̂ alone.

τ̂ is a first-order lag of the external torque (r' = K_O·(τ_ext − r) between resets, DOMAIN
§3), so the torque itself is recovered as τ_ext ≈ τ̂ + τ̂′/K_O, with τ̂ and τ̂′ from one
quadratic Savitzky–Golay fit over SMOOTH_S (the derivative amplifies the estimate's noise; 16 ms
keeps the rise of a rigid contact, which the 40 ms filter spreads over ~100 ms, and averages
the noise of 8 samples at 500 Hz). The features are read where that recovered torque crosses
the threshold, not where τ̂ does:
    slope_nm_s      the steepest rise of the recovered torque, hip or knee, from the reset
                    window's end to RISE_AFTER_S after that crossing (Nm/s): the obstacle's
                    stiffness at the joints times the leg's speed into it;
    speed_rad_s     the leg's joint speed |(q̇_hip, q̇_knee)| SPEED_BEFORE_S before that
                    crossing, as it meets the obstacle (rad/s);
    stiffness_nm_rad  slope / speed (the speed at least MIN_SPEED_RAD_S): the obstacle's
                    stiffness as the joints feel it, which a fast leg meeting a cord does
                    not fake as a slope alone does (a high step's bungee rises at 700 Nm/s);
    peak_nm         τ̂'s peak (hip or knee) from that crossing to the swing's end (Nm): a
                    rigid beam stops the leg and the torque climbs, a cord gives.
The first RESTART_SKIP_S after the reset window are skipped: the swing policy's restart
(p̂ = 0 against p ≠ 0) makes τ̂ jump there, which the recovered torque shows as one spike.
When the recovered torque never crosses the threshold in the swing, τ̂'s crossing came from
the restart transient or noise, not from a rising external torque: unclassified.

The candidate rule: rigid when stiffness ≥ RIGID_STIFFNESS_NM_RAD and peak ≥ RIGID_PEAK_NM;
soft (a bungee cord counts as soft) when slope < SOFT_SLOPE_NM_S and peak < SOFT_PEAK_NM; rope
in between. A candidate is reported only when its precision against the bench's obstacle type,
measured on fresh runs (MEASURED, from `tests/measure_classes.py`), is at least MIN_PRECISION;
otherwise the event is `unclassified`, with the reason. The confidence is that measured
precision: the fraction of the measured events given this class that were right.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from scipy.signal import savgol_filter

if TYPE_CHECKING:
    from collections.abc import Mapping

    from mboreplay.events import Event

CLASSES = ("rigid", "rope", "soft")
UNCLASSIFIED = "unclassified"
#: The bench's scenarios as obstacle classes (a bungee cord is soft).
SCENARIO_CLASS = {"rigid": "rigid", "rope": "rope", "soft": "soft", "bungee": "soft"}

SMOOTH_S = 0.016
RESTART_SKIP_S = 0.010
RISE_AFTER_S = 0.060
# a bungee's 250 N/m is ~10 Nm/rad at the joints and a taut rope's 4000 N/m ~160, but noise
# and the 16 ms fit blur both. First set at 130 Nm/rad (rigid precision 0.93 on the measured
# runs); fresh runs (seeds 6 and 7) gave 12 of 16 there, so it was raised to 200, where the
# measured cords stop (MEASURED: 57 of 58; tests/test_obstacle_class.py checks seeds 8, 9)
RIGID_STIFFNESS_NM_RAD = 200.0
RIGID_PEAK_NM = 4.0
SPEED_BEFORE_S = 0.010
MIN_SPEED_RAD_S = 0.3  # the joint-speed noise of a leg at rest is ~0.1 rad/s
SOFT_SLOPE_NM_S = 110.0
SOFT_PEAK_NM = 4.0
MIN_PRECISION = 0.8

#: Candidate class → (right, given) on the measured runs: rigid, rope, soft and bungee, 8 s
#: each, truth seed = seed + 1, under the underbrush controller with seeds 1–5, the default one
#: with seeds 1 and 3, and high-step, always-retract and knee-forward with seed 1 (40 runs,
#: 426 detected entanglements); replayed as the report does (the model's own parameters, exact
#: preset, swing policy, 2 Nm); events detected at or after the truth contact. Reproduce:
#: `python tests/measure_classes.py --seeds 1 2 3 4 5 --controllers underbrush`, `--seeds 1 3
#: --controllers default` and `--seeds 1 --controllers high-step always-retract knee-forward`
#: (the `candidates` counts, added up); tests/test_obstacle_class.py checks seeds 6 and 7.
MEASURED: dict[str, tuple[int, int]] = {"rigid": (57, 58), "rope": (68, 267), "soft": (55, 80)}


@dataclass(frozen=True)
class ClassFeatures:
    """What the class is read from (None: the recovered torque never crossed)."""

    t_cross_s: float | None
    joint: str | None
    slope_nm_s: float | None
    peak_nm: float | None
    speed_rad_s: float | None = None

    @property
    def stiffness_nm_rad(self) -> float | None:
        """Slope over the leg's speed as it met the obstacle (Nm/rad; None: unknown)."""
        if self.slope_nm_s is None or self.speed_rad_s is None:
            return None
        return self.slope_nm_s / max(self.speed_rad_s, MIN_SPEED_RAD_S)


def precision(cls: str, measured: Mapping[str, tuple[int, int]] = MEASURED) -> float | None:
    """The measured precision of a candidate class (None: never given on the measured runs)."""
    right, given = measured.get(cls, (0, 0))
    return right / given if given else None


def recovered(tau: np.ndarray, dt_s: float, gain: np.ndarray) -> np.ndarray:
    """τ_ext ≈ τ̂ + τ̂′/K_O per column (N × k), both from one Savitzky–Golay fit."""
    n = round(SMOOTH_S / dt_s) | 1
    n = max(n, 5)
    if len(tau) <= n:
        return np.full_like(tau, np.nan)
    smooth = savgol_filter(tau, n, 2, axis=0)
    slope = savgol_filter(tau, n, 2, deriv=1, delta=dt_s, axis=0)
    out: np.ndarray = smooth + slope / np.asarray(gain, dtype=float)[None, :]
    return out


def features(t: np.ndarray, tau: np.ndarray, kinds: tuple[str, ...], gain: np.ndarray,
             threshold_nm: float, qd: np.ndarray | None = None) -> ClassFeatures:
    """The class features of one swing's τ̂ (N × k: the columns `kinds`, after the window).

    `qd` (N × k, rad/s) is the same joints' velocity on the same times (None: no stiffness).
    """
    if len(t) < 3:
        return ClassFeatures(None, None, None, None)
    dt = float(np.median(np.diff(t)))
    rec = recovered(tau, dt, gain)
    skip = round(RESTART_SKIP_S / dt)
    above = rec[skip:] > threshold_nm
    if not above.any():
        return ClassFeatures(None, None, None, None)
    first = np.where(above.any(axis=0), np.argmax(above, axis=0), len(above))
    j = int(np.argmin(first))
    k = skip + int(first[j])
    hi = min(len(t), k + round(RISE_AFTER_S / dt) + 1)
    rise = np.gradient(rec, dt, axis=0)[skip:hi]
    speed = None
    if qd is not None:
        before = max(skip, k - round(SPEED_BEFORE_S / dt))
        speed = float(np.linalg.norm(qd[before]))
    return ClassFeatures(float(t[k]), kinds[j], float(np.max(rise)), float(np.max(tau[k:])),
                         speed)


def candidate(f: ClassFeatures) -> str | None:
    """The rule's class before its measured precision is consulted (None: no crossing)."""
    if f.slope_nm_s is None or f.peak_nm is None:
        return None
    stiffness = f.stiffness_nm_rad
    if stiffness is not None and stiffness >= RIGID_STIFFNESS_NM_RAD and f.peak_nm >= RIGID_PEAK_NM:
        return "rigid"
    if f.slope_nm_s < SOFT_SLOPE_NM_S and f.peak_nm < SOFT_PEAK_NM:
        return "soft"
    return "rope"


def classify(f: ClassFeatures, measured: Mapping[str, tuple[int, int]] = MEASURED) -> tuple[
        str, float | None, str | None]:
    """(class, confidence, reason) of an event's features.

    A class whose measured precision is under MIN_PRECISION is `unclassified`, with the
    reason; the confidence is the measured precision.
    """
    cls = candidate(f)
    if cls is None:
        return (UNCLASSIFIED, None, "the torque recovered from τ̂ (τ̂ + τ̂′/K_O) never crosses "
                "the threshold in this swing: τ̂'s crossing is the reset's restart transient or "
                "noise, not a rising obstacle torque")
    p = precision(cls, measured)
    right, given = measured.get(cls, (0, 0))
    if p is None or p < MIN_PRECISION:
        found = f"{right} of {given} right ({p:.2f})" if p is not None else "never measured"
        stiff = f.stiffness_nm_rad
        seen = (f"slope {f.slope_nm_s:.0f} Nm/s, "
                + ("" if stiff is None else f"stiffness {stiff:.0f} Nm/rad, ")
                + f"peak {f.peak_nm:.1f} Nm")
        return (UNCLASSIFIED, None, f"reads as {cls} ({seen}), but {cls} is {found} on the "
                f"measured bench runs, under the {MIN_PRECISION:.2f} this tool requires")
    return cls, round(p, 3), None


@dataclass
class Confusion:
    """Truth (the bench's obstacle type) against class, counted over detected entanglements.

    `counts[truth][cls]`; an event counts when its swing had a truth contact and the trigger
    came at or after that contact (an earlier trigger is not a detection of it).
    """

    counts: dict[str, dict[str, int]]

    @classmethod
    def empty(cls) -> Confusion:
        """No events yet."""
        return cls({t: dict.fromkeys((*CLASSES, UNCLASSIFIED), 0) for t in CLASSES})

    def add(self, truth: str, cls: str) -> None:
        """Count one event."""
        self.counts[truth][cls] += 1

    def given(self, cls: str) -> int:
        """Events given this class."""
        return sum(row[cls] for row in self.counts.values())

    def precision(self, cls: str) -> float | None:
        """Of the events given `cls`, the fraction whose obstacle was `cls` (None: none)."""
        n = self.given(cls)
        return self.counts[cls][cls] / n if n and cls in self.counts else None

    def recall(self, truth: str) -> float | None:
        """Of `truth`'s events, the fraction given its class (None: none)."""
        n = sum(self.counts[truth].values())
        return self.counts[truth][truth] / n if n else None

    def to_dict(self) -> dict[str, object]:
        """Plain data: counts, per-class precision and per-type recall (3 decimals)."""
        def r3(x: float | None) -> float | None:
            return None if x is None else round(x, 3)
        return {"counts": self.counts,
                "precision": {c: r3(self.precision(c)) for c in CLASSES},
                "recall": {t: r3(self.recall(t)) for t in CLASSES},
                "events": sum(sum(row.values()) for row in self.counts.values())}


def counts_in(event: Event) -> bool:
    """Whether an event enters the confusion matrix (see `Confusion`)."""
    return bool(event.obstructed and event.truth_contact and event.latency_s is not None
                and event.latency_s >= 0.0)


def event_candidate(event: Event) -> str | None:
    """The candidate rule on an event's recorded features (what MEASURED counts)."""
    return candidate(ClassFeatures(None, None, event.class_slope_nm_s, event.class_peak_nm,
                                   event.class_speed_rad_s))

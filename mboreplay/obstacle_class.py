"""The obstacle class of an event (rigid, rope, soft, or unclassified), from the estimate alone.

The class is read from the torque recovered from the *un-reset* estimate (the `none` policy's
τ̂, whatever policy triggered the event). τ̂ is a first-order lag of the external torque
(r' = K_O·(τ_ext − r), DOMAIN §3), so τ_ext ≈ τ̂ + τ̂′/K_O, with τ̂ and τ̂′ from one quadratic
Savitzky–Golay fit over SMOOTH_S (16 ms keeps the rise of a rigid contact, which the 40 ms
filter spreads over ~100 ms, and averages the noise of 8 samples at 500 Hz). Without resets that
recovered torque is continuous through the reset window: the stance torque's decay through the
filter (τ̂′ = −K_O·τ̂) cancels in it, and there is no restart transient (p̂ = 0 against p ≠ 0), so a
contact that already presses at the window's end, or starts inside it, keeps its rise. The
features are read from LIFTOFF_SKIP_S after lift-off to touchdown, most of them where the
recovered torque (hip or knee) first crosses the threshold:
    slope_nm_s        its steepest rise (hip or knee) from SLOPE_BEFORE_S before that crossing
                      to AFTER_S after it (Nm/s);
    peak_nm           its peak (hip or knee) from the crossing to touchdown (Nm);
    knee_peak_nm      the knee's own peak over the same span (Nm);
    speed_rad_s       the leg's lowest joint speed |(q̇_hip, q̇_knee)| within AFTER_S of the
                      crossing (rad/s): whether the obstacle stopped the leg;
    contact_s         how long the recovered torque stays above half the threshold (s);
    held_knee_nm      the most the knee's recovered torque keeps for HOLD_S while the leg's
                      joint speed stays under MOVING_RAD_S, up to TOUCHDOWN_GUARD_S before
                      touchdown (Nm): a load on a leg that does not move;
    held_hip_nm       the same for the hip's recovered torque pushing back (−τ_hip, Nm): a
                      foot caught on top of the beam, the hip pressing against it;
    knee_low_nm       the knee's lowest recovered torque from the crossing to IMPACT_S after
                      it (Nm): a stance-like load, the leg carried by what it hit.

The candidate rule (its bars measured on the bench's obstacles, tests/measure_classes.py):
    rigid when the leg is held: held_knee ≥ RIGID_KNEE_NM, held_hip ≥ RIGID_HIP_NM, or
        knee_peak ≥ RIGID_KNEE_NM with the leg halted at the crossing (speed < HALTED_RAD_S).
        A beam stops the leg and takes what the actuators push (the swing's position control,
        or the reaction's retraction), also when the foot is left on top of it at lift-off
        and the hip presses back; a cord yields: a bungee gives ~4 Nm at the joints at its
        8 cm knee and softens past it, so it cannot hold 8 Nm on a leg that stays put;
    rigid on an impact: slope ≥ IMPACT_SLOPE_NM_S and contact < IMPACT_S: a short hit on a
        fixed body (a swing that starts in a retraction and brushes the beam, a touchdown on
        it). A cord's rise is its stiffness times the leg's speed, and it lasts as long as
        the leg presses on. When the hip crosses first, the impact is rigid only with the
        knee loaded as in stance (knee_low ≤ −IMPACT_KNEE_LOAD_NM): a foot landing on the
        bar is carried by it; a foot coming down on a cord hits the hip with the knee near 0;
    soft (a bungee cord counts as soft) when slope < SOFT_SLOPE_NM_S and peak < SOFT_PEAK_NM;
    rope otherwise.
A candidate is reported only when its precision against the bench's obstacle type, measured
on fresh runs (MEASURED), is at least MIN_PRECISION; otherwise the event is `unclassified`,
with the reason. The confidence is that measured precision: the fraction of the measured
events given this class that were right. When the recovered torque never crosses the
threshold in the swing, τ̂'s crossing came from the reset's restart transient or noise, not
from a rising external torque: unclassified.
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
LEAD_S = 0.040  # the estimate read before lift-off, so the fit has no edge at the swing
# the ground's reaction leaves the foot within ~4 ms of a planned lift-off, and the fit spreads
# its fall over half its width on each side: 16 ms clears both (on the bench the recovered
# torque of a free swing is back at its noise there)
LIFTOFF_SKIP_S = 0.016
SLOPE_BEFORE_S = 0.010  # the rise that makes the crossing starts just before it
AFTER_S = 0.020  # half a filter time constant: the contact's first response, before a reaction
# A bungee holds ~4 Nm at the joints at its 8 cm knee (250 N/m on a ~0.2 m lever) and softens
# past it; 8 Nm is twice that.
RIGID_KNEE_NM = 8.0
# A foot left on top of the beam at lift-off is held there while the hip pushes against it:
# −τ_hip of 7.8-10.4 Nm for 50-100 ms on a leg under 2.5 rad/s (the swing's position control
# against a fixed bar). A cord pushes on the shin's front (positive torques, DOMAIN §3): on the
# tuning runs (underbrush seeds 1-7, 12-21) the most −τ_hip a rope held on a still leg was
# 6.6 Nm, a bungee's ~4 Nm (once 8.5 of its 231 events); 7 Nm lies between rope and beam.
RIGID_HIP_NM = 7.0
# A free swing's joints move at 5-20 rad/s; a leg pinned on the beam reads 0.1-1 rad/s (the
# velocity's noise and the foot rolling on the bar), one pressing a cord keeps moving. At the
# crossing, where the leg is decelerating, the bar is 1 rad/s; over a hold, 2.5 rad/s.
HALTED_RAD_S = 1.0
MOVING_RAD_S = 2.5
HOLD_S = 0.006  # 3 intervals at 500 Hz: one noisy sample is no hold
# touchdown: the ground's reaction comes back up to ~20 ms before the planned touchdown
TOUCHDOWN_GUARD_S = 0.020
# A hit on the beam rises 5-15 Nm within ~10 ms (600-2000 Nm/s through the fit) and is over
# within 10-35 ms; a bungee's rise is ~10 Nm/rad times 5-20 rad/s (50-200 Nm/s), a taut
# rope's reaches several hundred but lasts while the leg presses on. 600 Nm/s and 35 ms: the
# measured runs' impacts (MEASURED) against the cords' long rises.
IMPACT_SLOPE_NM_S = 600.0
IMPACT_S = 0.035
# A hip-led hit on the beam (a foot landing on it) loads the knee as stance does, −13 to −28 Nm
# within IMPACT_S; a foot coming down on a bungee gives the hip 7-16 Nm with the knee above
# −5.5 Nm (the tuning runs; 7 hip-led beam hits with the knee at −2 to −5 Nm are lost to this,
# 16 bungee and 1 rope hits are no longer rigid). 8 Nm: twice a bungee's pull at the joints, as
# RIGID_KNEE_NM.
IMPACT_KNEE_LOAD_NM = 8.0
SOFT_SLOPE_NM_S = 110.0
SOFT_PEAK_NM = 4.0
MIN_PRECISION = 0.8

#: Candidate class → (right, given) on the measured runs: rigid, rope, soft and bungee, 8 s
#: each, truth seed = seed + 1, under the underbrush controller with seeds 1–5, the default one
#: with seeds 1 and 3, and high-step, always-retract and knee-forward with seed 1 (40 runs,
#: 440 detected entanglements); replayed as the report does (the model's own parameters,
#: exact preset, swing policy, 2 Nm); events detected at or after the truth contact. Reproduce:
#: `python tests/measure_classes.py --seeds 1 2 3 4 5 --controllers underbrush`, `--seeds 1 3
#: --controllers default` and `--seeds 1 --controllers high-step always-retract knee-forward`
#: (the `candidates` counts, added up). The rule's bars were chosen on these runs and on
#: underbrush seeds 6, 7 and 12-21 (rigid: 69 of 85 detected entanglements found on 6, 7 and
#: 12-15, right 69 of 77 times; 58 of 69 on 16-21, right 58 of 64), then checked once on
#: underbrush seeds 22-29, held out: 75 of 93 found (0.81), right 75 of 90 (0.83; the rule
#: without the hip's hold and the hip-led impacts' knee load: 73 of 93, right 73 of 90). Most
#: misses are contacts on the beam at lift-off that are over within 16 ms (LIFTOFF_SKIP_S).
#: tests/test_obstacle_class.py checks seeds 8 and 9, used for nothing else: 19 of 23 found,
#: right 19 of 22.
MEASURED: dict[str, tuple[int, int]] = {"rigid": (92, 102), "rope": (69, 271), "soft": (43, 64)}


@dataclass(frozen=True)
class ClassFeatures:
    """What the class is read from (None: the recovered torque never crossed)."""

    t_cross_s: float | None
    joint: str | None
    slope_nm_s: float | None
    peak_nm: float | None
    speed_rad_s: float | None = None
    knee_peak_nm: float | None = None
    contact_s: float | None = None
    held_knee_nm: float | None = None
    held_hip_nm: float | None = None
    knee_low_nm: float | None = None


NO_CROSSING = ClassFeatures(None, None, None, None)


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


def features(t: np.ndarray, tau: np.ndarray, gain: np.ndarray, threshold_nm: float,
             qd: np.ndarray, t_liftoff_s: float) -> ClassFeatures:
    """The class features of one swing (see the module's docstring).

    `tau` (N × 2: hip, knee; Nm) is the un-reset estimate on the times `t`, from a little
    before lift-off (the fit's lead-in) to touchdown; `qd` (N × 2, rad/s) the same joints'
    velocity on the same times; `gain` (2: K_O, 1/s).
    """
    if len(t) < 3:
        return NO_CROSSING
    dt = float(np.median(np.diff(t)))
    rec = recovered(tau, dt, gain)
    start = int(np.searchsorted(t, t_liftoff_s + LIFTOFF_SKIP_S - 1e-9))
    x = np.max(rec, axis=1)
    above = x[start:] > threshold_nm
    if not above.any():
        return NO_CROSSING
    k = start + int(np.argmax(above))
    j = int(np.argmax(rec[k]))
    rise = np.gradient(rec, dt, axis=0)
    after = min(len(t), k + round(AFTER_S / dt) + 1)
    before = max(start, k - round(SLOPE_BEFORE_S / dt))
    below = np.flatnonzero(x[k:] < threshold_nm / 2)
    contact = below[0] * dt if len(below) else (len(x) - k) * dt
    speed = np.linalg.norm(qd, axis=1)
    hi, n_hold = len(t) - round(TOUCHDOWN_GUARD_S / dt), round(HOLD_S / dt)
    return ClassFeatures(float(t[k]), ("hip", "knee")[j], float(np.max(rise[before:after])),
                         float(np.max(x[k:])), float(np.min(speed[k:after])),
                         float(np.max(rec[k:, 1])), float(contact),
                         _held(rec[:, 1], speed, start, hi, n_hold),
                         _held(-rec[:, 0], speed, start, hi, n_hold),
                         float(np.min(rec[k:k + round(IMPACT_S / dt) + 1, 1])))


def _held(knee: np.ndarray, speed: np.ndarray, lo: int, hi: int, n: int) -> float | None:
    """The most `knee` keeps over n + 1 samples within [lo, hi) while `speed` < MOVING_RAD_S."""
    if hi - lo <= n:
        return None
    windows = np.lib.stride_tricks.sliding_window_view
    still = windows(speed[lo:hi], n + 1).max(axis=1) < MOVING_RAD_S
    if not still.any():
        return None
    return float(windows(knee[lo:hi], n + 1).min(axis=1)[still].max())


def candidate(f: ClassFeatures) -> str | None:
    """The rule's class before its measured precision is consulted (None: no crossing)."""
    if f.slope_nm_s is None or f.peak_nm is None:
        return None
    held = ((f.held_knee_nm is not None and f.held_knee_nm >= RIGID_KNEE_NM)
            or (f.held_hip_nm is not None and f.held_hip_nm >= RIGID_HIP_NM)
            or (f.knee_peak_nm is not None and f.speed_rad_s is not None
                and f.knee_peak_nm >= RIGID_KNEE_NM and f.speed_rad_s < HALTED_RAD_S))
    impact = (f.contact_s is not None and f.slope_nm_s >= IMPACT_SLOPE_NM_S
              and f.contact_s < IMPACT_S
              and (f.joint != "hip" or (f.knee_low_nm is not None
                                        and f.knee_low_nm <= -IMPACT_KNEE_LOAD_NM)))
    if held or impact:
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
        return (UNCLASSIFIED, None, "the torque recovered from the un-reset τ̂ (τ̂ + τ̂′/K_O) "
                "never crosses the threshold in this swing: the crossing is the reset's "
                "restart transient or noise, not a rising obstacle torque")
    p = precision(cls, measured)
    right, given = measured.get(cls, (0, 0))
    if p is None or p < MIN_PRECISION:
        found = f"{right} of {given} right ({p:.2f})" if p is not None else "never measured"
        seen = f"rise {f.slope_nm_s:.0f} Nm/s, peak {f.peak_nm:.1f} Nm"
        if f.knee_peak_nm is not None:
            seen += f", knee peak {f.knee_peak_nm:.1f} Nm"
        if f.speed_rad_s is not None:
            seen += f", leg speed {f.speed_rad_s:.1f} rad/s"
        if f.held_knee_nm is not None:
            seen += f", knee held at {f.held_knee_nm:.1f} Nm"
        if f.held_hip_nm is not None:
            seen += f", hip held back at {f.held_hip_nm:.1f} Nm"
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
    return candidate(ClassFeatures(None, event.class_joint, event.class_slope_nm_s,
                                   event.class_peak_nm,
                                   event.class_speed_rad_s, event.class_knee_peak_nm,
                                   event.class_contact_s, event.class_held_knee_nm,
                                   event.class_held_hip_nm, event.class_knee_low_nm))

"""The observer's configuration: presets, per-joint gains, signs, torque factors and friction.

`make_config` turns a preset (`exact` or `quad-sdk`) and any overrides (scalars, per leg joint,
per joint or by name: `per_joint`) into the ObserverConfig that the runners read. The Quad-SDK
constants are the robot's own estimator's (DOMAIN.md §1 and §3).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from mboreplay.errors import ConfigError

POLICIES: tuple[str, ...] = ("none", "swing", "match")
PRESETS: tuple[str, ...] = ("exact", "quad-sdk")
DYNAMICS: tuple[str, ...] = ("model", "quad-sdk-estimator")
DEFAULT_GAIN = 25.0  # 1/s (DOMAIN.md §3)
DEFAULT_WINDOW_S = 0.030

#: Quad-SDK's estimator, per leg (abad, hip, knee), DOMAIN.md §1 and §3.
QUAD_SDK_RATE_HZ = 250.0
QUAD_SDK_SIGNS = (1.0, -1.0, 1.0)
QUAD_SDK_TORQUE_FACTOR = (0.546, 0.546, 1.092)
QUAD_SDK_FRICTION_F = (-0.1977, -0.2242, -0.4360)  # Nm, times sign(q̇), observer convention
QUAD_SDK_FRICTION_V = (0.0354, 0.0451, -0.0265)  # Nm·s/rad, times q̇, observer convention


@dataclass(frozen=True)
class Friction:
    """Friction torque added to τ, per joint, observer convention: coulomb·sign(q̇) + viscous·q̇.

    Identified friction τ_f = −c·sign(q̇) − d·q̇ is coulomb = −c, viscous = −d (its form does not
    depend on the sign convention).
    """

    coulomb: np.ndarray  # Nm
    viscous: np.ndarray  # Nm·s/rad
    source: str = "none"
    sign_at_zero: float = 0.0  # sign(0): Quad-SDK's code takes −1 (its `q̇ > 0 ? 1 : −1`)

    def coulomb_sign(self, qd: np.ndarray) -> np.ndarray:
        """sign(q̇) as this friction's source takes it, at q̇ = 0 too."""
        sign = np.sign(qd)
        if self.sign_at_zero:
            sign[qd == 0] = self.sign_at_zero
        return sign

    @classmethod
    def zero(cls, n: int) -> Friction:
        """No friction compensation."""
        return cls(np.zeros(n), np.zeros(n), "none")

    def to_dict(self, joints: Sequence[str]) -> dict[str, Any]:
        """Plain data for JSON."""
        return {"source": self.source, "sign_at_zero": self.sign_at_zero,
                "coulomb_nm": dict(zip(joints, self.coulomb.tolist(), strict=True)),
                "viscous_nms": dict(zip(joints, self.viscous.tolist(), strict=True))}


@dataclass(frozen=True)
class ObserverConfig:
    """Everything the replay needs; per-joint arrays follow `joints` (the log's order)."""

    preset: str
    joints: tuple[str, ...]
    gain: np.ndarray  # K_O, 1/s
    signs: np.ndarray  # observer q = signs · log q
    torque_factor: np.ndarray  # τ = torque_factor · signs · effort
    friction: Friction
    policies: tuple[str, ...] = POLICIES
    window_s: float = DEFAULT_WINDOW_S
    rate_hz: float | None = None  # None: every joint sample, exact discretisation
    # "lift_off": the swing window counts from planned lift-off; "last_stance_tick": from the
    # last grid point in planned stance (Quad-SDK's t_up rule, DOMAIN §3a)
    window_from: str = "lift_off"
    # whether nothing is computed (output 0) before the first plan arrives (Quad-SDK)
    wait_for_plan: bool = False
    # "model": the robot model's dynamics; "quad-sdk-estimator": the robot estimator's own
    # identified leg model with rotors and its M[1][2] quirk (mboreplay.quadsdk_leg)
    dynamics: str = "model"

    def to_dict(self) -> dict[str, Any]:
        """Plain data for JSON."""
        per = {n: dict(zip(self.joints, getattr(self, n).tolist(), strict=True))
               for n in ("gain", "signs", "torque_factor")}
        return {"preset": self.preset, "policies": list(self.policies),
                "window_ms": self.window_s * 1e3, "window_from": self.window_from,
                "wait_for_plan": self.wait_for_plan, "dynamics": self.dynamics,
                "rate_hz": self.rate_hz, **per,
                "friction": self.friction.to_dict(self.joints)}


def per_joint(value: Any, joints: Sequence[str], legs: Mapping[str, Sequence[str]],
              what: str) -> np.ndarray:
    """A per-joint array from a scalar or per-leg-joint, per-joint or by-name values.

    Per leg joint: one value per (abad, hip, knee), the same for every leg; per joint: in the
    log's joint order; by name: a mapping joint name → value.
    """
    n = len(joints)
    if isinstance(value, Mapping):
        unknown = [k for k in value if k not in joints]
        if unknown:
            raise ConfigError(f"{what}: unknown joints {unknown}; the log's: {list(joints)}")
        missing = [j for j in joints if j not in value]
        if missing:
            raise ConfigError(f"{what}: no value for joints {missing}")
        return np.array([float(value[j]) for j in joints])
    arr = np.atleast_1d(np.asarray(value, dtype=float))
    if arr.size == 1:
        return np.full(n, float(arr[0]))
    if arr.size == n:
        return arr.astype(float).copy()
    sizes = {len(v) for v in legs.values()}
    if legs and sizes == {arr.size} and sum(len(v) for v in legs.values()) == n:
        out = np.empty(n)
        for leg_joints in legs.values():
            for k, name in enumerate(leg_joints):
                out[list(joints).index(name)] = arr[k]
        return out
    per_leg = f" or {sizes.pop()} (one per leg joint)" if len(sizes) == 1 else ""
    raise ConfigError(f"{what}: {arr.size} values; give 1, {n} (one per joint){per_leg}")


def make_config(
    preset: str,
    joints: Sequence[str],
    legs: Mapping[str, Sequence[str]],
    *,
    gain: Any = None,
    signs: Any = None,
    torque_factor: Any = None,
    friction: Friction | None = None,
    policies: Sequence[str] | None = None,
    window_s: float | None = None,
    rate_hz: float | None = None,
    quad_sdk_signs: bool = False,
    dynamics: str = "model",
) -> ObserverConfig:
    """A preset's configuration, with any option overridden.

    `quad-sdk` defaults to Quad-SDK's gain, rate, signs, torque factor and friction; `exact`
    to gain 25, factor 1, no friction, every sample, and the Quad-SDK signs only when
    `quad_sdk_signs` (a Quad-SDK log), else +1. `quad-sdk` also counts the swing window
    from the last stance tick, computes nothing before the first plan and takes sign(0) = −1,
    as the robot's code does. `dynamics` is "model" or "quad-sdk-estimator" (quad-sdk only).
    """
    joints = tuple(joints)
    if preset not in PRESETS:
        raise ConfigError(f"unknown preset {preset!r}; choose one of {', '.join(PRESETS)}")
    pols = tuple(policies) if policies is not None else POLICIES
    bad = [p for p in pols if p not in POLICIES]
    if bad or not pols:
        raise ConfigError(f"unknown reset policy {bad or pols}; choose from {', '.join(POLICIES)}")
    pols = tuple(dict.fromkeys(pols))
    three = bool(legs) and {len(v) for v in legs.values()} == {3}
    if preset == "quad-sdk":
        if not three:
            raise ConfigError("preset quad-sdk needs legs of 3 joints (abad, hip, knee); "
                              "use --preset exact for this robot")
        signs = QUAD_SDK_SIGNS if signs is None else signs
        torque_factor = QUAD_SDK_TORQUE_FACTOR if torque_factor is None else torque_factor
        if friction is None:
            friction = Friction(per_joint(QUAD_SDK_FRICTION_F, joints, legs, "friction"),
                                per_joint(QUAD_SDK_FRICTION_V, joints, legs, "friction"),
                                "quad-sdk", sign_at_zero=-1.0)
        rate: float | None = QUAD_SDK_RATE_HZ if rate_hz is None else rate_hz
    else:
        if signs is None:
            signs = QUAD_SDK_SIGNS if (quad_sdk_signs and three) else 1.0
        torque_factor = 1.0 if torque_factor is None else torque_factor
        friction = friction or Friction.zero(len(joints))
        rate = rate_hz
    k = per_joint(DEFAULT_GAIN if gain is None else gain, joints, legs, "gain")
    if not np.all(k > 0):
        raise ConfigError(f"gain: K_O must be positive (1/s); got {k.tolist()}")
    s = per_joint(signs, joints, legs, "signs")
    if not np.all(np.abs(s) == 1.0):
        raise ConfigError(f"signs: each must be +1 or -1; got {s.tolist()}")
    w = DEFAULT_WINDOW_S if window_s is None else float(window_s)
    if w < 0:
        raise ConfigError(f"window: must be >= 0 ms; got {w * 1e3:g}")
    if rate is not None and rate <= 0:
        raise ConfigError(f"rate: must be positive (Hz); got {rate}")
    if dynamics not in DYNAMICS or (dynamics != "model" and preset != "quad-sdk"):
        raise ConfigError(f"dynamics {dynamics!r}: choose model, or quad-sdk-estimator with "
                          "the quad-sdk preset")
    faithful = preset == "quad-sdk"
    return ObserverConfig(preset, joints, k, s, per_joint(torque_factor, joints, legs,
                                                          "torque factor"),
                          friction, pols, w, rate,
                          window_from="last_stance_tick" if faithful else "lift_off",
                          wait_for_plan=faithful, dynamics=dynamics)

"""Excitation trajectories: periodic multi-sine (finite Fourier series) joint motions.

q_j(t) = c_j + A_j·s_j(t)/max|s_j|, s_j(t) = Σ_l (a_jl·sin(2π·l·f₀·t) + b_jl·cos(2π·l·f₀·t))/l,
with random coefficients (Swevers et al. 1997 use the same family, optimised; random ones
excite well enough for tests and benchmarks). Amplitudes stay inside the joint limits by a
margin, and are reduced until the speed stays below a fraction of the velocity limit. The
derivatives are analytic, so simulated data need no numerical differentiation.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from mboreplay.robot import RobotModel


@dataclass(frozen=True)
class Excitation:
    """Joint angles (rad), velocities (rad/s), accelerations (rad/s²), N × joints."""

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    joints: tuple[str, ...]


def joint_limits(robot: RobotModel) -> dict[str, tuple[float, float]]:
    """Joint name → (lower, upper) angle (rad); continuous joints get (−π, π)."""
    out = {}
    for j in robot.joint_names:
        if j in robot.continuous_joints:
            out[j] = (-np.pi, np.pi)
        else:
            i = robot.q_index[j]
            out[j] = (
                float(robot.model.lowerPositionLimit[i]),
                float(robot.model.upperPositionLimit[i]),
            )
    return out


def fourier_excitation(
    robot: RobotModel,
    duration_s: float,
    rate_hz: float,
    *,
    base_hz: float = 0.1,
    harmonics: int = 8,
    seed: int = 0,
    center: Mapping[str, float] | None = None,
    amplitude_rad: float = 1.0,
    margin_rad: float = 0.05,
    speed_fraction: float = 0.5,
) -> Excitation:
    """A multi-sine trajectory of every joint of `robot`, sampled at `rate_hz`.

    `center` (rad) defaults to the middle of each joint's range; the amplitude is at most
    `amplitude_rad`, keeps `margin_rad` from the limits, and keeps |q̇| below
    `speed_fraction` of the URDF velocity limit.
    """
    rng = np.random.default_rng(seed)
    t = np.arange(round(duration_s * rate_hz)) / rate_hz
    limits = joint_limits(robot)
    cols = []
    for j in robot.joint_names:
        lo, hi = limits[j]
        c = float(center[j]) if center and j in center else 0.5 * (lo + hi)
        c = float(np.clip(c, lo + margin_rad, hi - margin_rad))
        room = min(c - lo, hi - c) - margin_rad
        amp = max(0.0, min(amplitude_rad, room))
        order = np.arange(1, harmonics + 1)
        a, b = rng.normal(size=harmonics) / order, rng.normal(size=harmonics) / order
        w = 2 * np.pi * base_hz * order
        arg = np.outer(t, w)
        s = np.sin(arg) @ a + np.cos(arg) @ b
        sd = np.cos(arg) @ (a * w) - np.sin(arg) @ (b * w)
        sdd = -(np.sin(arg) @ (a * w * w) + np.cos(arg) @ (b * w * w))
        peak = max(float(np.abs(s).max()), 1e-12)
        k = amp / peak
        vmax = float(robot.model.velocityLimit[robot.v_index[j]])
        if vmax > 0 and k * float(np.abs(sd).max()) > speed_fraction * vmax:
            k = speed_fraction * vmax / float(np.abs(sd).max())
        cols.append((c + k * s, k * sd, k * sdd))
    q, qd, qdd = (np.column_stack([col[i] for col in cols]) for i in range(3))
    return Excitation(t, q, qd, qdd, robot.joint_names)

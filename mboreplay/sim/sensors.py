"""What the robot measures: quantised encoders, noisy velocities, effort = kt·current."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

KT = np.tile([0.546, 0.546, 1.092], 4)  # Nm/A, joint side (DOMAIN.md §1)
GEAR = np.tile([6.0, 6.0, 12.0], 4)
RESISTANCE_OHM = 0.174


@dataclass(frozen=True)
class SensorNoise:
    """Noise levels (recorded in the log)."""

    encoder_counts: int = 16384  # per motor revolution
    velocity_std: float = 0.05  # rad/s
    current_std: float = 0.08  # A
    body_pos_std: float = 0.001  # m (motion capture)
    body_vel_std: float = 0.01  # m/s

    def to_dict(self) -> dict[str, float]:
        """For the log's ground_truth/params topic."""
        return asdict(self)


class Sensors:
    """Turns the true joint state and motor torque into measurements, deterministically."""

    def __init__(self, noise: SensorNoise, seed: int) -> None:
        self.noise = noise
        self.rng = np.random.default_rng(seed)
        self.resolution = 2 * np.pi / (noise.encoder_counts * GEAR)  # rad at the joint

    def joints(
        self, q: np.ndarray, qd: np.ndarray, tau: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Measured position (rad), velocity (rad/s) and effort (Nm).

        `tau` is the motor torque averaged over the control period just ended: the drive's
        current reading integrates over its sample period (anti-aliased), so the effort of a
        torque that the joint PD varies within the 2 ms tick is its mean, not a point sample.
        """
        n = self.noise
        q_m = np.round(q / self.resolution) * self.resolution
        qd_m = qd + self.rng.normal(0.0, n.velocity_std, qd.shape)
        current = tau / KT + self.rng.normal(0.0, n.current_std, tau.shape)
        return q_m, qd_m, KT * current

    def body(self, x: float, z: float, vx: float, vz: float) -> np.ndarray:
        """Measured torso (x, z, vx, vz)."""
        n = self.noise
        pos = self.rng.normal(0.0, n.body_pos_std, 2)
        vel = self.rng.normal(0.0, n.body_vel_std, 2)
        return np.array([x + pos[0], z + pos[1], vx + vel[0], vz + vel[1]])


def electrical_power_w(tau: np.ndarray, qd: np.ndarray) -> float:
    """Σ(τ·q̇ + I²R) over the joints, with I = τ/kt (DOMAIN.md §1)."""
    current = tau / KT
    return float(np.sum(tau * qd + current * current * RESISTANCE_OHM))

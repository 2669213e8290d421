"""Excitation on a stand, for identification.

Each leg tracks a multi-sine (Fourier) joint trajectory with its feet in the air. Amplitudes
keep every joint inside its limits with a margin.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mboreplay.sim.controller import Command

BASE_HZ = 0.4
HARMONICS = 5
CENTRE = np.tile([0.0, 0.9, 1.6], 4)  # rad: a crouched leg, clear of the floor on the stand
#: Largest excursion from the centre (rad); back hips stop at 1.57 rad, abad at ±0.707.
AMPLITUDE = np.tile([0.35, 0.55, 0.7], 4)
KP = np.tile([40.0, 40.0, 40.0], 4)
KD = np.tile([1.0, 1.0, 1.0], 4)


@dataclass
class ExcitationController:
    """Position control of a band-limited multi-sine, its phases drawn from `seed`."""

    seed: int = 0
    coeffs: np.ndarray = field(init=False)
    phases: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        rng = np.random.default_rng(self.seed)
        raw = rng.uniform(0.3, 1.0, (12, HARMONICS)) / np.arange(1, HARMONICS + 1)
        # The coefficients of a joint sum to its allowed excursion: the worst case stays inside.
        self.coeffs = raw / raw.sum(axis=1, keepdims=True) * AMPLITUDE[:, None]
        self.phases = rng.uniform(0, 2 * np.pi, (12, HARMONICS))

    def reference(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Joint positions (rad) and velocities (rad/s) at time t, faded in over 1 s."""
        w = 2 * np.pi * BASE_HZ * np.arange(1, HARMONICS + 1)
        arg = w[None, :] * t + self.phases
        fade = min(t, 1.0)
        dfade = 1.0 if t < 1.0 else 0.0
        # The fade-in starts every joint at the centre, at rest.
        shape = (self.coeffs * np.sin(arg)).sum(axis=1)
        dshape = (self.coeffs * w[None, :] * np.cos(arg)).sum(axis=1)
        return CENTRE + fade * shape, fade * dshape + dfade * shape

    def stand_pose(self) -> np.ndarray:
        """Where the legs start."""
        return CENTRE.copy()

    def command(self, t: float) -> Command:
        """Position-control commands tracking the reference."""
        q, qd = self.reference(t)
        return Command(
            kp=KP.copy(), kd=KD.copy(), pos_setpoint=q, vel_setpoint=qd, torque_ff=np.zeros(12)
        )

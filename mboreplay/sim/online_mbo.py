"""The robot's own momentum observer, run tick by tick inside the control loop (DOMAIN.md §3).

This is the bench's stand-in for Quad-SDK's estimator: 250 Hz, forward Euler in the robot's
update order, its sign convention and friction compensation, re-zeroed for a window after each
planned lift-off. It sees only what the robot has: noisy sensors and the URDF prior model. It
shares no code with the offline replay (mboreplay.observer), so their agreement is a test.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from mboreplay.quadsdk import JOINT_NAMES
from mboreplay.robot import RobotModel

DIRS = np.tile([1.0, -1.0, 1.0], 4)  # observer q = dirs · log q (abad, hip, knee)
FRICTION_F = np.tile([-0.1977, -0.2242, -0.4360], 4)  # Nm, observer convention
FRICTION_V = np.tile([0.0354, 0.0451, -0.0265], 4)  # Nm·s/rad, observer convention


@dataclass
class OnlineMBO:
    """Per-tick observer state; `update` is called at `rate_hz` with the latest sensor values."""

    gain: float = 25.0
    rate_hz: float = 250.0
    window_s: float = 0.030
    torque_factor: np.ndarray = field(default_factory=lambda: np.ones(12))
    p_hat: np.ndarray = field(default_factory=lambda: np.zeros(12))
    r: np.ndarray = field(default_factory=lambda: np.zeros(12))

    def __post_init__(self) -> None:
        self.robot = RobotModel.load("spirit")
        model = self.robot.model
        self._model = model
        self._data = model.createData()
        # pinocchio order ↔ Quad-SDK order
        self._v = np.array([self.robot.v_index[n] for n in JOINT_NAMES])
        self._q = np.array([self.robot.q_index[n] for n in JOINT_NAMES])

    def config(self) -> dict[str, object]:
        """What the log records about this estimator, for a faithful replay."""
        return {
            "gain": self.gain,
            "rate_hz": self.rate_hz,
            "window_ms": self.window_s * 1e3,
            "torque_factor": self.torque_factor[:3].tolist(),
            "sign": DIRS[:3].tolist(),
            "friction_f": FRICTION_F[:3].tolist(),
            "friction_v": FRICTION_V[:3].tolist(),
            "model": "spirit (package URDF prior)",
        }

    def update(
        self,
        q: np.ndarray,
        qd: np.ndarray,
        effort: np.ndarray,
        in_reset_window: np.ndarray,
    ) -> np.ndarray:
        """One tick with log-convention q, q̇ and effort (12, Quad-SDK order).

        Returns r in the observer convention: the estimate published on
        body_force/joint_torques.
        """
        model, data = self._model, self._data
        qv = np.zeros(model.nq)
        vv = np.zeros(model.nv)
        qv[self._q] = q
        vv[self._v] = qd
        mass = pin.crba(model, data, qv)
        mass = np.triu(mass) + np.triu(mass, 1).T  # crba fills the upper triangle; has armature
        cor = pin.computeCoriolisMatrix(model, data, qv, vv)
        grav = pin.computeGeneralizedGravity(model, data, qv)
        idx = self._v
        p = DIRS * (mass[np.ix_(idx, idx)] @ qd)
        beta = DIRS * (grav[idx] - cor[np.ix_(idx, idx)].T @ qd)
        qd_o = DIRS * qd
        tau = self.torque_factor * DIRS * effort + FRICTION_F * np.sign(qd_o) + FRICTION_V * qd_o
        r_new = self.gain * (p - self.p_hat)
        p_hat_new = self.p_hat + (tau - beta + self.r) / self.rate_hz
        leg_reset = np.repeat(in_reset_window, 3)
        self.r = np.where(leg_reset, 0.0, r_new)
        self.p_hat = np.where(leg_reset, 0.0, p_hat_new)
        return self.r.copy()

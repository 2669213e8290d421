"""Identification data with known truth: perturbed parameters and a realistic sensor model.

The true robot differs from its URDF as a real one does: each body's mass and COM change
by up to ±`spread`, and its inertia about the COM scales with the mass (the same radii of
gyration), which keeps every body physically consistent. Torques are computed by pinocchio's
RNEA with the true bodies, plus armature·q̈ and the motor-side friction c·sign(q̇) + d·q̇.

Sensors follow a motor-driven robot: positions from a motor encoder (quantised to one count,
2π/(counts·N) rad at the joint for gear ratio N), a logged velocity with white noise, and an
effort that is kt·current with white current noise, so the torque noise is kt·σ_i.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from identification.excitation import Excitation
from identification.inertia import phi_from_parts, urdf_inertial
from mboreplay.log import JointLog, LogMeta
from mboreplay.params import JointParams, Params
from mboreplay.robot import RobotModel


def perturb_body(phi: np.ndarray, rng: np.random.Generator, spread: float = 0.2) -> np.ndarray:
    """φ with mass × U(1 ± spread), COM × U(1 ± spread), inertia scaled with the mass.

    COM components at zero move by up to ±spread·1 cm; the inertia about the COM scales
    with the mass (the same radii of gyration).
    """
    m, c, i_com = urdf_inertial(phi)
    s = rng.uniform(1 - spread, 1 + spread)
    c_new = c + rng.uniform(-spread, spread, 3) * np.maximum(np.abs(c), 0.01)
    m_new = s * m
    i_new = s * i_com + m_new * (float(c_new @ c_new) * np.eye(3) - np.outer(c_new, c_new))
    return phi_from_parts(m_new, m_new * c_new, i_new)


def perturbed_truth(
    robot: RobotModel,
    seed: int,
    *,
    spread: float = 0.2,
    friction: Mapping[str, tuple[float, float]] | None = None,
    armature: Mapping[str, float] | None = None,
) -> Params:
    """True parameters: the URDF's bodies perturbed, friction and armature drawn.

    Friction and armature are × U(1 ± spread) around the given means (joint → (c Nm,
    d Nm·s/rad), joint → kg·m²). The model's armature is the default mean; friction
    defaults to none.
    """
    rng = np.random.default_rng(seed)
    bodies = {j: perturb_body(phi, rng, spread) for j, phi in robot.dynamic_parameters().items()}
    arm = dict(robot.armature) if armature is None else dict(armature)
    joints = {}
    for j in robot.joint_names:
        c, d = (friction or {}).get(j, (0.0, 0.0))
        f = rng.uniform(1 - spread, 1 + spread, 3)
        joints[j] = JointParams(float(c * f[0]), float(d * f[1]), float(arm.get(j, 0.0) * f[2]))
    return Params(
        bodies, joints, {}, {"source": "identification.synthetic", "seed": seed, "spread": spread}
    )


def true_torque(robot: RobotModel, truth: Params, ex: Excitation) -> np.ndarray:
    """Motor torque (N × joints, `robot.joint_names` order) of the true robot along `ex`.

    RNEA of the true bodies, plus armature·q̈ + c·sign(q̇) + d·q̇ + offset per joint.
    """
    model = pin.Model(truth.apply(robot).model)
    model.armature[:] = 0.0  # added below as a parameter, as the regressor has it
    data = model.createData()
    joints = robot.joint_names
    vidx = np.array([robot.v_index[j] for j in joints])
    configs = robot.q_from_angles(ex.q)
    v = np.zeros(robot.nv)
    a = np.zeros(robot.nv)
    tau = np.empty_like(ex.q)
    for k in range(len(ex.t)):
        v[vidx], a[vidx] = ex.qd[k], ex.qdd[k]
        tau[k] = pin.rnea(model, data, configs[k], v, a)[vidx]
    arm = np.array([truth.joints[j].armature or 0.0 for j in joints])
    offset = np.array([truth.joints[j].offset for j in joints])
    c, d = truth.friction(joints)
    return tau + arm * ex.qdd + c * np.sign(ex.qd) + d * ex.qd + offset


@dataclass(frozen=True)
class SensorModel:
    """Encoder counts per motor turn, velocity noise σ (rad/s), current noise σ (A).

    Per joint: kt (Nm/A, joint side; default 1) and gear ratio (default the model's, else 1).
    """

    encoder_counts: int = 16384
    velocity_noise: float = 0.05
    current_noise: float = 0.1
    kt: Mapping[str, float] = field(default_factory=dict)
    reduction: Mapping[str, float] = field(default_factory=dict)

    def torque_noise(self, joint: str) -> float:
        """σ of the effort (Nm): kt·σ_i."""
        return float(self.kt.get(joint, 1.0)) * self.current_noise


def measure(
    robot: RobotModel, truth: Params, ex: Excitation, sensors: SensorModel, seed: int
) -> JointLog:
    """A JointLog of what the sensors report along `ex` for the true robot."""
    rng = np.random.default_rng(seed)
    joints = robot.joint_names
    tau = true_torque(robot, truth, ex)
    gear = np.array([sensors.reduction.get(j, robot.reduction.get(j, 1.0)) for j in joints])
    step = 2 * np.pi / (sensors.encoder_counts * gear)
    q = np.round(ex.q / step) * step
    qd = ex.qd + rng.normal(0.0, sensors.velocity_noise, ex.qd.shape)
    sigma = np.array([sensors.torque_noise(j) for j in joints])
    effort = tau + rng.normal(0.0, 1.0, tau.shape) * sigma
    meta = LogMeta(
        format="synthetic",
        path=f"synthetic(seed={seed})",
        sources={"joints": "identification.synthetic"},  # the sensor model is the caller's
    )
    return JointLog(ex.t.copy(), 0, joints, q, qd, effort, {}, meta)

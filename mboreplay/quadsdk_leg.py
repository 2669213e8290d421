"""Quad-SDK's estimator leg model: the identified 6-body leg its `body_force_estimator` runs.

The robot's estimator does not use the URDF. Its M and β come from closed forms generated for
an identified Spirit leg of three links and three geared rotors (DOMAIN.md §3a), written here as
a pinocchio chain plus `mboreplay.rotors` bodies. Everything is in the observer convention
(q = dirs·q_log), in the leg's base frame at the abad joint, torso level.

The source's one modelling quirk (its M[1][2] carries only half of the knee rotor's coupling)
lives in `source_momentum` and nowhere else: only the faithful `quad-sdk` replay calls it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from mboreplay.errors import ModelMismatchError
from mboreplay.rotors import GearedModel, Rotor, with_rotors

if TYPE_CHECKING:
    from mboreplay.log import JointLog
    from mboreplay.observer import Estimate

GEARS = (6.0, 6.0, 12.0)  # abad, hip, knee
GRAVITY = (0.0, 0.0, -9.81)  # m/s², in the leg's base frame
HIP_OFFSET_M = (0.0, -0.101, 0.0)  # in link 0's frame, for mirror sign +1
KNEE_OFFSET_M = (-0.206, 0.0, 0.0)  # in link 1's frame
TOE_OFFSET_M = (0.206, 0.0, 0.0)  # in link 2's frame
TOE_FRAME = "toe"

# Ten numbers per body in the source's order: m, m·cx, m·cy, m·cz, Ixx, Iyy, Izz, Ixy, Iyz, Ixz,
# about the body's own frame origin (its joint), for mirror sign +1 (DOMAIN.md §3a).
LINK_PHI = (
    (0.40835, -8.2577e-22, -0.010685, -0.0047235, 0.00037337, 0.00012421, 0.00034915,
     -2.4585e-23, -0.00012359, -1.4203e-23),
    (0.64165, -0.031586, 0.024924, 0.0035579, 0.0014187, 0.0081689, 0.0091453, 5.4006e-05,
     -2.1884e-05, 0.00082911),
    (0.111, 0.01221, 7.6675e-11, -7.3791e-12, 1.3032e-05, 0.0020514, 0.0020549, -6.4727e-05,
     -3.289e-06, -3.6995e-05),
)  # fmt: skip
ROTOR_PHI = (
    (0.15, 0.0, -1.6363e-11, 2.9759e-11, 8.5705e-05, 4.7851e-05, 4.7851e-05, 0.0, 0.0, 0.0),
    (0.15, -3.6488e-11, -0.0008677, -4.5619e-11, 5.2199e-05, 8.5705e-05, 5.2199e-05,
     5.9888e-12, -1.2269e-10, 5.6103e-11),
    (0.15, 9.2005e-11, 0.00016055, 9.6905e-12, 6.6689e-05, 0.00012438, 6.6689e-05,
     -1.9005e-10, -1.1627e-10, -3.8405e-11),
)  # fmt: skip

# The source's generated M[1][2] (hip row, knee column) lacks half of the knee rotor's coupling
# G₂·I_yy: M_source[1][2] = M[1][2] − G₂·I_yy/2 (kg·m²; 7.4628e-4).
HIP_KNEE_DEFICIT = GEARS[2] * ROTOR_PHI[2][5] / 2.0


def mirror_sign(leg: str) -> int:
    """The source's RL sign: −1 for the left legs (FL, BL), +1 for the right (FR, BR)."""
    if leg not in ("FL", "BL", "FR", "BR"):
        raise ValueError(f"unknown Spirit leg {leg!r} (FL, BL, FR, BR)")
    return -1 if leg in ("FL", "BL") else 1


def inertia_from_source(phi: Sequence[float], rl: int) -> pin.Inertia:
    """A pinocchio inertia from the source's ten numbers; rl = −1 mirrors y (m·cy, Ixy, Iyz)."""
    m, mcx, mcy, mcz, ixx, iyy, izz, ixy, iyz, ixz = (float(x) for x in phi)
    if rl < 0:
        mcy, ixy, iyz = -mcy, -ixy, -iyz
    return pin.Inertia.FromDynamicParameters(
        np.array([m, mcx, mcy, mcz, ixx, ixy, iyy, ixz, iyz, izz])  # pinocchio's order
    )


def estimator_leg(rl: int, joints: Sequence[str] = ("abad", "hip", "knee")) -> GearedModel:
    """The estimator's leg for mirror sign `rl`, with its rotors; joints named as given."""
    if rl not in (-1, 1):
        raise ValueError(f"mirror sign must be -1 or +1, got {rl}")

    def at(xyz: Sequence[float]) -> pin.SE3:
        return pin.SE3(np.eye(3), np.array([xyz[0], rl * xyz[1], xyz[2]]))

    chain = pin.Model()
    chain.name = f"quadsdk_estimator_leg_rl{rl:+d}"
    chain.gravity.linear = np.array(GRAVITY)
    parent = 0
    axes = (pin.JointModelRX(), pin.JointModelRY(), pin.JointModelRY())
    offsets = ((0.0, 0.0, 0.0), HIP_OFFSET_M, KNEE_OFFSET_M)
    for name, axis, offset, phi in zip(joints, axes, offsets, LINK_PHI, strict=True):
        parent = chain.addJoint(parent, axis, at(offset), name)
        chain.appendBodyToJoint(parent, inertia_from_source(phi, rl), pin.SE3.Identity())
    chain.addFrame(pin.Frame(TOE_FRAME, parent, 0, at(TOE_OFFSET_M), pin.FrameType.OP_FRAME))
    # Rotor j sits at the origin of the frame that carries it (the driven joint's parent).
    rotors = [
        Rotor(name, gear, inertia_from_source(phi, rl))
        for name, gear, phi in zip(joints, GEARS, ROTOR_PHI, strict=True)
    ]
    return with_rotors(chain, rotors)


def toe_jacobian(q: np.ndarray, rl: int) -> np.ndarray:
    """J_MO: the toe's linear Jacobian in the leg's base frame, for many states at once.

    `q` is (…, 3) in the observer convention; the result is (…, 3, 3), column j = ∂toe/∂q_j.
    Closed form of the chain above (abad about x at the origin, hip and knee about the abad
    link's y), so that toe forces J_MOᵀ·f = r can be solved on every tick of a long log.
    """
    q = np.asarray(q, dtype=float)
    c0, s0 = np.cos(q[..., 0]), np.sin(q[..., 0])
    c1, s1 = np.cos(q[..., 1]), np.sin(q[..., 1])
    c12, s12 = np.cos(q[..., 1] + q[..., 2]), np.sin(q[..., 1] + q[..., 2])
    hip_y = rl * HIP_OFFSET_M[1]
    # the toe in the abad link's frame is (x, hip_y, z): the knee and toe offsets lie along x,
    # rotated about y; only z (and the derivatives) enter the Jacobian
    kx, tx = KNEE_OFFSET_M[0], TOE_OFFSET_M[0]
    z = -(kx * s1 + tx * s12)
    dx1, dz1 = -(kx * s1 + tx * s12), -(kx * c1 + tx * c12)
    dx2, dz2 = -tx * s12, -tx * c12
    jac = np.empty((*q.shape[:-1], 3, 3))
    # abad: rotating (x, hip_y, z) about x
    jac[..., 0, 0] = 0.0
    jac[..., 1, 0] = -s0 * hip_y - c0 * z
    jac[..., 2, 0] = c0 * hip_y - s0 * z
    for j, (dx, dz) in ((1, (dx1, dz1)), (2, (dx2, dz2))):
        jac[..., 0, j] = dx
        jac[..., 1, j] = -s0 * dz
        jac[..., 2, j] = c0 * dz
    return jac


LEG_ORDER = ("FL", "BL", "FR", "BR")


def toe_forces(q: np.ndarray, r: np.ndarray, rl: int) -> np.ndarray:
    """The toe force f (N, leg base frame) with J_MOᵀ·f = r, as the source publishes it.

    `q` and `r` are (…, 3) in the observer convention. Where J_MO is singular (the knee
    straight), f is the least-squares solution.
    """
    jt = np.swapaxes(toe_jacobian(q, rl), -1, -2)
    rhs = np.asarray(r, dtype=float)[..., None]
    try:
        return np.linalg.solve(jt, rhs)[..., 0]
    except np.linalg.LinAlgError:
        return (np.linalg.pinv(jt) @ rhs)[..., 0]


class EstimatorDynamics:
    """The robot estimator's p and β for a log's Spirit joints, over many samples at once.

    Rows in and out are the log's joints (`joints`); `legs` maps each of FL, BL, FR, BR to its
    (abad, hip, knee) joint names. Inputs are in the log's convention and `signs` takes them to
    the observer's; outputs are the observer convention's p (with the source's quirk) and −β,
    the pair the observer's runners take from a batch dynamics.
    """

    def __init__(self, joints: Sequence[str], legs: Mapping[str, Sequence[str]],
                 signs: np.ndarray) -> None:
        from mboreplay.dynamics import GearedDynamics

        missing = [leg for leg in LEG_ORDER if leg not in legs or len(legs[leg]) != 3]
        if missing:
            raise ModelMismatchError(
                f"the estimator's leg model needs legs {', '.join(LEG_ORDER)} of 3 joints "
                f"(abad, hip, knee); the model's legs: {dict(legs)}"
            )
        self.signs = np.asarray(signs, dtype=float)
        self.rows = {leg: [list(joints).index(n) for n in legs[leg]] for leg in LEG_ORDER}
        by_sign = {rl: GearedDynamics(estimator_leg(rl)) for rl in (-1, 1)}
        self.legs = {leg: by_sign[mirror_sign(leg)] for leg in LEG_ORDER}

    def momentum_beta_rows(self, qt: np.ndarray, qdt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(p, −β), observer convention, J × N each, from log-convention q and q̇ (J × N)."""
        sig = self.signs[:, None]
        q_o, qd_o = qt * sig, qdt * sig
        p = np.zeros_like(q_o)
        minus_beta = np.zeros_like(q_o)
        for leg, rows in self.rows.items():
            p_leg, beta_leg = self.legs[leg].momentum_beta_rows(q_o[rows], qd_o[rows])
            p[rows] = source_momentum(p_leg.T, qd_o[rows].T).T
            minus_beta[rows] = -beta_leg
        return p, minus_beta


def estimator_toe_forces(est: Estimate, log: JointLog) -> dict[str, np.ndarray]:
    """Per policy, (M, 4, 3) toe forces of an estimate on Spirit's legs (LEG_ORDER)."""
    signs = est.config.signs
    q_obs = log.q[est.sample] * signs
    out = {}
    for pol, tau in est.tau_ext.items():
        forces = np.full((len(est.t), len(LEG_ORDER), 3), np.nan)
        for li, leg in enumerate(LEG_ORDER):
            rows = [est.joints.index(j) for j in est.legs[leg]]
            forces[:, li] = toe_forces(q_obs[:, rows], tau[:, rows], mirror_sign(leg))
        out[pol] = forces
    return out


def source_momentum(p: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """The momentum the source computes, M_source·q̇, from the model's p = M·q̇ (…, 3).

    Its hip row misses HIP_KNEE_DEFICIT·q̇_knee. Only the faithful replay uses this.
    """
    out = np.array(p, dtype=float, copy=True)
    out[..., 1] -= HIP_KNEE_DEFICIT * np.asarray(qd, dtype=float)[..., 2]
    return out


def source_mass_matrix(mass: np.ndarray) -> np.ndarray:
    """M as the source uses it (not symmetric), from the model's M (3 × 3)."""
    out = np.array(mass, dtype=float, copy=True)
    out[1, 2] -= HIP_KNEE_DEFICIT
    return out

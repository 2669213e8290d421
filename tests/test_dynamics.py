"""Batch dynamics (p = M q̇ and β = G − Cᵀ q̇ over samples) against pinocchio, one sample at a
time: crba (with armature), computeCoriolisMatrix and computeGeneralizedGravity.

Tolerance 1e-9 (the issue's): both sides are double-precision evaluations of the same rigid-body
quantities in a different order, so they agree to ~1e-13 for these magnitudes (|p| ≲ 10,
|β| ≲ 100).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from mboreplay.dynamics import BatchDynamics, momentum_and_beta
from mboreplay.errors import ModelError
from mboreplay.params import JointParams, Params
from mboreplay.robot import RobotModel

TOL = 1e-9


def pinocchio_reference(robot: RobotModel, q: np.ndarray, qd: np.ndarray
                        ) -> tuple[np.ndarray, np.ndarray]:
    """p and β per sample from pinocchio's own algorithms (angles → its q vector)."""
    model, data = robot.model, robot.model.createData()
    p, beta = np.empty_like(qd), np.empty_like(qd)
    for k in range(len(q)):
        qk = robot.q_from_angles(q[k])
        mass = pin.crba(model, data, qk)  # upper triangle, armature included
        mass = np.triu(mass) + np.triu(mass, 1).T
        cor = pin.computeCoriolisMatrix(model, data, qk, qd[k])
        grav = pin.computeGeneralizedGravity(model, data, qk)
        p[k] = mass @ qd[k]
        beta[k] = grav - cor.T @ qd[k]
    return p, beta


def _random(robot: RobotModel, n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return rng.uniform(-np.pi, np.pi, (n, robot.nv)), rng.uniform(-20, 20, (n, robot.nv))


def _perturbed(robot: RobotModel, seed: int) -> Params:
    """Physically plausible but asymmetric parameters: full inertia tensors, COMs off-axis."""
    rng = np.random.default_rng(seed)
    bodies, joints = {}, {}
    for name, phi in robot.dynamic_parameters().items():
        inertia = pin.Inertia.FromDynamicParameters(phi)
        lever = inertia.lever + rng.uniform(-0.02, 0.02, 3)
        rot = pin.exp3(rng.uniform(-0.5, 0.5, 3))
        about_com = rot @ np.diag(np.abs(np.diag(inertia.inertia)) + 1e-4) @ rot.T
        new = pin.Inertia(inertia.mass * rng.uniform(0.8, 1.3), lever, about_com)
        bodies[name] = new.toDynamicParameters()
        joints[name] = JointParams(0.3, 0.02, float(rng.uniform(0.001, 0.02)))
    return Params(bodies, joints)


def test_spirit_matches_pinocchio_per_sample() -> None:
    robot = RobotModel.load("spirit")
    q, qd = _random(robot, 200, 0)
    for model in (robot, _perturbed(robot, 1).apply(robot)):  # the URDF, then identified
        p, beta = momentum_and_beta(model, q, qd)
        p_ref, beta_ref = pinocchio_reference(model, q, qd)
        assert np.abs(p - p_ref).max() < TOL
        assert np.abs(beta - beta_ref).max() < TOL
        assert np.abs(p_ref).max() > 0.1 and np.abs(beta_ref).max() > 1.0  # not trivially 0
    # armature is in p (on M's diagonal) and not in β: only the diagonal term changes
    heavy = robot.with_parameters(armature=dict.fromkeys(robot.joint_names, 1.0))
    p2, beta2 = momentum_and_beta(heavy, q, qd)
    p1, beta1 = momentum_and_beta(robot, q, qd)
    arm = np.array([robot.armature[n] for n in sorted(robot.joint_names,
                                                        key=robot.v_index.__getitem__)])
    np.testing.assert_allclose(p2 - p1, (1.0 - arm) * qd, atol=1e-12)
    np.testing.assert_allclose(beta2, beta1, atol=1e-12)


def test_legs_are_independent_chains() -> None:
    # Fixed base: M is block-diagonal per leg, so one leg's p and β ignore the others' motion.
    robot = RobotModel.load("spirit")
    q, qd = _random(robot, 50, 2)
    p, beta = momentum_and_beta(robot, q, qd)
    fl = robot.chain("FL").v_idx
    others = np.setdiff1d(np.arange(12), fl)
    q2, qd2 = q.copy(), qd.copy()
    q2[:, others] += 1.0
    qd2[:, others] *= -3.0
    p2, beta2 = momentum_and_beta(robot, q2, qd2)
    np.testing.assert_allclose(p2[:, fl], p[:, fl], atol=1e-12)
    np.testing.assert_allclose(beta2[:, fl], beta[:, fl], atol=1e-12)


GENERAL_URDF = """<robot name="general">
  <link name="base"/>
  {links}
  <joint name="a" type="revolute"><parent link="base"/><child link="l1"/>
    <origin xyz="0.1 -0.2 0.3" rpy="0.3 -0.4 0.5"/><axis xyz="0.3 0.5 -0.8"/>
    <limit lower="-4" upper="4" effort="1" velocity="1"/></joint>
  <joint name="b" type="prismatic"><parent link="l1"/><child link="l2"/>
    <origin xyz="0.2 0.05 0" rpy="0 0.7 0"/><axis xyz="0.6 0 0.8"/>
    <limit lower="-4" upper="4" effort="1" velocity="1"/></joint>
  <joint name="c" type="continuous"><parent link="l2"/><child link="l3"/>
    <origin xyz="0 0.3 0.1" rpy="1.2 0 0.2"/><axis xyz="0 0 -1"/></joint>
  <joint name="d" type="revolute"><parent link="l1"/><child link="l4"/>
    <origin xyz="-0.1 0 0.2"/><axis xyz="1 0 0"/>
    <limit lower="-4" upper="4" effort="1" velocity="1"/></joint>
  <joint name="e" type="revolute"><parent link="l4"/><child link="l5"/>
    <origin xyz="0 0 0.25" rpy="0 0 1.0"/><axis xyz="0 1 0"/>
    <limit lower="-4" upper="4" effort="1" velocity="1"/></joint>
  <transmission name="t"><joint name="e"/><actuator name="m"><mechanicalReduction>9
    </mechanicalReduction><rotorInertia>2e-4</rotorInertia></actuator></transmission>
</robot>"""


def _general(path: Path) -> RobotModel:
    link = ('<link name="{n}"><inertial><origin xyz="{c}" rpy="{r}"/><mass value="{m}"/>'
            '<inertia ixx="{i}" ixy="0.001" ixz="-0.002" iyy="{j}" iyz="0.0015" izz="{k}"/>'
            '</inertial></link>')
    links = "\n".join(link.format(n=f"l{i}", c=f"0.0{i} -0.03 0.1{i}", r=f"0.{i} 0.2 -0.1",
                                  m=0.5 + 0.3 * i, i=0.02 + 0.01 * i, j=0.03, k=0.025)
                      for i in range(1, 6))
    path.write_text(GENERAL_URDF.format(links=links))
    return RobotModel.load(path)


def test_general_tree_matches_pinocchio(tmp_path: Path) -> None:
    # Unaligned and negative axes, rotated joint frames, a prismatic and a continuous joint, a
    # branch (two chains leave l1), full inertia tensors, and armature from a transmission.
    robot = _general(tmp_path / "general.urdf")
    assert robot.armature["e"] == pytest.approx(81 * 2e-4)
    assert robot.continuous_joints == ("c",)
    q, qd = _random(robot, 150, 3)
    p, beta = momentum_and_beta(robot, q, qd)
    p_ref, beta_ref = pinocchio_reference(robot, q, qd)
    assert np.abs(p - p_ref).max() < TOL
    assert np.abs(beta - beta_ref).max() < TOL
    # and with a gravity vector pinocchio was told about (not along −z)
    tilted = robot.with_parameters()
    tilted.model.gravity = pin.Motion(np.array([1.0, -2.0, -9.0, 0.0, 0.0, 0.0]))
    p, beta = BatchDynamics(tilted.model).momentum_beta(q, qd)
    p_ref, beta_ref = pinocchio_reference(tilted, q, qd)
    assert np.abs(beta - beta_ref).max() < TOL


def test_arm_with_locked_joints_matches_pinocchio() -> None:
    arm_joints = [f"panda_joint{i}" for i in range(1, 8)]
    robot = RobotModel.load("panda", joints=arm_joints)  # the finger joints are locked
    assert robot.locked and robot.nv == 7
    q, qd = _random(robot, 100, 4)
    p, beta = momentum_and_beta(robot, q, qd)
    p_ref, beta_ref = pinocchio_reference(robot, q, qd)
    assert np.abs(p - p_ref).max() < TOL
    assert np.abs(beta - beta_ref).max() < TOL


def test_chunks_order_and_scale() -> None:
    robot = RobotModel.load("spirit")
    q, qd = _random(robot, 1000, 5)
    bd = BatchDynamics(robot)
    p, beta = bd.momentum_beta(q, qd)
    p7, beta7 = bd.momentum_beta(q, qd, chunk=7)
    np.testing.assert_array_equal(p7, p)
    np.testing.assert_array_equal(beta7, beta)
    # rows in another order, with a sign per row, folded into the compiled pass
    order = np.random.default_rng(6).permutation(12)
    scale = np.where(np.arange(12) % 3 == 1, -1.0, 1.0)
    mine = BatchDynamics(robot, order, scale)
    po, bo = mine.momentum_beta(q[:, order], qd[:, order])
    np.testing.assert_allclose(po, p[:, order] * scale, atol=1e-13)
    np.testing.assert_allclose(bo, beta[:, order] * scale, atol=1e-13)


def test_frame_positions_match_forward_kinematics(tmp_path: Path) -> None:
    for robot in (RobotModel.load("spirit"), _general(tmp_path / "general.urdf")):
        q, _ = _random(robot, 60, 7)
        frames = [c.foot_frame for c in robot.chains]
        pos = BatchDynamics(robot).frame_positions(q, frames)
        model, data = robot.model, robot.model.createData()
        for k in range(len(q)):
            pin.framesForwardKinematics(model, data, robot.q_from_angles(q[k]))
            for f in frames:
                ref = data.oMf[model.getFrameId(f)].translation
                np.testing.assert_allclose(pos[f][k], ref, atol=1e-12)


def test_unsupported_models_say_why() -> None:
    floating = RobotModel.load("spirit", floating_base=True)
    with pytest.raises(ModelError, match="fixed-base"):
        BatchDynamics(floating)
    with pytest.raises(ValueError, match="N × 12"):
        BatchDynamics(RobotModel.load("spirit")).momentum_beta(np.zeros((3, 11)),
                                                               np.zeros((3, 11)))

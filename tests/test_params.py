"""Parameter files round-trip, and applying them changes exactly the dynamics they name."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from mboreplay.errors import ConfigError, ModelMismatchError
from mboreplay.params import JointParams, Params
from mboreplay.robot import RobotModel


def test_yaml_roundtrip_and_apply(tmp_path: Path) -> None:
    robot = RobotModel.load("spirit")
    phi = robot.dynamic_parameters()
    knee = "1"
    heavier = phi[knee].copy()
    heavier[:4] *= 1.2  # 20 % more mass at the same COM: m and m·c scale together
    heavier[4:] *= 1.2
    params = Params(
        {knee: heavier}, {knee: JointParams(0.44, 0.02, 0.02)}, {knee: "lower0"}, {"method": "test"}
    )
    back = Params.load(params.save(tmp_path / "p.yaml"))
    np.testing.assert_array_equal(back.bodies[knee], heavier)
    assert back.joints[knee] == JointParams(0.44, 0.02, 0.02)
    changed = back.apply(robot)
    assert changed.armature[knee] == pytest.approx(0.02)
    assert robot.armature[knee] == pytest.approx(12**2 * 1e-4)  # the original is untouched
    q = np.full(robot.nq, 0.3)
    # Independent check: scaling one body's parameters by s scales its own gravity term by s
    # (the knee's gravity torque depends only on the lower leg's mass and COM).
    g0 = robot.gravity(q)[robot.v_index[knee]]
    g1 = changed.gravity(q)[robot.v_index[knee]]
    assert g1 == pytest.approx(1.2 * g0, rel=1e-12)
    inertia = changed.model.inertias[changed.model.getJointId(knee)]
    assert inertia.mass == pytest.approx(
        1.2 * robot.model.inertias[robot.model.getJointId(knee)].mass
    )
    assert isinstance(inertia, pin.Inertia)


def test_bad_files_and_unknown_joints(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("bodies: {x: {m: 1}}\n")
    with pytest.raises(ConfigError, match=r"bad\.yaml"):
        Params.load(bad)
    with pytest.raises(ConfigError, match="not found"):
        Params.load(tmp_path / "none.yaml")
    robot = RobotModel.load("spirit")
    with pytest.raises(ModelMismatchError, match="99"):
        Params({"99": np.ones(10)}).apply(robot)

"""Tests of mboreplay.robot: loading, chains, name mapping, locking and dynamics wrappers."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from mboreplay.errors import ConfigError, ModelError, ModelMismatchError
from mboreplay.log import JointLog, LogMeta
from mboreplay.robot import (
    KNOWN_MODELS,
    LEG_NAMES,
    Chain,
    RobotModel,
    default_model,
    model_for_log,
)

SHARED = Path(__file__).resolve().parents[2] / "shared" / "thirdparty"
QUAD_SDK_URDF = SHARED / "quad-sdk" / "spirit.urdf"
KINOVA_URDF = SHARED / "kinova_gen3" / "kinovaGen3.urdf"

SPIRIT_LEGS = {
    "FL": ("8", "0", "1"),
    "BL": ("9", "2", "3"),
    "FR": ("10", "4", "5"),
    "BR": ("11", "6", "7"),
}
SPIRIT_LOG_ORDER = [j for leg in SPIRIT_LEGS.values() for j in leg]  # RobotState.joints order

# Exact-arithmetic comparisons: pinocchio vs pinocchio (same algorithm, same numbers) or
# pinocchio vs hand-derived closed forms differ by floating-point rounding only.
EXACT = 1e-12


@pytest.fixture(scope="module")
def spirit() -> RobotModel:
    return RobotModel.load("spirit")


def _angles(model: RobotModel, log_names: list[str], values: np.ndarray) -> np.ndarray:
    """Log columns (in the log's own order) placed into model order by name."""
    out = np.zeros(len(model.joint_names))
    pos = {n: i for i, n in enumerate(model.joint_names)}
    for name, value in zip(log_names, values, strict=True):
        out[pos[name]] = value
    return out


def _spirit_q(model: RobotModel, leg_angles: dict[str, tuple[float, float, float]]) -> np.ndarray:
    """A configuration from (abad, hip, knee) per leg; legs not given are at 0."""
    q = np.zeros(model.nq)
    for leg, angles in leg_angles.items():
        for name, a in zip(SPIRIT_LEGS[leg], angles, strict=True):
            q[model.q_index[name]] = a
    return q


# ----------------------------------------------------------------------------- spirit
def test_spirit_joints_and_legs(spirit: RobotModel) -> None:
    assert spirit.name == "spirit"
    assert spirit.path.name == "spirit.urdf"
    assert spirit.path.is_file()
    assert len(spirit.joint_names) == 12
    assert sorted(spirit.joint_names, key=int) == [str(i) for i in range(12)]
    assert spirit.nq == spirit.nv == 12
    assert spirit.is_legged
    assert [c.name for c in spirit.chains] == list(LEG_NAMES)
    assert spirit.legs == SPIRIT_LEGS
    assert [c.foot_frame for c in spirit.chains] == ["toe0", "toe1", "toe2", "toe3"]
    assert spirit.warnings == []
    assert spirit.locked == {}
    for c in spirit.chains:
        assert isinstance(c, Chain)
        assert list(c.v_idx) == [spirit.v_index[j] for j in c.joints]
        assert list(c.q_idx) == [spirit.q_index[j] for j in c.joints]
    assert spirit.body_names_of_chain("FL") == ("hip0", "upper0", "lower0", "toe0")
    assert spirit.body_names_of_chain(spirit.chain("BR")) == ("hip3", "upper3", "lower3", "toe3")


def test_spirit_total_mass() -> None:
    # DOMAIN.md: 7.388 + 4 * (0.575 + 0.792 + 0.096 + 0.015) = 13.300 kg. With a fixed base
    # pinocchio puts the body into the universe's inertia, which computeTotalMass skips, so
    # weigh the floating-base model (and check the fixed one adds up to the same).
    floating = RobotModel.load("spirit", floating_base=True)
    assert pin.computeTotalMass(floating.model) == pytest.approx(13.3, abs=0.1)
    fixed = RobotModel.load("spirit")
    fixed_total = sum(inertia.mass for inertia in fixed.model.inertias)
    assert fixed_total == pytest.approx(pin.computeTotalMass(floating.model), abs=EXACT)


def test_spirit_armature_from_transmissions(spirit: RobotModel) -> None:
    # N^2 * 1e-4 kg m^2: 36e-4 for abad and hip (N = 6), 144e-4 for the knee (N = 12).
    for abad, hip, knee in SPIRIT_LEGS.values():
        assert spirit.armature[abad] == pytest.approx(0.0036, abs=EXACT)
        assert spirit.armature[hip] == pytest.approx(0.0036, abs=EXACT)
        assert spirit.armature[knee] == pytest.approx(0.0144, abs=EXACT)
        assert (spirit.reduction[abad], spirit.reduction[hip], spirit.reduction[knee]) == (6, 6, 12)
    arm = np.array(spirit.model.armature)
    assert all(arm[spirit.v_index[n]] == spirit.armature[n] for n in spirit.joint_names)


def test_spirit_fl_toe_by_hand(spirit: RobotModel) -> None:
    # From DOMAIN.md / our URDF: abad "8" at (0.2263, 0.07, 0) from the body, hip "0" at
    # (0, 0.10098, 0) from the abad link, knee "1" at (-0.206, 0, 0) from the upper leg and
    # the toe at (+0.206, 0, 0) from the knee; every link frame is parallel to the body at
    # q = 0. So at q = 0 the leg is folded flat and the toe sits exactly at the hip joint:
    # (0.2263, 0.07 + 0.10098, 0) = (0.2263, 0.17098, 0).
    hip = np.array([0.2263, 0.17098, 0.0])
    assert np.allclose(spirit.foot_position(np.zeros(12), "FL"), hip, atol=EXACT)
    # Hip pi/2 about -y turns the upper leg (-x) to point down (-z): knee at hip - 0.206 z.
    # Knee pi/2 about +y then turns the lower leg (+x in its frame) to point forward (+x).
    q = _spirit_q(spirit, {"FL": (0.0, np.pi / 2, np.pi / 2)})
    expected = hip + np.array([0.206, 0.0, -0.206])
    assert np.allclose(spirit.foot_position(q, "FL"), expected, atol=EXACT)
    # Abad a about +x swings the folded leg's 0.10098 m offset in the y-z plane.
    a = 0.4
    q = _spirit_q(spirit, {"FL": (a, 0.0, 0.0)})
    expected = np.array([0.2263, 0.07 + 0.10098 * np.cos(a), 0.10098 * np.sin(a)])
    assert np.allclose(spirit.foot_position(q, "FL"), expected, atol=EXACT)


def test_spirit_mirror_symmetry(spirit: RobotModel) -> None:
    # Right legs mirror y, and the axes are not mirrored (abad +x, hip -y, knee +y on every
    # leg). Mirroring in y flips rotations about x and keeps those about y, so FR with the
    # abad negated is FL mirrored. BL is FL moved back by 2 * 0.2263 m.
    rng = np.random.default_rng(1)
    mirror = np.diag([1.0, -1.0, 1.0])
    for _ in range(20):
        a, h, k = rng.uniform(-1.5, 1.5, 3)
        q = _spirit_q(
            spirit, {"FL": (a, h, k), "FR": (-a, h, k), "BL": (a, h, k), "BR": (-a, h, k)}
        )
        fl = spirit.foot_position(q, "FL")
        assert np.allclose(spirit.foot_position(q, "FR"), mirror @ fl, atol=EXACT)
        bl = spirit.foot_position(q, "BL")
        assert np.allclose(bl, fl - np.array([2 * 0.2263, 0, 0]), atol=EXACT)
        assert np.allclose(spirit.foot_position(q, "BR"), mirror @ bl, atol=EXACT)


def test_mass_matrix_symmetric_pd_and_crba(spirit: RobotModel) -> None:
    rng = np.random.default_rng(2)
    data = spirit.model.createData()
    for _ in range(10):
        q = rng.uniform(-np.pi, np.pi, spirit.nq)
        M = spirit.mass_matrix(q)
        assert np.array_equal(M, M.T)
        assert np.linalg.eigvalsh(M).min() > 0
        upper = pin.crba(spirit.model, data, q)
        assert np.allclose(M, np.triu(upper) + np.triu(upper, 1).T, atol=EXACT, rtol=0)
        bare = spirit.mass_matrix(q, include_armature=False)
        assert np.allclose(M - bare, np.diag(spirit.model.armature), atol=EXACT, rtol=0)


def test_coriolis_and_gravity(spirit: RobotModel) -> None:
    rng = np.random.default_rng(3)
    q = rng.uniform(-1, 1, spirit.nq)
    v = rng.uniform(-3, 3, spirit.nv)
    # Mdot = C + C^T; central difference along v, error O(dt^2 * |d3M|) ~ 1e-9 here.
    dt = 1e-5
    Mdot = (spirit.mass_matrix(q + v * dt) - spirit.mass_matrix(q - v * dt)) / (2 * dt)
    C = spirit.coriolis(q, v)
    assert np.allclose(Mdot, C + C.T, atol=1e-7)
    tau0 = pin.rnea(spirit.model, spirit.model.createData(), q, np.zeros(12), np.zeros(12))
    assert np.allclose(spirit.gravity(q), tau0, atol=EXACT)
    # Wrappers return copies, not views into the shared pinocchio data.
    G = spirit.gravity(q)
    spirit.gravity(np.zeros(12))
    assert np.allclose(G, tau0, atol=EXACT)


def test_floating_base_feet_in_root_frame() -> None:
    fixed = RobotModel.load("spirit")
    floating = RobotModel.load("spirit", floating_base=True)
    assert (floating.nq, floating.nv) == (19, 18)
    assert floating.joint_names == fixed.joint_names
    assert floating.legs == SPIRIT_LEGS
    rng = np.random.default_rng(4)
    angles = rng.uniform(-1, 1, 12)
    q = floating.q_from_angles(angles)
    q[:3] = (1.0, -2.0, 0.3)
    q[3:7] = pin.Quaternion(pin.rpy.rpyToMatrix(0.2, -0.1, 0.7)).coeffs()
    for leg in LEG_NAMES:
        assert np.allclose(
            floating.foot_position(q, leg), fixed.foot_position(angles, leg), atol=EXACT
        )


# --------------------------------------------------------------------- name mapping
def test_shuffled_log_joints_map_by_name() -> None:
    rng = np.random.default_rng(5)
    log_names = list(rng.permutation(SPIRIT_LOG_ORDER))
    model = RobotModel.load("spirit", joints=log_names)
    assert set(model.joint_names) == set(SPIRIT_LOG_ORDER)
    assert model.warnings == []
    assert model.legs == SPIRIT_LEGS
    # A log row: FL hip and knee at pi/2, the rest 0, in the log's shuffled column order.
    row = np.array([np.pi / 2 if n in ("0", "1") else 0.0 for n in log_names])
    q = model.q_from_angles(_angles(model, log_names, row))
    expected = np.array([0.2263 + 0.206, 0.17098, -0.206])  # see test_spirit_fl_toe_by_hand
    assert np.allclose(model.foot_position(q, "FL"), expected, atol=EXACT)
    assert np.allclose(model.foot_position(q, "FR"), [0.2263, -0.17098, 0.0], atol=EXACT)


def test_unknown_log_joint_lists_both_sets() -> None:
    with pytest.raises(ModelMismatchError) as err:
        RobotModel.load("spirit", joints=[*SPIRIT_LOG_ORDER[:11], "FL_knee"])
    msg = str(err.value)
    assert "\n" not in msg
    assert "'FL_knee'" in msg
    assert all(f"'{n}'" in msg for n in SPIRIT_LOG_ORDER)  # the model's 12 names
    assert "spirit" in msg


def test_no_shared_joint_and_long_lists_are_cut() -> None:
    log = [f"joint_{i}" for i in range(40)]
    with pytest.raises(ModelMismatchError) as err:
        RobotModel.load("spirit", joints=log)
    msg = str(err.value)
    assert "share no name" in msg
    assert "\n" not in msg
    assert "'joint_0'" in msg
    assert "'joint_39'" not in msg
    assert "+28 more" in msg
    assert "'8'" in msg
    assert len(msg) < 600
    with pytest.raises(ModelMismatchError):
        RobotModel.load("spirit", joints=[])
    with pytest.raises(ModelMismatchError, match="twice"):
        RobotModel.load("spirit", joints=[*SPIRIT_LOG_ORDER, "8"])


def test_lock_errors() -> None:
    with pytest.raises(ModelMismatchError, match=r"'knee'.*model joints"):
        RobotModel.load("spirit", lock={"knee": 0.3})
    with pytest.raises(ModelMismatchError, match="no joint"):
        RobotModel.load("spirit", lock=dict.fromkeys(SPIRIT_LOG_ORDER, 0.0))
    with pytest.raises(ModelMismatchError, match="the log has"):
        RobotModel.load("spirit", joints=SPIRIT_LOG_ORDER, lock={"1": 0.3})


def test_missing_joints_are_locked_at_lock_values(spirit: RobotModel) -> None:
    # The log lacks the FL knee ("1"), locked at 1.0 rad, and the BR leg, locked at 0.
    log = [n for n in SPIRIT_LOG_ORDER if n not in ("1", "11", "6", "7")]
    model = RobotModel.load("spirit", joints=log, lock={"1": 1.0})
    assert set(model.joint_names) == set(log)
    assert model.locked == {"1": 1.0, "11": 0.0, "6": 0.0, "7": 0.0}
    assert len(model.warnings) == 4
    assert any("'1'" in w and "1" in w for w in model.warnings)
    # Chains keep their names and feet from the full tree; BR is gone, FL lost its knee.
    assert model.legs == {"FL": ("8", "0"), "BL": ("9", "2", "3"), "FR": ("10", "4", "5")}
    assert model.chain("FL").foot_frame == "toe0"
    # Independent check: locking joint k at theta is the full model at q_k = theta with
    # q_dot_k = 0, so positions agree and M is the full M with row and column k removed.
    rng = np.random.default_rng(6)
    angles = rng.uniform(-1, 1, len(model.joint_names))
    q_full = np.zeros(12)
    for name, a in zip(model.joint_names, angles, strict=True):
        q_full[spirit.q_index[name]] = a
    q_full[spirit.q_index["1"]] = 1.0
    q = model.q_from_angles(angles)
    for leg in ("FL", "BL", "FR"):
        assert np.allclose(
            model.foot_position(q, leg), spirit.foot_position(q_full, leg), atol=EXACT
        )
    keep = [spirit.v_index[n] for n in model.joint_names]
    M_full = spirit.mass_matrix(q_full)
    assert np.allclose(model.mass_matrix(q), M_full[np.ix_(keep, keep)], atol=EXACT)
    assert model.armature["0"] == pytest.approx(0.0036)


def test_lock_without_joints_list() -> None:
    model = RobotModel.load("spirit", lock={"5": -0.5})
    assert "5" not in model.joint_names
    assert len(model.joint_names) == 11
    assert model.locked == {"5": -0.5}
    assert model.warnings == ["joint '5' locked at -0.5 (lock=)"]


# ---------------------------------------------------------------------- loading errors
def test_bad_specs_raise_model_error(tmp_path: Path) -> None:
    with pytest.raises(ModelError) as err:
        RobotModel.load("spot")
    msg = str(err.value)
    assert "'spot'" in msg
    assert all(n in msg for n in KNOWN_MODELS)
    missing = tmp_path / "nope.urdf"
    with pytest.raises(ModelError, match=re.escape(str(missing))) as err:
        RobotModel.load(missing)
    assert "spirit" in str(err.value)
    with pytest.raises(ModelError, match="no such file"):
        RobotModel.load(str(missing))
    broken = tmp_path / "broken.urdf"
    broken.write_text("<robot name='x'><link name='a'>")
    with pytest.raises(ModelError) as err:
        RobotModel.load(broken)
    msg = str(err.value)
    assert str(broken) in msg
    assert "\n" not in msg
    assert not isinstance(err.value, ModelMismatchError)


# ------------------------------------------------------- a small arm with a known M(q)
_TWO_LINK = """<?xml version="1.0"?>
<robot name="two_link">
  <link name="base"/>
  <link name="link1">
    <inertial><origin xyz="0.25 0 0"/><mass value="1"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.3"/></inertial>
  </link>
  <link name="link2">
    <inertial><origin xyz="0.25 0 0"/><mass value="1"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.2"/></inertial>
  </link>
  <link name="tip"/>
  <joint name="shoulder" type="continuous">
    <parent link="base"/><child link="link1"/><axis xyz="0 0 1"/>
  </joint>
  <joint name="elbow" type="revolute">
    <parent link="link1"/><child link="link2"/><origin xyz="0.5 0 0"/><axis xyz="0 0 1"/>
    <limit effort="10" velocity="10" lower="-3" upper="3"/>
  </joint>
  <joint name="tip_joint" type="fixed">
    <parent link="link2"/><child link="tip"/><origin xyz="0.5 0 0"/>
  </joint>
  <transmission name="t_shoulder" type="pr2_mechanism_model/SimpleTransmission">
    <joint name="shoulder"/><actuator name="m1"/>
    <mechanicalReduction>50</mechanicalReduction><rotorInertia>2e-5</rotorInertia>
  </transmission>
  <transmission name="t_elbow">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="elbow"/>
    <actuator name="m2"><mechanicalReduction>30</mechanicalReduction></actuator>
  </transmission>
</robot>
"""


def test_two_link_arm_continuous_joint_and_known_mass_matrix(tmp_path: Path) -> None:
    # The planar 2-link arm of ext_observer (m = 1, l = 0.5, lc = 0.25, I = 0.3 and 0.2 about
    # the COM, axes z); its M(q) is the textbook closed form.
    path = tmp_path / "two_link.urdf"
    path.write_text(_TWO_LINK)
    arm = RobotModel.load(path, joints=["elbow", "shoulder"])
    assert arm.name == "two_link"
    assert arm.joint_names == ("shoulder", "elbow")
    assert arm.continuous_joints == ("shoulder",)
    assert (arm.nq, arm.nv) == (3, 2)
    assert [(c.name, c.joints, c.foot_frame) for c in arm.chains] == [
        ("arm", ("shoulder", "elbow"), "tip")
    ]
    assert list(arm.chains[0].q_idx) == [0, 1, 2]
    assert list(arm.chains[0].v_idx) == [0, 1]
    assert not arm.is_legged
    assert arm.legs == {}
    # Old-style transmission (values in <transmission>): 50^2 * 2e-5 = 0.05. The elbow has a
    # reduction but no rotor inertia, so no armature.
    assert arm.armature == {"shoulder": pytest.approx(0.05), "elbow": 0.0}
    assert arm.reduction == {"shoulder": 50.0, "elbow": 30.0}
    angles = np.array([[0.3, -1.1], [np.pi - 0.01, 2.0], [-2.5, 0.0]])
    q = arm.q_from_angles(angles)
    assert q.shape == (3, 3)
    assert np.allclose(q[:, :2], np.c_[np.cos(angles[:, 0]), np.sin(angles[:, 0])], atol=EXACT)
    assert np.allclose(arm.angles_from_q(q), angles, atol=EXACT)
    assert arm.q_from_angles(angles[0]).shape == (3,)
    m, l1, lc, i1, i2 = 1.0, 0.5, 0.25, 0.3, 0.2
    for (q1, q2), qi in zip(angles, q, strict=True):
        c2 = np.cos(q2)
        m12 = i2 + m * (lc**2 + l1 * lc * c2)
        expected = np.array(
            [
                [i1 + i2 + m * lc**2 + m * (l1**2 + lc**2 + 2 * l1 * lc * c2), m12],
                [m12, i2 + m * lc**2],
            ]
        )
        assert np.allclose(arm.mass_matrix(qi, include_armature=False), expected, atol=EXACT)
        tip = np.array(
            [l1 * np.cos(q1) + 0.5 * np.cos(q1 + q2), l1 * np.sin(q1) + 0.5 * np.sin(q1 + q2), 0.0]
        )
        assert np.allclose(arm.foot_position(qi, "arm"), tip, atol=EXACT)
    with pytest.raises(ModelError, match="no chain"):
        arm.chain("FL")


# ------------------------------------------------------------ example-robot-data models
_PREFIXES = {  # the leg's own naming in each URDF: the independent truth for FL/BL/FR/BR
    "FL": ("FL", "LF"),
    "BL": ("RL", "LH", "HL"),
    "FR": ("FR", "RF"),
    "BR": ("RR", "RH", "HR"),
}
QUADRUPEDS = ["go1", "go2", "a1", "b1", "solo12", "anymal", "anymal_c", "hyq"]


@pytest.mark.parametrize("name", QUADRUPEDS)
def test_named_quadrupeds_have_four_legs_matching_their_names(name: str) -> None:
    model = RobotModel.load(name)
    assert model.is_legged
    assert [c.name for c in model.chains] == list(LEG_NAMES)
    for leg, joints in model.legs.items():
        assert len(joints) == 3
        for j in joints:
            assert j.upper().startswith(_PREFIXES[leg]), (name, leg, j)
        assert model.chain(leg).foot_frame.upper().startswith(_PREFIXES[leg])
    M = model.mass_matrix(np.zeros(model.nq))
    assert np.linalg.eigvalsh(M).min() > 0


def test_go1_defects_do_not_break_loading() -> None:
    # go1's `base` link has a singular inertia (1e-6 in every entry) and its joints carry
    # <dynamics damping friction>; pinocchio fuses base into the trunk and reads the tags
    # into model.damping / model.friction, which no wrapper method uses.
    for floating in (False, True):
        go1 = RobotModel.load("go1", floating_base=floating)
        assert np.any(np.array(go1.model.friction) > 0)
        q = pin.neutral(go1.model)
        assert np.linalg.eigvalsh(go1.mass_matrix(q)).min() > 0
    # Its transmissions give reduction 1 and no rotor inertia, hence no armature.
    assert set(go1.reduction.values()) == {1.0}
    assert set(go1.armature.values()) == {0.0}


def test_panda_arm_with_fingers_locked() -> None:
    arm_joints = [f"panda_joint{i}" for i in range(1, 8)]
    panda = RobotModel.load("panda", joints=arm_joints[::-1])
    assert panda.joint_names == tuple(arm_joints)
    assert [(c.name, c.joints) for c in panda.chains] == [("arm", tuple(arm_joints))]
    assert not panda.is_legged
    assert panda.legs == {}
    assert panda.locked == {"panda_finger_joint1": 0.0, "panda_finger_joint2": 0.0}
    assert len(panda.warnings) == 2
    assert all("panda_finger_joint" in w and "not in the log" in w for w in panda.warnings)
    # Leaf: the TCP frame (as in the unlocked tree; fingers do not change the foot).
    full = RobotModel.load("panda")
    assert panda.chain("arm").foot_frame == full.chain("arm").foot_frame == "panda_hand_tcp"
    assert [c.joints for c in full.chains][1:] == [
        ("panda_finger_joint1",),
        ("panda_finger_joint2",),
    ]
    # Locking at 0.03 m moves the fingers' mass, which M sees (about 0.015 kg each).
    opened = RobotModel.load(
        "panda", joints=arm_joints, lock={"panda_finger_joint1": 0.03, "panda_finger_joint2": 0.03}
    )
    q = np.zeros(7)
    assert not np.allclose(opened.mass_matrix(q), panda.mass_matrix(q), atol=1e-6)


# --------------------------------------------------------------------- third-party URDFs
@pytest.mark.skipif(not QUAD_SDK_URDF.is_file(), reason=f"{QUAD_SDK_URDF} is absent")
def test_quad_sdk_urdf_matches_ours(spirit: RobotModel) -> None:
    theirs = RobotModel.load(QUAD_SDK_URDF)
    assert [(c.name, c.joints, c.foot_frame) for c in theirs.chains] == [
        (c.name, c.joints, c.foot_frame) for c in spirit.chains
    ]
    # Quad-SDK's transmissions give reduction 1 and no rotor inertia: no armature.
    assert set(theirs.armature.values()) == {0.0}
    # DOMAIN.md rounds the hip inertia to 4 digits (0.00066963541 -> 6.696e-4, i.e. 3.5e-8;
    # 0.0008696875 -> 8.697e-4), so M entries differ by a few 1e-8 at most: allow 1e-6.
    rng = np.random.default_rng(7)
    for _ in range(10):
        q = rng.uniform(-np.pi, np.pi, 12)
        ours = spirit.mass_matrix(q, include_armature=False)
        assert np.allclose(theirs.mass_matrix(q), ours, atol=1e-6, rtol=0)
        assert np.allclose(theirs.gravity(q), spirit.gravity(q), atol=1e-9)
        for leg in LEG_NAMES:
            assert np.allclose(
                theirs.foot_position(q, leg), spirit.foot_position(q, leg), atol=EXACT
            )
    # Theirs adds two 0.1 g text links: total masses agree to 1e-3 kg.
    floating = RobotModel.load(QUAD_SDK_URDF, floating_base=True)
    assert pin.computeTotalMass(floating.model) == pytest.approx(13.3, abs=1e-3)


def _kinova_with_gripper(tmp_path: Path) -> Path:
    """The Kinova URDF with its gripper block out of the comment that hides it.

    In the stored file the Robotiq gripper (and the transmissions) sit inside one XML
    comment, after some commented-out camera links; keep the comment only around those.
    """
    text = KINOVA_URDF.read_text()
    start = text.index("<!--", text.index('<joint name="end_effector"'))
    gripper = text.index('<joint name="gripper_base_joint"')
    end = text.rindex("-->")
    path = tmp_path / "kinova_gripper.urdf"
    path.write_text(text[:start] + text[gripper:end] + text[end + 3 :])
    return path


@pytest.mark.skipif(not KINOVA_URDF.is_file(), reason=f"{KINOVA_URDF} is absent")
def test_kinova_continuous_joints_and_locked_gripper(tmp_path: Path) -> None:
    arm_joints = tuple(f"joint_{i}" for i in range(1, 8))
    kinova = RobotModel.load(KINOVA_URDF, joints=list(arm_joints))
    assert kinova.joint_names == arm_joints
    assert kinova.continuous_joints == ("joint_1", "joint_3", "joint_5", "joint_7")
    assert (kinova.nq, kinova.nv) == (11, 7)
    assert [c.name for c in kinova.chains] == ["arm"]
    assert kinova.warnings == []  # the stored file's gripper is commented out
    rng = np.random.default_rng(8)
    angles = rng.uniform(-np.pi, np.pi, 7)
    q = kinova.q_from_angles(angles)
    assert np.allclose(kinova.angles_from_q(q), angles, atol=EXACT)
    turned = kinova.q_from_angles(angles + 2 * np.pi * np.array([1, 0, -1, 0, 1, 0, 2]))
    assert np.allclose(kinova.mass_matrix(turned), kinova.mass_matrix(q), atol=EXACT)
    # With the gripper present, the log's 7 arm joints lock its 6 (mimic) joints.
    gripper = RobotModel.load(_kinova_with_gripper(tmp_path), joints=list(arm_joints))
    assert gripper.joint_names == arm_joints
    assert [(c.name, c.joints) for c in gripper.chains] == [("arm", arm_joints)]
    assert len(gripper.locked) == 6
    assert len(gripper.warnings) == 6
    assert "finger_joint" in gripper.locked
    assert gripper.chain("arm").foot_frame == "robotiq_arg2f_base_link"
    # The gripper's mass now rides on the last link.
    assert np.abs(gripper.gravity(q) - kinova.gravity(q)).max() > 0.1


# ---------------------------------------------------------------------------- MuJoCo
def test_mujoco_imports_our_urdf_with_the_same_mass_matrix(spirit: RobotModel) -> None:
    mujoco = pytest.importorskip("mujoco")
    mj = mujoco.MjModel.from_xml_string(spirit.path.read_text())
    assert mj.nv == 12  # no floating joint in the URDF: fixed base
    assert float(mj.body_mass.sum()) == pytest.approx(13.3, abs=1e-9)
    assert np.all(mj.dof_frictionloss == 0)  # no <dynamics friction> in our URDF
    assert np.all(mj.dof_armature == 0)  # MuJoCo ignores transmissions
    spheres = [
        (mj.body(mj.geom_bodyid[g]).name, mj.geom_size[g][0])
        for g in range(mj.ngeom)
        if mj.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE
    ]
    assert sorted(spheres) == [(f"toe{i}", pytest.approx(0.02)) for i in range(4)]
    dof = [int(mj.joint(name).dofadr[0]) for name in spirit.joint_names]
    qpos = [int(mj.joint(name).qposadr[0]) for name in spirit.joint_names]
    data = mujoco.MjData(mj)
    rng = np.random.default_rng(9)
    # Same inertias, two implementations of the same algebra: agreement to rounding; 1e-6
    # leaves room for MuJoCo's float parsing.
    for q in [np.zeros(12), *rng.uniform(-1.5, 1.5, (3, 12))]:
        data.qpos[qpos] = q
        mujoco.mj_forward(mj, data)
        M = np.zeros((mj.nv, mj.nv))
        mujoco.mj_fullM(mj, data, M)
        ours = spirit.mass_matrix(q, include_armature=False)
        assert np.allclose(M[np.ix_(dof, dof)], ours, atol=1e-6, rtol=0)


def test_default_model_by_profile() -> None:
    def log(profile: str) -> JointLog:
        n, j = 3, len(SPIRIT_LOG_ORDER)
        z = np.zeros((n, j))
        meta = LogMeta(profile=profile, path=f"x.{profile}")
        return JointLog(np.arange(n) * 0.002, 0, tuple(SPIRIT_LOG_ORDER), z, z, z, meta=meta)

    assert default_model(log("quad-sdk")) == "spirit"
    assert model_for_log(None, log("quad-sdk")).legs == SPIRIT_LEGS
    with pytest.raises(ConfigError, match=r"x\.csv: no robot model for a csv log; give --model"):
        model_for_log(None, log("csv"))

"""The estimator's leg model against the known answers made by running Quad-SDK's own code.

`thirdparty/quad-sdk/estimator_dynamics.csv` holds 400 leg states (both mirror signs, q̇ = 0 in
every fifth row) with the M (as the source uses it, not symmetric), β and toe Jacobian J_MO that
the source's generated closed forms return. The bounds are the source's own numerical
inconsistencies (DOMAIN.md §3a), not slack: its M[0][2] and M[2][0] differ by up to 1.3e-9, its
knee β departs from the model by up to 8e-6 Nm (the rotors' tiny products of inertia at speed).
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from mboreplay.quadsdk_leg import (
    GEARS,
    HIP_KNEE_DEFICIT,
    LINK_PHI,
    ROTOR_PHI,
    TOE_FRAME,
    estimator_leg,
    inertia_from_source,
    mirror_sign,
    source_mass_matrix,
    source_momentum,
    toe_jacobian,
)
from mboreplay.rotors import Rotor, with_rotors


def _known_answers(thirdparty: Path) -> list[dict[str, float]]:
    path = thirdparty / "quad-sdk" / "estimator_dynamics.csv"
    if not path.is_file():
        pytest.skip(f"{path} is absent")
    with path.open() as f:
        return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(f)]


def _matrix(row: dict[str, float], key: str) -> np.ndarray:
    return np.array([[row[f"{key}{i}{j}"] for j in range(3)] for i in range(3)])


def test_known_answers_on_all_400_states(thirdparty: Path) -> None:
    rows = _known_answers(thirdparty)
    assert len(rows) == 400
    legs = {rl: estimator_leg(rl) for rl in (-1, 1)}
    err_m = err_beta = err_jac = 0.0
    for row in rows:
        leg = legs[int(row["RL"])]
        q = np.array([row[f"q{i}"] for i in range(3)])
        qd = np.array([row[f"qd{i}"] for i in range(3)])
        err_m = max(err_m, np.abs(source_mass_matrix(leg.mass_matrix(q)) - _matrix(row, "M")).max())
        beta = np.array([row[f"beta{i}"] for i in range(3)])
        err_beta = max(err_beta, np.abs(leg.beta(q, qd) - beta).max())
        err_jac = max(err_jac, np.abs(leg.point_jacobian(q, TOE_FRAME) - _matrix(row, "J")).max())
    assert err_m < 1e-8  # kg·m²: the source's M[0][2] vs M[2][0] asymmetry is 1.3e-9
    assert err_beta < 2e-5  # Nm: the source's knee β is 8e-6 from the exact model at speed
    assert err_jac < 1e-12  # m: both are exact kinematics
    assert err_beta > 1e-7  # the rotors' products of inertia are really in the known answers


def test_the_quirk_is_needed_and_only_in_m12(thirdparty: Path) -> None:
    """Without the quirk, M[1][2] is off by exactly the deficit; every other entry agrees."""
    row = _known_answers(thirdparty)[1]
    q = np.array([row[f"q{i}"] for i in range(3)])
    exact = estimator_leg(int(row["RL"])).mass_matrix(q)
    diff = exact - _matrix(row, "M")
    assert diff[1, 2] == pytest.approx(HIP_KNEE_DEFICIT, abs=1e-9)
    diff[1, 2] = 0.0
    assert np.abs(diff).max() < 1e-8
    assert pytest.approx(7.4628e-4, rel=1e-12) == HIP_KNEE_DEFICIT


def test_source_momentum_is_source_matrix_times_velocity() -> None:
    leg = estimator_leg(1)
    rng = np.random.default_rng(3)
    for _ in range(5):
        q, qd = rng.uniform(-1, 1, 3), rng.uniform(-10, 10, 3)
        m = leg.mass_matrix(q)
        np.testing.assert_allclose(source_momentum(m @ qd, qd), source_mass_matrix(m) @ qd,
                                   rtol=0, atol=1e-15)


def test_mirror_sign_and_symmetry() -> None:
    """Mirroring y leaves M's diagonal and the xz-plane quantities alone (the leg's symmetry)."""
    assert [mirror_sign(leg) for leg in ("FL", "BL", "FR", "BR")] == [-1, -1, 1, 1]
    q = np.array([0.3, 0.8, -1.4])
    left, right = estimator_leg(-1), estimator_leg(1)
    flip = np.array([-1.0, 1.0, 1.0])  # mirroring y reverses the abad angle's effect
    np.testing.assert_allclose(left.mass_matrix(q * flip), np.outer(flip, flip) *
                               right.mass_matrix(q), atol=1e-9)


def test_rotor_body_reduces_to_armature_on_its_spin_axis() -> None:
    """A point-symmetric rotor at the joint axis adds exactly G²·I_spin to its joint (armature).

    An analytic case: one pendulum link on a revolute y joint with a rotor of spin inertia I at
    gear G carried by the world. M = I_link + G²·I; β = gravity only (the carrier does not move).
    """
    chain = pin.Model()
    jid = chain.addJoint(0, pin.JointModelRY(), pin.SE3.Identity(), "j")
    link = pin.Inertia(2.0, np.array([0.3, 0.0, 0.0]), np.diag([0.01, 0.02, 0.03]))
    chain.appendBodyToJoint(jid, link, pin.SE3.Identity())
    spin, gear = 3e-5, 9.0
    rotor = pin.Inertia(0.2, np.zeros(3), np.diag([1e-5, spin, 1e-5]))
    geared = with_rotors(chain, [Rotor("j", gear, rotor)])
    for q in (0.0, 0.7, -2.0):
        m = geared.mass_matrix(np.array([q]))
        assert m[0, 0] == pytest.approx(0.02 + 2.0 * 0.3**2 + gear**2 * spin, rel=1e-12)
        beta = geared.beta(np.array([q]), np.array([5.0]))
        # 2 kg at 0.3 m along x, gravity −z: gravity's torque about +y is +m·g·l·cos(q), and
        # G is the torque that holds it, −m·g·l·cos(q); a world-carried rotor adds nothing
        assert beta[0] == pytest.approx(-2.0 * 9.81 * 0.3 * np.cos(q), rel=1e-12)
    assert geared.gear_map.shape == (2, 1) and sorted(geared.gear_map[:, 0]) == [1.0, gear]


def test_with_rotors_keeps_the_model_when_rotors_are_massless() -> None:
    """On the Spirit URDF: zero-inertia rotors change neither M, β nor any frame."""
    from mboreplay.robot import RobotModel

    robot = RobotModel.load("spirit")
    model = robot.model
    zero = pin.Inertia(0.0, np.zeros(3), np.zeros((3, 3)))
    rotors = [Rotor(name, 6.0, zero) for name in robot.joint_names]
    geared = with_rotors(model, rotors)
    rng = np.random.default_rng(0)
    q, v = rng.uniform(-0.5, 0.5, model.nq), rng.uniform(-3, 3, model.nv)
    np.testing.assert_allclose(geared.mass_matrix(q), robot.mass_matrix(q), atol=1e-12)
    data = model.createData()
    beta = pin.computeGeneralizedGravity(model, data, q) - pin.computeCoriolisMatrix(
        model, data, q, v).T @ v
    np.testing.assert_allclose(geared.beta(q, v), beta, atol=1e-12)
    assert {f.name for f in model.frames} <= {f.name for f in geared.model.frames}


def test_link_and_rotor_numbers_are_physical() -> None:
    """Every body of the estimator's leg is physically consistent (pseudo-inertia ⪰ 0)."""
    for phi in (*LINK_PHI, *ROTOR_PHI):
        for rl in (-1, 1):
            inertia = inertia_from_source(phi, rl)
            j = pin.PseudoInertia.FromInertia(inertia).toMatrix()
            assert np.linalg.eigvalsh(j).min() > -1e-12
    assert GEARS == (6.0, 6.0, 12.0)


def test_closed_form_toe_jacobian_equals_known_answers(thirdparty: Path) -> None:
    rows = _known_answers(thirdparty)
    for rl in (-1, 1):
        mine = [r for r in rows if int(r["RL"]) == rl]
        q = np.array([[r[f"q{i}"] for i in range(3)] for r in mine])
        known = np.array([_matrix(r, "J") for r in mine])
        assert np.abs(toe_jacobian(q, rl) - known).max() < 1e-12  # m: exact kinematics both


def test_closed_form_toe_jacobian_equals_pinocchio() -> None:
    rng = np.random.default_rng(7)
    q = rng.uniform(-3, 3, (50, 3))
    for rl in (-1, 1):
        leg = estimator_leg(rl)
        batch = toe_jacobian(q, rl)
        for k in range(len(q)):
            np.testing.assert_allclose(batch[k], leg.point_jacobian(q[k], TOE_FRAME), atol=1e-14)

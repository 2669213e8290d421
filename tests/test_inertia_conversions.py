"""Inertial-parameter conversions and physical-consistency checks against independent truths:
pinocchio's own PseudoInertia / Inertia / URDF parser, closed forms, and textbook bodies."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from identification.consistency import (
    check_body,
    ellipsoid_margin,
    ellipsoid_matrix,
    is_consistent,
    nearest_consistent,
    triangle_inequalities_hold,
)
from identification.ellipsoids import min_volume_ellipsoid
from identification.inertia import (
    ORDERS,
    inertia_matrix,
    phi_from_parts,
    phi_from_pseudo_inertia,
    phi_from_urdf_inertial,
    pseudo_inertia,
    pseudo_inertia_map,
    reorder,
    rotation_rpy,
    transform_phi,
    urdf_inertial,
)

# Same formulas evaluated by two codes: agreement to rounding of O(1) numbers.
EXACT = 1e-12


def _random_bodies(n: int, seed: int = 0) -> list[pin.Inertia]:
    """Physical bodies: boxes of random size and mass, rotated and moved off their COM."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        box = pin.Inertia.FromBox(rng.uniform(0.1, 5), *rng.uniform(0.01, 0.5, 3))
        M = pin.SE3(pin.exp3(rng.normal(size=3)), rng.normal(scale=0.2, size=3))
        out.append(M.act(box))
    return out


def test_pseudo_inertia_matches_pinocchio_both_ways() -> None:
    assert hasattr(pin, "PseudoInertia")  # present in pin 4.1
    for inertia in [*_random_bodies(20), pin.Inertia.Random()]:
        phi = inertia.toDynamicParameters()
        J_pin = pin.PseudoInertia.FromDynamicParameters(phi).toMatrix()
        np.testing.assert_allclose(pseudo_inertia(phi), J_pin, atol=EXACT)
        np.testing.assert_allclose(phi_from_pseudo_inertia(J_pin), phi, atol=EXACT)
        back = pin.PseudoInertia.FromMatrix(pseudo_inertia(phi)).toDynamicParameters()
        np.testing.assert_allclose(back, phi, atol=EXACT)
        # the linear map used by the programs is the same conversion
        np.testing.assert_allclose(
            pseudo_inertia_map() @ J_pin.reshape(-1, order="F"), phi, atol=EXACT
        )


def test_point_mass_closed_form() -> None:
    # A point mass m at c: J = m·[c; 1][c; 1]ᵀ, Ī = m(|c|²I − c·cᵀ).
    m, c = 2.5, np.array([0.1, -0.2, 0.3])
    phi = phi_from_parts(m, m * c, m * (c @ c * np.eye(3) - np.outer(c, c)))
    v = np.append(c, 1.0)
    np.testing.assert_allclose(pseudo_inertia(phi), m * np.outer(v, v), atol=EXACT)
    # pinocchio's order: m, mc, Ixx Ixy Iyy Ixz Iyz Izz
    im = inertia_matrix(phi)
    np.testing.assert_allclose(
        phi[4:], [im[0, 0], im[0, 1], im[1, 1], im[0, 2], im[1, 2], im[2, 2]]
    )
    assert check_body(phi).consistent  # a point mass is the boundary of the physical set
    assert abs(check_body(phi).min_eig_normalised) < 1e-12


def _urdf_with(mass: float, xyz: str, rpy: str, inertia: dict[str, float]) -> str:
    attrs = " ".join(f'{k}="{v!r}"' for k, v in inertia.items())
    return f"""<robot name="one">
  <link name="base"/>
  <link name="body"><inertial><origin xyz="{xyz}" rpy="{rpy}"/><mass value="{mass!r}"/>
    <inertia {attrs}/></inertial></link>
  <joint name="j" type="revolute"><parent link="base"/><child link="body"/>
    <axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="1" velocity="1"/></joint>
</robot>"""


def test_urdf_inertial_against_pinocchio_parser() -> None:
    rng = np.random.default_rng(1)
    for _ in range(10):
        box = pin.Inertia.FromBox(rng.uniform(0.1, 3), *rng.uniform(0.02, 0.4, 3))
        ic = box.inertia
        com, rpy = rng.normal(scale=0.1, size=3), rng.uniform(-3, 3, 3)
        names = {
            "ixx": ic[0, 0],
            "ixy": ic[0, 1],
            "ixz": ic[0, 2],
            "iyy": ic[1, 1],
            "iyz": ic[1, 2],
            "izz": ic[2, 2],
        }
        xml = _urdf_with(
            box.mass,
            " ".join(repr(float(v)) for v in com),
            " ".join(repr(float(v)) for v in rpy),
            {k: float(v) for k, v in names.items()},
        )
        model = pin.buildModelFromXML(xml)
        assert model.inertias[1].mass == pytest.approx(box.mass)  # the XML was parsed
        phi_pin = model.inertias[1].toDynamicParameters()
        phi = phi_from_urdf_inertial(box.mass, com, ic, rpy)
        np.testing.assert_allclose(phi, phi_pin, atol=EXACT)
        # back to a URDF inertial (rpy = 0): pinocchio's lever and inertia about the COM
        m, c, i_com = urdf_inertial(phi)
        assert m == pytest.approx(model.inertias[1].mass, abs=EXACT)
        np.testing.assert_allclose(c, model.inertias[1].lever, atol=EXACT)
        np.testing.assert_allclose(i_com, model.inertias[1].inertia, atol=EXACT)
        np.testing.assert_allclose(i_com, rotation_rpy(rpy) @ ic @ rotation_rpy(rpy).T, atol=EXACT)


def test_rotation_rpy_is_urdf_convention() -> None:
    # URDF: fixed-axis roll, pitch, yaw = pinocchio's rpyToMatrix.
    for rpy in ([0.3, -0.2, 1.1], [3.0, 1.4, -2.0]):
        np.testing.assert_allclose(rotation_rpy(rpy), pin.rpy.rpyToMatrix(*rpy), atol=EXACT)


def test_reorder_khalil_by_hand_and_back() -> None:
    phi = _random_bodies(1, 3)[0].toDynamicParameters()
    im = inertia_matrix(phi)
    khalil = np.array(
        [im[0, 0], im[0, 1], im[0, 2], im[1, 1], im[1, 2], im[2, 2], *phi[1:4], phi[0]]
    )
    np.testing.assert_array_equal(reorder(phi, "pinocchio", "khalil"), khalil)
    np.testing.assert_array_equal(reorder(khalil, "khalil", "pinocchio"), phi)
    for order in ORDERS:
        np.testing.assert_array_equal(
            reorder(reorder(phi, "pinocchio", order), order, "pinocchio"), phi
        )
    with pytest.raises(ValueError, match="10 parameters"):
        reorder(np.ones(9), "pinocchio", "khalil")


def test_transform_matches_pinocchio_se3_act() -> None:
    rng = np.random.default_rng(4)
    for inertia in _random_bodies(5, 5):
        M = pin.SE3(pin.exp3(rng.normal(size=3)), rng.normal(size=3))
        np.testing.assert_allclose(
            transform_phi(inertia.toDynamicParameters(), M.rotation, M.translation),
            M.act(inertia).toDynamicParameters(),
            atol=1e-11,
        )
    # a massless, inertialess link stays zero (pinocchio would divide by the mass)
    np.testing.assert_array_equal(transform_phi(np.zeros(10), np.eye(3), np.ones(3)), np.zeros(10))


@pytest.mark.parametrize(
    "inertia",
    [
        pin.Inertia.FromBox(1.0, 0.2, 0.1, 0.05),
        pin.Inertia.FromCylinder(0.5, 0.02, 0.3),
        pin.Inertia.FromEllipsoid(2.0, 0.1, 0.2, 0.3),
        pin.Inertia.FromSphere(0.1, 0.01),
        pin.SE3(pin.exp3(np.array([0.3, 0.2, 0.1])), np.array([0.1, 0.0, -0.2])).act(
            pin.Inertia.FromBox(3.0, 0.3, 0.05, 0.05)
        ),
    ],
)
def test_real_bodies_are_consistent(inertia: pin.Inertia) -> None:
    phi = inertia.toDynamicParameters()
    chk = check_body(phi)
    assert chk.consistent and chk.min_eig > 0 and chk.triangle_margin > 0
    assert triangle_inequalities_hold(phi)
    assert nearest_consistent(phi) == (pytest.approx(phi), False)  # left alone


def test_triangle_inequality_violation_is_inconsistent() -> None:
    # Principal moments (1, 1, 3)·1e-3: I_xx + I_yy = 2e-3 < I_zz. Positive definite, yet no
    # mass distribution has it: Σ_zz = (I_xx + I_yy − I_zz)/2 < 0.
    bad = phi_from_parts(1.0, np.zeros(3), np.diag([1e-3, 1e-3, 3e-3]))
    chk = check_body(bad)
    assert not chk.consistent and chk.min_eig < 0 and chk.triangle_margin < 0
    assert not triangle_inequalities_hold(bad)
    # rotated and moved away from the origin it is just as impossible
    M = pin.SE3(pin.exp3(np.array([0.5, -0.4, 0.2])), np.array([0.3, 0.1, 0.0]))
    assert not is_consistent(M.act(pin.Inertia.FromDynamicParameters(bad)).toDynamicParameters())
    fixed, changed = nearest_consistent(bad)
    assert changed and is_consistent(fixed) and check_body(fixed).min_eig_normalised > 0
    # other impossibilities
    assert not is_consistent(phi_from_parts(-1.0, np.zeros(3), np.eye(3) * 1e-3))
    assert not is_consistent(phi_from_parts(1.0, np.zeros(3), np.diag([1e-3, 1e-3, -1e-4])))
    # a COM far outside a tiny inertia: Schur complement m − hᵀΣ⁻¹h < 0
    assert not is_consistent(phi_from_parts(1.0, np.array([1.0, 0, 0]), np.eye(3) * 1e-3))


def test_consistency_agrees_with_triangle_test_at_random() -> None:
    # Two independent characterisations of physical inertias must agree away from the
    # boundary: J ⪰ 0 versus principal moments ≥ 0 with the triangle inequalities.
    rng = np.random.default_rng(7)
    agree = 0
    for _ in range(300):
        moments = rng.uniform(-0.2, 1.0, 3)
        R = pin.exp3(rng.normal(size=3))
        c = rng.normal(scale=0.3, size=3)
        m = rng.uniform(0.1, 2.0)
        i_com = R @ np.diag(moments) @ R.T
        phi = phi_from_parts(m, m * c, i_com + m * (c @ c * np.eye(3) - np.outer(c, c)))
        s = np.sort(moments)
        if min(s[0], s[0] + s[1] - s[2]) and abs(s[0] + s[1] - s[2]) > 1e-6 and abs(s[0]) > 1e-6:
            assert is_consistent(phi) == triangle_inequalities_hold(phi)
            agree += 1
    assert agree > 250


def test_bounding_ellipsoid_of_a_box() -> None:
    # The minimum-volume ellipsoid around a box's corners has semi-axes √3 × the half sizes
    # (by symmetry it is axis-aligned; scaling the unit cube's circumsphere).
    half = np.array([0.1, 0.05, 0.02])
    corners = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)]) * half
    c, S = min_volume_ellipsoid(corners + np.array([0.3, 0, 0]), tol=1e-10)
    np.testing.assert_allclose(c, [0.3, 0, 0], atol=1e-6)
    np.testing.assert_allclose(
        np.sqrt(np.sort(np.linalg.eigvalsh(S))), np.sort(np.sqrt(3) * half), rtol=1e-4
    )
    Q = ellipsoid_matrix(c, S)
    box = pin.SE3(np.eye(3), np.array([0.3, 0, 0])).act(pin.Inertia.FromBox(1.0, *(2 * half)))
    assert ellipsoid_margin(box.toDynamicParameters(), Q) > 0
    # the same mass as a point 1 m away is outside
    c_far = np.array([1.3, 0, 0])
    far = phi_from_parts(1.0, c_far, c_far @ c_far * np.eye(3) - np.outer(c_far, c_far))
    assert ellipsoid_margin(far, Q) < 0

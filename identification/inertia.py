"""Conversions between the forms a rigid body's 10 inertial parameters take.

- φ, pinocchio's order (`pin.Inertia.toDynamicParameters`): m [kg], m·c [kg·m] (3), then
  Ixx, Ixy, Iyy, Ixz, Iyz, Izz [kg·m²] about the body (joint) frame origin, not the COM.
- J, the 4×4 pseudo-inertia J = [[Σ, h], [hᵀ, m]] with h = m·c and Σ = ½·tr(Ī)·I₃ − Ī, Ī the
  inertia about the frame origin. Σ = ∫ x xᵀ dρ is the second moment of the mass, so a real
  mass distribution has J ⪰ 0; J is linear in φ.
- The URDF <inertial>: mass, the COM (the origin's xyz) and the inertia about the COM in the
  axes of the origin's rpy.
- Other orders: Khalil's (XX XY XZ YY YZ ZZ MX MY MZ M, used by SymPyBotics and many
  identification codes) and the same with the mass first. Convert explicitly with `reorder`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from mboreplay.params import PARAM_NAMES

#: Named parameter orders; every name is one of PARAM_NAMES (pinocchio's names).
ORDERS: dict[str, tuple[str, ...]] = {
    "pinocchio": PARAM_NAMES,
    "khalil": ("Ixx", "Ixy", "Ixz", "Iyy", "Iyz", "Izz", "mc_x", "mc_y", "mc_z", "m"),
    "mass-first-khalil": ("m", "mc_x", "mc_y", "mc_z", "Ixx", "Ixy", "Ixz", "Iyy", "Iyz", "Izz"),
}

# (row, col) of the 3×3 inertia for each inertia entry of φ
_INERTIA_ENTRIES = ((0, 0), (0, 1), (1, 1), (0, 2), (1, 2), (2, 2))


def reorder(values: Sequence[float] | np.ndarray, source: str, target: str) -> np.ndarray:
    """The same 10 parameters, from order `source` to order `target` (names in ORDERS)."""
    src, dst = ORDERS[source], ORDERS[target]
    v = np.asarray(values, dtype=float)
    if v.shape[-1] != 10:
        raise ValueError(f"expected 10 parameters, got {v.shape[-1]}")
    return v[..., [src.index(n) for n in dst]]


def inertia_matrix(phi: np.ndarray) -> np.ndarray:
    """Ī (3×3, kg·m²) about the frame origin, from φ."""
    phi = np.asarray(phi, dtype=float)
    out = np.empty((3, 3))
    for k, (i, j) in enumerate(_INERTIA_ENTRIES):
        out[i, j] = out[j, i] = phi[4 + k]
    return out


def phi_from_parts(mass: float, first_moment: np.ndarray, inertia: np.ndarray) -> np.ndarray:
    """φ from m (kg), h = m·c (kg·m) and Ī about the frame origin (kg·m², symmetrised)."""
    i = 0.5 * (np.asarray(inertia, dtype=float) + np.asarray(inertia, dtype=float).T)
    return np.array(
        [mass, *np.asarray(first_moment, dtype=float)] + [i[a, b] for a, b in _INERTIA_ENTRIES]
    )


def pseudo_inertia(phi: np.ndarray) -> np.ndarray:
    """The 4×4 pseudo-inertia J of φ."""
    phi = np.asarray(phi, dtype=float)
    inertia = inertia_matrix(phi)
    J = np.empty((4, 4))
    J[:3, :3] = 0.5 * np.trace(inertia) * np.eye(3) - inertia
    J[:3, 3] = J[3, :3] = phi[1:4]
    J[3, 3] = phi[0]
    return J


def phi_from_pseudo_inertia(J: np.ndarray) -> np.ndarray:
    """φ from a 4×4 pseudo-inertia (symmetrised first); inverse of `pseudo_inertia`."""
    J = 0.5 * (np.asarray(J, dtype=float) + np.asarray(J, dtype=float).T)
    sigma = J[:3, :3]
    return phi_from_parts(J[3, 3], J[:3, 3], np.trace(sigma) * np.eye(3) - sigma)


def pseudo_inertia_map() -> np.ndarray:
    """P (10×16) with φ = P·vec(J), vec column-major; used to write programs in J."""
    P = np.zeros((10, 16))
    for k in range(16):
        E = np.zeros(16)
        E[k] = 1.0
        P[:, k] = phi_from_pseudo_inertia(E.reshape(4, 4, order="F"))
    return P


def transform_phi(phi: np.ndarray, rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    """φ of a body given in frame B, expressed in frame A where x_A = R·x_B + p.

    J_A = T·J_B·Tᵀ with T = [[R, p], [0, 1]]: the pseudo-inertia is the second moment of
    the homogeneous coordinates, so it moves by congruence (valid for m = 0 too).
    """
    T = np.eye(4)
    T[:3, :3] = rotation
    T[:3, 3] = translation
    return phi_from_pseudo_inertia(T @ pseudo_inertia(phi) @ T.T)


def rotation_rpy(rpy: Sequence[float] | np.ndarray) -> np.ndarray:
    """URDF's fixed-axis roll-pitch-yaw: R = Rz(yaw)·Ry(pitch)·Rx(roll)."""
    r, p, y = (float(a) for a in rpy)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def phi_from_urdf_inertial(
    mass: float,
    com: Sequence[float] | np.ndarray,
    inertia_com: np.ndarray,
    rpy: Sequence[float] | np.ndarray = (0.0, 0.0, 0.0),
) -> np.ndarray:
    """φ from a URDF <inertial>: mass (kg), COM (m), inertia about the COM (kg·m²).

    The inertia is in the axes rotated by `rpy` from the link frame; the parallel-axis
    theorem moves it to the origin.
    """
    c = np.asarray(com, dtype=float)
    R = rotation_rpy(rpy)
    i_com = R @ (0.5 * (np.asarray(inertia_com) + np.asarray(inertia_com).T)) @ R.T
    i_origin = i_com + mass * (float(c @ c) * np.eye(3) - np.outer(c, c))
    return phi_from_parts(mass, mass * c, i_origin)


def urdf_inertial(phi: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """(mass kg, COM m, inertia about the COM kg·m², link axes: rpy = 0) of φ.

    A body with no mass (m ≤ 0) has no COM: it gives the COM at the origin and Ī as is.
    """
    phi = np.asarray(phi, dtype=float)
    m = float(phi[0])
    if m <= 0.0:
        return m, np.zeros(3), inertia_matrix(phi)
    c = phi[1:4] / m
    return m, c, inertia_matrix(phi) - m * (float(c @ c) * np.eye(3) - np.outer(c, c))

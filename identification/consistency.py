"""Physical consistency of inertial parameters: the pseudo-inertia test J ⪰ 0, and repairs.

φ is physically consistent (some mass density realises it) exactly when its pseudo-inertia J
(see `identification.inertia`) is positive semidefinite. That is equivalent to m ≥ 0 and the
inertia about the COM being positive semidefinite with principal moments that satisfy the
triangle inequalities I₁ + I₂ ≥ I₃ (Wensing, Kim & Slotine 2017). J's entries mix kg, kg·m
and kg·m², so the test is made on a scale-free congruent copy (Sylvester's law of inertia
keeps the signs of the eigenvalues): J̃ = D·J·D with D = diag(1/ℓ, 1/ℓ, 1/ℓ, 1)/√m and ℓ the
radius of gyration √(tr Σ / m), so J̃₄₄ = 1 and tr Σ̃ = 1.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from identification.inertia import phi_from_pseudo_inertia, pseudo_inertia, urdf_inertial

#: Tolerance on the scale-free smallest eigenvalue (J̃ has unit trace scale): solvers meet
#: their constraints to about 1e-8, rounding of a consistent φ gives ~1e-15.
CONSISTENCY_TOL = 1e-7


@dataclass(frozen=True)
class BodyCheck:
    """The consistency figures of one body."""

    mass_kg: float
    min_eig: float  # smallest eigenvalue of J, SI (mixed units, as reported in the literature)
    min_eig_normalised: float  # smallest eigenvalue of the scale-free J̃
    triangle_margin: float  # min over axes of (I₁ + I₂ − I₃) / tr(I_com); ≥ 0 when physical
    consistent: bool


def normalised_pseudo_inertia(J: np.ndarray) -> np.ndarray | None:
    """The scale-free J̃ (see the module doc), or None when m ≤ 0 or tr Σ ≤ 0."""
    J = 0.5 * (np.asarray(J, dtype=float) + np.asarray(J, dtype=float).T)
    m = J[3, 3]
    tr = float(np.trace(J[:3, :3]))
    if m <= 0.0 or tr <= 0.0:
        return None
    length = np.sqrt(tr / m)
    d = np.array([1 / length, 1 / length, 1 / length, 1.0]) / np.sqrt(m)
    return J * np.outer(d, d)


def check_body(phi: np.ndarray, tol: float = CONSISTENCY_TOL) -> BodyCheck:
    """Consistency figures of φ (pinocchio order)."""
    J = pseudo_inertia(phi)
    min_eig = float(np.linalg.eigvalsh(J)[0])
    Jn = normalised_pseudo_inertia(J)
    min_n = float(np.linalg.eigvalsh(Jn)[0]) if Jn is not None else -np.inf
    m, _, i_com = urdf_inertial(phi)
    moments = np.linalg.eigvalsh(i_com)
    total = float(moments.sum())
    if total > 0:
        margin = float(
            min(moments[(k + 1) % 3] + moments[(k + 2) % 3] - moments[k] for k in range(3)) / total
        )
    else:
        margin = -np.inf
    return BodyCheck(float(m), min_eig, min_n, margin, bool(min_n >= -tol))


def is_consistent(phi: np.ndarray, tol: float = CONSISTENCY_TOL) -> bool:
    """Whether φ is physically consistent (J ⪰ 0, tested scale-free to `tol`)."""
    return check_body(phi, tol).consistent


def triangle_inequalities_hold(phi: np.ndarray, tol: float = 1e-12) -> bool:
    """M > 0, principal moments ≥ 0 and I₁ + I₂ ≥ I₃ for each axis (an independent test)."""
    m, _, i_com = urdf_inertial(phi)
    moments = np.linalg.eigvalsh(i_com)
    scale = max(float(np.abs(moments).max()), 1e-300)
    ok_tri = all(
        moments[(k + 1) % 3] + moments[(k + 2) % 3] - moments[k] >= -tol * scale for k in range(3)
    )
    return bool(m > 0 and moments[0] >= -tol * scale and ok_tri)


def nearest_consistent(phi: np.ndarray, floor: float = 1e-4) -> tuple[np.ndarray, bool]:
    """φ with the eigenvalues of its scale-free J̃ raised to at least `floor`; (φ', changed).

    Used to turn a URDF prior that is not strictly physical (a triangle inequality broken,
    a flat body) into a strictly positive definite J₀, which the log-det divergence needs.
    A body with no positive mass, or no inertia, becomes a 1 g sphere of 1 cm radius at its
    COM: nothing about its shape is known.
    """
    phi = np.asarray(phi, dtype=float)
    J = pseudo_inertia(phi)
    Jn = normalised_pseudo_inertia(J)
    if Jn is None:
        m = phi[0] if phi[0] > 0 else 1e-3
        c = phi[1:4] / phi[0] if phi[0] > 0 else np.zeros(3)
        r = 0.01
        sigma = m * (0.2 * r * r * np.eye(3) + np.outer(c, c))  # uniform sphere about origin
        J1 = np.block([[sigma, (m * c)[:, None]], [(m * c)[None, :], np.array([[m]])]])
        return phi_from_pseudo_inertia(J1), True
    w, V = np.linalg.eigh(Jn)
    if w[0] >= floor:
        return phi.copy(), False
    Jn1 = (V * np.maximum(w, floor)) @ V.T
    m = J[3, 3]
    length = np.sqrt(np.trace(J[:3, :3]) / m)
    d = np.sqrt(m) * np.array([length, length, length, 1.0])
    return phi_from_pseudo_inertia(Jn1 * np.outer(d, d)), True


def ellipsoid_matrix(center: np.ndarray, shape: np.ndarray) -> np.ndarray:
    """Q (4×4) with tr(Q·J) ≥ 0 the bounding condition for {x : (x−c)ᵀ S⁻¹ (x−c) ≤ 1}.

    tr(Q·J) = ∫ (1 − (x−c)ᵀS⁻¹(x−c)) dρ: a mass distribution inside the ellipsoid satisfies
    it (Wensing et al. 2017); S is the shape matrix (semi-axes² on its eigenvalues).
    """
    S_inv = np.linalg.inv(np.asarray(shape, dtype=float))
    c = np.asarray(center, dtype=float)
    Q = np.empty((4, 4))
    Q[:3, :3] = -S_inv
    Q[:3, 3] = Q[3, :3] = S_inv @ c
    Q[3, 3] = 1.0 - c @ S_inv @ c
    return Q


def ellipsoid_margin(phi: np.ndarray, Q: np.ndarray) -> float:
    """tr(Q·J)/m: ≥ 0 when φ's second moments fit the ellipsoid (dimensionless)."""
    return float(np.trace(Q @ pseudo_inertia(phi)) / max(float(phi[0]), 1e-300))

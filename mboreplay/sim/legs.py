"""Analytic kinematics of a Spirit leg (abad about x, hip about −y, knee about +y).

Positions are of the toe centre relative to the abad joint, in the torso frame. With thigh and
shin of equal length l, in the leg's sagittal plane (x forward, z up) the toe is at
x = D·sin γ, z = −D·cos γ with D = 2l·sin(θ_knee/2) and γ = θ_hip − θ_knee/2; the abad
rotation then turns that plane about x, offset sideways by the hip's lateral offset.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

LINK_M = 0.206
HIP_OFFSET_Y = 0.10098
ABAD_X = 0.2263
ABAD_Y = 0.07


@dataclass(frozen=True)
class LegGeometry:
    """Where one leg's abad joint sits, and which way its hip offset points."""

    index: int  # 0 FL, 1 BL, 2 FR, 3 BR

    @property
    def front(self) -> bool:
        """A front leg (FL, FR)."""
        return self.index in (0, 2)

    @property
    def left(self) -> bool:
        """A left leg (FL, BL)."""
        return self.index in (0, 1)

    @property
    def abad_pos(self) -> np.ndarray:
        """Abad joint position in the torso frame (m)."""
        return np.array([ABAD_X if self.front else -ABAD_X, ABAD_Y if self.left else -ABAD_Y, 0])

    @property
    def hip_offset(self) -> float:
        """Lateral offset of the hip from the abad axis (m), + to the left."""
        return HIP_OFFSET_Y if self.left else -HIP_OFFSET_Y


def fk(geom: LegGeometry, q: np.ndarray) -> np.ndarray:
    """Toe position relative to the abad joint, torso frame (m), for (abad, hip, knee)."""
    a, h, k = q
    d = 2 * LINK_M * np.sin(k / 2)
    g = h - k / 2
    xs, zs = d * np.sin(g), -d * np.cos(g)
    y0 = geom.hip_offset
    return np.array([xs, y0 * np.cos(a) - zs * np.sin(a), y0 * np.sin(a) + zs * np.cos(a)])


def ik(geom: LegGeometry, p: np.ndarray, knee_forward: bool = False) -> np.ndarray:
    """(abad, hip, knee) placing the toe at `p` (relative to the abad joint, torso frame).

    `knee_forward` picks the other knee branch (knee ahead of the hip, DOMAIN.md §5).
    Unreachable targets are pulled onto the workspace boundary.
    """
    x, y, z = p
    y0 = geom.hip_offset
    r2 = y * y + z * z
    zs = -np.sqrt(max(r2 - y0 * y0, 1e-8))
    abad = np.arctan2(z, y) - np.arctan2(zs, y0)
    abad = (abad + np.pi) % (2 * np.pi) - np.pi
    dist = min(np.hypot(x, zs), 2 * LINK_M * 0.999)
    knee = 2 * np.arcsin(dist / (2 * LINK_M))
    if knee_forward:
        knee = -knee
    d = 2 * LINK_M * np.sin(knee / 2)
    gamma = np.arctan2(x / d, -zs / d)
    hip = (gamma + knee / 2 + np.pi / 2) % (2 * np.pi) - np.pi / 2  # into [−π/2, 3π/2)
    return np.array([abad, hip, knee])


def jacobian(geom: LegGeometry, q: np.ndarray, eps: float = 1e-6) -> np.ndarray:
    """∂(toe position)/∂q (3 × 3), by central differences of the closed-form `fk`."""
    jac = np.zeros((3, 3))
    for i in range(3):
        dq = np.zeros(3)
        dq[i] = eps
        jac[:, i] = (fk(geom, q + dq) - fk(geom, q - dq)) / (2 * eps)
    return jac

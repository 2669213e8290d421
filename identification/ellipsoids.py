"""Bounding ellipsoids of bodies from the URDF's collision (else visual) primitives.

A body's mass lies inside its geometry, so its pseudo-inertia satisfies tr(Q_e·J) ≥ 0 for
any ellipsoid that contains the geometry (Wensing, Kim & Slotine 2017), a constraint that
bounds the COM and the inertia far more tightly than J ⪰ 0 alone. The ellipsoid here is the
minimum-volume one around points sampled on the boxes, cylinders and spheres of the moving
link and of the links merged into its body (Khachiyan's algorithm), inflated by the sampling
error. Meshes are not read: a body with a mesh gets no ellipsoid. An ellipsoid that does
not contain the URDF prior's own second moments (the URDF inertia and geometry disagree) is
grown until it does, with a warning, so the prior stays feasible.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin

from identification.consistency import ellipsoid_margin, ellipsoid_matrix
from identification.inertia import rotation_rpy
from identification.regressor import Layout
from mboreplay.robot import RobotModel

_RIM = 24  # points per circle on a cylinder rim
_INFLATE = 1.0 / np.cos(np.pi / _RIM)  # a polygon of _RIM sides inscribes the circle
_GROW = 1.1
_MAX_GROW_STEPS = 60


def _sphere_points(r: float) -> np.ndarray:
    d = np.array(
        [
            [x, y, z]
            for x in (-1, 0, 1)
            for y in (-1, 0, 1)
            for z in (-1, 0, 1)
            if (x, y, z) != (0, 0, 0)
        ],
        dtype=float,
    )
    return r * d / np.linalg.norm(d, axis=1, keepdims=True)


def _primitive_points(geom: ET.Element) -> np.ndarray | None:
    """Points on a URDF <geometry>'s primitive, in its own frame (None for a mesh)."""
    box, cyl, sph = geom.find("box"), geom.find("cylinder"), geom.find("sphere")
    if box is not None:
        half = 0.5 * np.array([float(v) for v in box.get("size", "0 0 0").split()])
        signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)])
        return signs * half
    if cyl is not None:
        r, h = float(cyl.get("radius", "0")), float(cyl.get("length", "0"))
        a = np.linspace(0, 2 * np.pi, _RIM, endpoint=False)
        rim = np.column_stack([r * np.cos(a), r * np.sin(a)])
        return np.vstack([np.column_stack([rim, np.full(_RIM, z)]) for z in (-h / 2, h / 2)])
    if sph is not None:
        return _sphere_points(float(sph.get("radius", "0")))
    return None


def _link_points(link: ET.Element) -> np.ndarray | None:
    """Sampled points of a link's collision (else visual) primitives, in the link frame.

    None when one of them is a mesh; an empty array when it has none.
    """
    elements = link.findall("collision") or link.findall("visual")
    pts = []
    for el in elements:
        geom = el.find("geometry")
        if geom is None:
            continue
        p = _primitive_points(geom)
        if p is None:
            return None
        origin = el.find("origin")
        xyz = np.array(
            [
                float(v)
                for v in (origin.get("xyz", "0 0 0") if origin is not None else "0 0 0").split()
            ]
        )
        rpy = [
            float(v)
            for v in (origin.get("rpy", "0 0 0") if origin is not None else "0 0 0").split()
        ]
        pts.append(p @ rotation_rpy(rpy).T + xyz)
    return np.vstack(pts) if pts else np.zeros((0, 3))


def min_volume_ellipsoid(points: np.ndarray, tol: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
    """(center, shape S) of the minimum-volume ellipsoid {x: (x−c)ᵀS⁻¹(x−c) ≤ 1}.

    It encloses the points (Khachiyan 1996). Flat point sets get a 1 mm thickness.
    """
    P = np.asarray(points, dtype=float)
    spread = P - P.mean(axis=0)
    _, s, Vt = np.linalg.svd(spread, full_matrices=True)
    thin = np.zeros(3)
    thin[: len(s)] = s
    if (thin < 1e-9).any():  # pad flat directions
        extra = [P + 1e-3 * Vt[k] for k in range(3) if thin[k] < 1e-9]
        extra += [P - 1e-3 * Vt[k] for k in range(3) if thin[k] < 1e-9]
        P = np.vstack([P, *extra])
    n = len(P)
    Q = np.vstack([P.T, np.ones(n)])
    u = np.full(n, 1.0 / n)
    for _ in range(10_000):
        X = Q @ (u[:, None] * Q.T)
        M = np.einsum("ij,ji->i", Q.T, np.linalg.solve(X, Q))
        j = int(np.argmax(M))
        step = (M[j] - 4.0) / (4.0 * (M[j] - 1.0))
        if step <= tol:
            break
        u *= 1.0 - step
        u[j] += step
    c = P.T @ u
    S = 3.0 * (P.T @ (u[:, None] * P) - np.outer(c, c))
    return c, S


def body_ellipsoids(
    robot: RobotModel, prior: np.ndarray, layout: Layout
) -> tuple[dict[str, np.ndarray], list[str]]:
    """Body (joint) → Q_e (4×4) of its bounding ellipsoid in the joint frame, and warnings."""
    from identification.urdf_out import attached_links, moving_links

    root = ET.parse(robot.path).getroot()
    links = {str(el.get("name")): el for el in root.iter("link")}
    moving = moving_links(robot)
    attached = attached_links(robot, root)
    out: dict[str, np.ndarray] = {}
    warnings: list[str] = []
    for body in layout.bodies:
        parts = [(moving[body], pin.SE3.Identity()), *attached[body]]
        pts, mesh = [], False
        for name, M in parts:
            p = _link_points(links[name])
            if p is None:
                mesh = True
                break
            if len(p):
                pts.append(p @ M.rotation.T + M.translation)
        if mesh or not pts:
            warnings.append(
                f"body {body!r}: no primitive geometry (a mesh, or none); no bounding ellipsoid"
            )
            continue
        c, S = min_volume_ellipsoid(np.vstack(pts))
        S = S * _INFLATE**2
        phi0 = prior[layout.body_slice(body)]
        grown = 1.0
        Q = ellipsoid_matrix(c, S)
        for _ in range(_MAX_GROW_STEPS):
            if ellipsoid_margin(phi0, Q) >= 0:
                break
            grown *= _GROW
            Q = ellipsoid_matrix(c, S * grown**2)
        if ellipsoid_margin(phi0, Q) < 0:
            warnings.append(
                f"body {body!r}: its URDF inertia does not fit any reasonable "
                "ellipsoid around its geometry; no bounding ellipsoid"
            )
            continue
        if grown > 1.0:
            warnings.append(
                f"body {body!r}: bounding ellipsoid grown ×{grown:.2f} to contain "
                "the URDF prior's own mass distribution"
            )
        out[body] = Q
    return out, warnings

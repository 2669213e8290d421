"""Obstacles across the aisle and the force laws of their supports.

Each obstacle is a thin bar along y, on slide joints in x and z, held at its rest point by a
spring whose law depends on the kind: a bungee that softens past 8 cm, a slack-then-taut rope,
a weak wire that breaks, or a rigid beam welded in place. The spring acts along the bar's
deflection from rest, so a cord pushed forward and up pulls back and down, as a real one does.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

#: Anchor positions along the aisle (m, from the robot's start) and cord heights (m).
ANCHORS_X = {"A": 0.9, "B": 1.6, "C": 2.3, "D": 3.0}
HEIGHTS = {"A": 0.127, "B": 0.161, "C": 0.195, "D": 0.229}
BAR_RADIUS = 0.006
BAR_HALF_LENGTH = 0.4
BAR_MASS = 0.05
BAR_DAMPING = 1.5  # N·s/m on each slide: a cord's internal damping and air drag


@dataclass(frozen=True)
class Obstacle:
    """One bar: its kind, anchor, rest position and support law parameters (SI units)."""

    name: str
    kind: str  # bungee, soft, rope, wire, rigid
    x: float
    z: float
    k1: float = 250.0  # N/m up to `knee_m` of deflection
    k2: float = 70.0  # N/m beyond it
    knee_m: float = 0.08
    slack_m: float = 0.0  # rope: free play before it pulls
    break_n: float = float("inf")  # wire: the support fails above this force

    def force(self, deflection: np.ndarray) -> np.ndarray:
        """Support force (N, xz) on the bar for a deflection (m, xz) from rest."""
        d = float(np.hypot(deflection[0], deflection[1]))
        if d < 1e-12:
            return np.zeros(2)
        if self.kind == "rope":
            stretch = max(0.0, d - self.slack_m)
            magnitude = self.k1 * stretch
        elif d <= self.knee_m:
            magnitude = self.k1 * d
        else:
            magnitude = self.k1 * self.knee_m + self.k2 * (d - self.knee_m)
        return -magnitude * np.asarray(deflection) / d

    def to_dict(self) -> dict[str, Any]:
        """For the log's ground_truth/params topic."""
        out = asdict(self)
        if not np.isfinite(self.break_n):
            out["break_n"] = None
        return out


def _bungee(anchor: str, kind: str = "bungee") -> Obstacle:
    k = {"bungee": (250.0, 70.0), "soft": (250.0 / 3, 70.0 / 3)}[kind]
    return Obstacle(
        f"{kind}_{anchor}",
        kind,
        ANCHORS_X[anchor],
        HEIGHTS[anchor],
        k[0],
        k[1],
        knee_m=0.08 * (3 if kind == "soft" else 1),
    )


def _rope(anchor: str) -> Obstacle:
    return Obstacle(
        f"rope_{anchor}",
        "rope",
        ANCHORS_X[anchor],
        HEIGHTS[anchor],
        k1=4000.0,
        k2=4000.0,
        slack_m=0.04,
    )


def _rigid(anchor: str) -> Obstacle:
    return Obstacle(f"rigid_{anchor}", "rigid", ANCHORS_X[anchor], HEIGHTS[anchor])


def _wire(anchor: str) -> Obstacle:
    return Obstacle(
        f"wire_{anchor}",
        "wire",
        ANCHORS_X[anchor],
        HEIGHTS[anchor],
        k1=150.0,
        k2=150.0,
        break_n=3.0,
    )


SCENARIOS: dict[str, tuple[Obstacle, ...]] = {
    "free": (),
    "bungee": tuple(_bungee(a) for a in "ABCD"),
    "soft": tuple(_bungee(a, "soft") for a in "ABC"),
    "rope": (_rope("A"), _rope("C")),
    "rigid": (_rigid("A"),),
    "mixed": (_rigid("A"), _bungee("B"), _bungee("C"), _rope("D")),
    "wire": (_wire("A"), _wire("B")),
    "excitation": (),
}

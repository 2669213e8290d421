"""Parameter sets and their YAML file: inertia per body, friction and armature per joint.

Identification (the `identification` package) writes them; the replay applies them to a robot
model (`Params.apply`) and gives their friction to the observer, and the simulation bench states
its truth in them. They live here, with the model, so that `mboreplay` never needs
`identification`.

Bodies are keyed by the joint that moves them (pinocchio keeps one inertia per joint; fixed
links such as a toe are merged into their parent). The 10 parameters are in pinocchio's
order, about the joint frame: m, m·cx, m·cy, m·cz, Ixx, Ixy, Iyy, Ixz, Iyz, Izz. Friction follows
DOMAIN.md: τ_f = −c·sign(q̇) − d·q̇.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import yaml

from mboreplay.atomic import write_atomically
from mboreplay.errors import ConfigError

if TYPE_CHECKING:
    from mboreplay.robot import RobotModel

PARAM_NAMES: tuple[str, ...] = (
    "m",
    "mc_x",
    "mc_y",
    "mc_z",
    "Ixx",
    "Ixy",
    "Iyy",
    "Ixz",
    "Iyz",
    "Izz",
)


@dataclass
class JointParams:
    """Coulomb friction c (Nm), viscous friction d (Nm·s/rad), armature (kg·m²).

    `offset` (Nm) is a constant torque (a torque-sensor bias, or the asymmetric part of the
    Coulomb friction) that identification can fit on request: τ_m = … + offset. It is
    written to a file only when nonzero.
    """

    c: float = 0.0
    d: float = 0.0
    armature: float | None = None
    offset: float = 0.0


@dataclass
class Params:
    """A parameter set, with where it came from."""

    bodies: dict[str, np.ndarray] = field(default_factory=dict)
    joints: dict[str, JointParams] = field(default_factory=dict)
    links: dict[str, str] = field(default_factory=dict)  # joint → link name, for people
    provenance: dict[str, Any] = field(default_factory=dict)

    def apply(self, robot: RobotModel) -> RobotModel:
        """A copy of `robot` with these inertias and armature (friction is the observer's)."""
        armature = {j: p.armature for j, p in self.joints.items() if p.armature is not None}
        return robot.with_parameters(self.bodies, armature)

    def friction(self, joints: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
        """(c, d) arrays in `joints` order; joints without values get 0."""
        c = np.array([self.joints.get(j, JointParams()).c for j in joints])
        d = np.array([self.joints.get(j, JointParams()).d for j in joints])
        return c, d

    def to_dict(self) -> dict[str, Any]:
        """Plain data for YAML or JSON."""
        return {
            "bodies": {
                j: {
                    "link": self.links.get(j, ""),
                    **{n: float(v) for n, v in zip(PARAM_NAMES, phi, strict=True)},
                }
                for j, phi in self.bodies.items()
            },
            "joints": {
                j: {
                    "c": float(p.c),
                    "d": float(p.d),
                    "armature": None if p.armature is None else float(p.armature),
                    **({"offset": float(p.offset)} if p.offset else {}),
                }
                for j, p in self.joints.items()
            },
            "provenance": self.provenance,
        }

    @classmethod
    def from_dict(cls, data: dict[str, Any], source: str = "parameters") -> Params:
        """Parse `to_dict` output; errors name `source` and the offending entry."""
        try:
            bodies, links = {}, {}
            for j, entry in (data.get("bodies") or {}).items():
                bodies[str(j)] = np.array([float(entry[n]) for n in PARAM_NAMES])
                links[str(j)] = str(entry.get("link", ""))
            joints = {
                str(j): JointParams(
                    float(e.get("c", 0.0)),
                    float(e.get("d", 0.0)),
                    None if e.get("armature") is None else float(e["armature"]),
                    float(e.get("offset", 0.0)),
                )
                for j, e in (data.get("joints") or {}).items()
            }
        except (KeyError, TypeError, ValueError, AttributeError) as err:
            raise ConfigError(
                f"{source}: not a parameter file ({type(err).__name__}: {err})"
            ) from None
        return cls(bodies, joints, links, dict(data.get("provenance") or {}))

    def save(self, path: str | Path) -> Path:
        """Write YAML atomically."""
        path = Path(path)
        text = yaml.safe_dump(self.to_dict(), sort_keys=False)
        return write_atomically(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))

    @classmethod
    def load(cls, path: str | Path) -> Params:
        """Read a YAML parameter file."""
        path = Path(path)
        try:
            data = yaml.safe_load(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise ConfigError(f"{path}: parameter file not found") from None
        except yaml.YAMLError as err:
            raise ConfigError(f"{path}: invalid YAML ({' '.join(str(err).split())})") from None
        if not isinstance(data, dict):
            raise ConfigError(f"{path}: not a parameter file (top level is not a mapping)")
        return cls.from_dict(data, str(path))

"""The simulated robot's true parameters: the package URDF perturbed as a real robot differs.

Link masses and COMs change by up to ±20 %, inertias scale with mass (so each stays physically
consistent), and joint friction and rotor armature are drawn around DOMAIN.md's values. The
perturbed URDF is what MuJoCo simulates and what the truth parameters are computed from.
"""

from __future__ import annotations

import tempfile
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from mboreplay.errors import ModelError
from mboreplay.params import JointParams, Params
from mboreplay.quadsdk import JOINT_KINDS, JOINT_NAMES

#: Coulomb friction c (Nm) per joint kind, from the paper's identification (DOMAIN.md §1).
FRICTION_C = {"abad": 0.1977, "hip": 0.2242, "knee": 0.4360}
#: Viscous friction d (Nm·s/rad): small and physical (d ≥ 0).
FRICTION_D = {"abad": 0.010, "hip": 0.010, "knee": 0.0265}
GEAR = {"abad": 6.0, "hip": 6.0, "knee": 12.0}
ROTOR_INERTIA = 1e-4  # kg·m² at the motor
PERTURBED_LINKS = ("hip", "upper", "lower", "toe")


def prior_urdf() -> str:
    """The package's Spirit URDF text."""
    return (resources.files("mboreplay") / "models" / "spirit.urdf").read_text(encoding="utf-8")


def joint_kind(name: str) -> str:
    """abad, hip or knee for a Quad-SDK joint name."""
    return JOINT_KINDS[JOINT_NAMES.index(name) % 3]


@dataclass
class Truth:
    """What the simulator really is; `seed` None means the URDF prior exactly."""

    seed: int | None
    urdf: str
    friction_c: dict[str, float] = field(default_factory=dict)
    friction_d: dict[str, float] = field(default_factory=dict)
    armature: dict[str, float] = field(default_factory=dict)
    scales: dict[str, float] = field(default_factory=dict)

    def params(self) -> Params:
        """The true parameters in the identification format (pinocchio's merged bodies)."""
        from mboreplay.robot import RobotModel

        # a private directory (mode 0700, a unique name), removed at once: nothing is left in
        # the shared temp directory and parallel runs cannot touch each other's file
        with tempfile.TemporaryDirectory(prefix="mboreplay-truth-") as tmp:
            path = Path(tmp) / "truth.urdf"
            path.write_text(self.urdf, encoding="utf-8")
            robot = RobotModel.load(path)
        bodies = robot.dynamic_parameters()
        joints = {
            j: JointParams(self.friction_c[j], self.friction_d[j], self.armature[j])
            for j in JOINT_NAMES
        }
        links = {j: _child_link(self.urdf, j) for j in JOINT_NAMES}
        return Params(
            bodies, joints, links, {"source": "mboreplay.sim truth", "truth_seed": self.seed}
        )

    def to_dict(self) -> dict[str, Any]:
        """For the log's ground_truth/params topic."""
        return {"truth_seed": self.seed, "scales": self.scales, "params": self.params().to_dict()}


def _child_link(urdf: str, joint: str) -> str:
    for j in ET.fromstring(urdf).iter("joint"):
        if j.get("name") == joint:
            child = j.find("child")
            return child.get("link", "") if child is not None else ""
    return ""


def _child(inertial: ET.Element, tag: str, link: str) -> ET.Element:
    """The <mass> or <inertia> of a link's <inertial>; a URDF without it is broken."""
    found = inertial.find(tag)
    if found is None:
        raise ModelError(f"the Spirit URDF's link {link!r} has an <inertial> without <{tag}>")
    return found


def draw_truth(seed: int | None, spread: float = 0.2) -> Truth:
    """Perturb the prior: each leg link's mass and COM by a factor in [1−spread, 1+spread]."""
    text = prior_urdf()
    if seed is None:
        return Truth(
            None,
            text,
            {j: FRICTION_C[joint_kind(j)] for j in JOINT_NAMES},
            {j: FRICTION_D[joint_kind(j)] for j in JOINT_NAMES},
            {j: GEAR[joint_kind(j)] ** 2 * ROTOR_INERTIA for j in JOINT_NAMES},
        )
    rng = np.random.default_rng(seed)
    root = ET.fromstring(text)
    scales: dict[str, float] = {}
    for link in root.iter("link"):
        name = link.get("name", "")
        inertial = link.find("inertial")
        if inertial is None or not name.startswith(PERTURBED_LINKS):
            continue
        s_mass = float(rng.uniform(1 - spread, 1 + spread))
        s_com = float(rng.uniform(1 - spread, 1 + spread))
        scales[f"{name}.mass"] = s_mass
        scales[f"{name}.com"] = s_com
        mass, inertia = _child(inertial, "mass", name), _child(inertial, "inertia", name)
        mass.set("value", repr(float(mass.get("value", "0")) * s_mass))
        origin = inertial.find("origin")
        if origin is not None:
            xyz = np.array(origin.get("xyz", "0 0 0").split(), dtype=float) * s_com
            origin.set("xyz", " ".join(repr(float(v)) for v in xyz))
        for key in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz"):
            inertia.set(key, repr(float(inertia.get(key, "0")) * s_mass))
    c = {j: FRICTION_C[joint_kind(j)] * float(rng.uniform(0.9, 1.1)) for j in JOINT_NAMES}
    d = {j: FRICTION_D[joint_kind(j)] * float(rng.uniform(0.8, 1.2)) for j in JOINT_NAMES}
    arm = {
        j: GEAR[joint_kind(j)] ** 2 * ROTOR_INERTIA * float(rng.uniform(0.8, 1.2))
        for j in JOINT_NAMES
    }
    urdf = ET.tostring(root, encoding="unicode")
    return Truth(seed, urdf, c, d, arm, scales)

"""Writing identified inertials back into a copy of the URDF.

Pinocchio keeps one inertia per moving joint: the link the joint moves plus every link rigidly
attached to it (by fixed joints, or by joints the model locks, such as a hand's fingers).
Identification estimates that composite. Written back:

- the composite minus the URDF inertials of the attached links goes on the moving link, and
  the attached links keep theirs ("kept"), when that difference is physically consistent:
  the toe stays a toe, and the sum is exactly the identified composite;
- otherwise the whole composite goes on the moving link and the attached links lose their
  <inertial> (zero mass) ("lumped"), which again sums to the composite.

The armature is written where the URDF has a transmission with a gear ratio, as
rotorInertia = armature / N² (what `RobotModel.load` reads). The copy is verified by loading
it with pinocchio (with the same locked joints) and comparing every body's 10 parameters with
the identified ones. Friction is not written: the parameter file holds it.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

from identification.consistency import check_body
from identification.errors import IdentificationError
from identification.inertia import (
    phi_from_urdf_inertial,
    rotation_rpy,
    transform_phi,
    urdf_inertial,
)
from mboreplay.atomic import write_atomically
from mboreplay.params import Params
from mboreplay.robot import RobotModel

#: Relative agreement of the reloaded parameters with the identified ones (17-digit floats
#: round-trip exactly; the composition of transforms costs a few ulps).
VERIFY_RTOL = 1e-9
#: Scale-free eigenvalue margin a "kept" moving-link inertial must have (strictly physical).
KEEP_MARGIN = 1e-6


@dataclass
class UrdfWrite:
    """What was written: per body, "kept" or "lumped", and the attached links."""

    path: Path
    bodies: dict[str, str] = field(default_factory=dict)
    attached: dict[str, list[str]] = field(default_factory=dict)
    max_error: float = 0.0
    warnings: list[str] = field(default_factory=list)


def _floats(text: str | None, n: int = 3) -> np.ndarray:
    if not text:
        return np.zeros(n)
    return np.array([float(v) for v in text.split()])


def _joint_placement(joint: ET.Element, locked: Mapping[str, float]) -> pin.SE3:
    """Parent link frame → child link frame, with a locked joint's motion at its value."""
    origin = joint.find("origin")
    xyz = _floats(origin.get("xyz") if origin is not None else None)
    rpy = _floats(origin.get("rpy") if origin is not None else None)
    M = pin.SE3(rotation_rpy(rpy), xyz)
    name = joint.get("name", "")
    if name in locked:
        axis_el = joint.find("axis")
        axis = _floats(axis_el.get("xyz") if axis_el is not None else "1 0 0")
        axis = axis / np.linalg.norm(axis)
        value = float(locked[name])
        if joint.get("type") == "prismatic":
            M = M * pin.SE3(np.eye(3), axis * value)
        elif joint.get("type") in ("revolute", "continuous"):
            M = M * pin.SE3(pin.exp3(axis * value), np.zeros(3))
    return M


def _inertial_phi(link: ET.Element) -> np.ndarray:
    """φ of a link's <inertial> in its own frame (zero when it has none)."""
    el = link.find("inertial")
    if el is None:
        return np.zeros(10)
    origin = el.find("origin")
    mass_el, inertia_el = el.find("mass"), el.find("inertia")
    mass = float(mass_el.get("value", "0")) if mass_el is not None else 0.0
    names = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
    v = {k: float(inertia_el.get(k, "0")) for k in names} if inertia_el is not None else {}
    inertia = np.array(
        [
            [v.get("ixx", 0.0), v.get("ixy", 0.0), v.get("ixz", 0.0)],
            [v.get("ixy", 0.0), v.get("iyy", 0.0), v.get("iyz", 0.0)],
            [v.get("ixz", 0.0), v.get("iyz", 0.0), v.get("izz", 0.0)],
        ]
    )
    xyz = _floats(origin.get("xyz") if origin is not None else None)
    rpy = _floats(origin.get("rpy") if origin is not None else None)
    return phi_from_urdf_inertial(mass, xyz, inertia, rpy)


def moving_links(robot: RobotModel) -> dict[str, str]:
    """Joint name → the URDF link it moves (its <child>)."""
    root = ET.parse(robot.path).getroot()
    out = {}
    for j in root.iter("joint"):
        child = j.find("child")
        if j.get("name") in robot.joint_names and child is not None:
            out[str(j.get("name"))] = str(child.get("link", ""))
    return out


def attached_links(robot: RobotModel, root: ET.Element) -> dict[str, list[tuple[str, pin.SE3]]]:
    """Joint → the links merged into its body, with their placement in the moving link."""
    by_parent: dict[str, list[ET.Element]] = {}
    for j in root.iter("joint"):
        parent = j.find("parent")
        if parent is not None:
            by_parent.setdefault(str(parent.get("link")), []).append(j)
    moving = moving_links(robot)
    locked = robot.locked
    out: dict[str, list[tuple[str, pin.SE3]]] = {}
    for jname, link in moving.items():
        found: list[tuple[str, pin.SE3]] = []
        stack = [(link, pin.SE3.Identity())]
        while stack:
            name, M = stack.pop()
            for j in by_parent.get(name, []):
                jn = j.get("name", "")
                if j.get("type") != "fixed" and jn not in locked:
                    continue  # a moving joint: its links are another body
                child = j.find("child")
                if child is None:
                    continue
                Mc = M * _joint_placement(j, locked)
                found.append((str(child.get("link")), Mc))
                stack.append((str(child.get("link")), Mc))
        out[jname] = found
    return out


def _fmt(v: float) -> str:
    return repr(float(v))


def _set_inertial(link: ET.Element, phi: np.ndarray) -> None:
    """Replace a link's <inertial> with φ (COM origin, rpy 0, inertia about the COM)."""
    old = link.find("inertial")
    index = list(link).index(old) if old is not None else 0
    if old is not None:
        link.remove(old)
    m, c, i_com = urdf_inertial(phi)
    el = ET.Element("inertial")
    el.text, el.tail = "\n      ", "\n    "
    ET.SubElement(el, "origin", xyz=" ".join(_fmt(v) for v in c), rpy="0 0 0").tail = "\n      "
    ET.SubElement(el, "mass", value=_fmt(m)).tail = "\n      "
    ET.SubElement(
        el,
        "inertia",
        ixx=_fmt(i_com[0, 0]),
        ixy=_fmt(i_com[0, 1]),
        ixz=_fmt(i_com[0, 2]),
        iyy=_fmt(i_com[1, 1]),
        iyz=_fmt(i_com[1, 2]),
        izz=_fmt(i_com[2, 2]),
    ).tail = "\n    "
    link.insert(index, el)


def write_urdf(robot: RobotModel, params: Params, path: str | Path) -> UrdfWrite:
    """Write a copy of `robot`'s URDF with `params`' inertials (and armature) to `path`.

    Atomic (a temporary file, then a rename). Raises IdentificationError when the written
    file, loaded back with pinocchio, does not reproduce the identified parameters.
    """
    path = Path(path)
    tree = ET.parse(robot.path)
    root = tree.getroot()
    links = {str(el.get("name")): el for el in root.iter("link")}
    moving = moving_links(robot)
    attached = attached_links(robot, root)
    report = UrdfWrite(path)
    for jname, values in params.bodies.items():
        if jname not in moving:
            raise IdentificationError(f"parameters name body {jname!r}, not a joint of the model")
        phi = np.asarray(values, dtype=float)
        others = attached[jname]
        report.attached[jname] = [name for name, _ in others]
        rest = phi.copy()
        for name, M in others:
            rest -= transform_phi(_inertial_phi(links[name]), M.rotation, M.translation)
        chk = check_body(rest)
        if not others or (chk.consistent and chk.min_eig_normalised > KEEP_MARGIN):
            _set_inertial(links[moving[jname]], rest if others else phi)
            report.bodies[jname] = "kept"
        else:
            _set_inertial(links[moving[jname]], phi)
            for name, _ in others:
                old = links[name].find("inertial")
                if old is not None:
                    links[name].remove(old)
            report.bodies[jname] = "lumped"
            report.warnings.append(
                f"body {jname!r}: the identified composite minus the URDF inertials of "
                f"{report.attached[jname]} is not physical; the whole composite is on "
                f"{moving[jname]!r} and those links have no <inertial>"
            )
    _write_armature(root, params, robot)

    def write(tmp: Path) -> None:
        with tmp.open("wb") as f:
            tree.write(f, encoding="utf-8", xml_declaration=True)
        report.max_error = _verify(tmp, robot, params)  # checked before it replaces `path`

    write_atomically(path, write)
    return report


def _write_armature(root: ET.Element, params: Params, robot: RobotModel) -> None:
    """RotorInertia = armature / N² in the transmissions that give N."""
    for tr in root.iter("transmission"):
        joints = [j.get("name") for j in tr.findall("joint")]
        for place in [*tr.findall("actuator"), tr, *tr.findall("joint")]:
            red, rot = place.find("mechanicalReduction"), place.find("rotorInertia")
            if red is None or rot is None or not red.text:
                continue
            for jn in joints:
                p = params.joints.get(str(jn))
                if p is not None and p.armature is not None and jn in robot.joint_names:
                    rot.text = _fmt(p.armature / float(red.text) ** 2)
            break


def _verify(path: Path, robot: RobotModel, params: Params) -> float:
    """Largest relative error of the reloaded bodies; raises when above VERIFY_RTOL."""
    back = RobotModel.load(path, lock=robot.locked or None)
    got = back.dynamic_parameters()
    worst = 0.0
    for j, phi in params.bodies.items():
        scale = max(float(np.abs(phi).max()), 1e-12)
        err = float(np.abs(got[j] - phi).max()) / scale
        worst = max(worst, err)
        if err > VERIFY_RTOL:
            raise IdentificationError(
                f"written URDF check failed: body {j!r} reloads with relative error {err:.2e}"
            )
    return worst

"""The robot model: a pinocchio model whose joints match a log's by name, split into chains.

`RobotModel.load` builds the model from a URDF file or a known name, reads the armature from
the URDF transmissions (pinocchio ignores them), locks the model joints that the log lacks,
and splits the tree into chains: four legs FL, BL, FR, BR for a quadruped, one "arm" for an arm.
"""

from __future__ import annotations

import copy
import importlib.metadata
import importlib.resources
import os
import sys
import tempfile
import xml.etree.ElementTree as ET
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pinocchio as pin

from mboreplay.errors import ConfigError, ModelError, ModelMismatchError

if TYPE_CHECKING:
    from mboreplay.log import JointLog

# Named models: the package's own Spirit, and example-robot-data files, relative to its
# `robots/` directory (the paths its own loaders use).
_ERD_MODELS: dict[str, str] = {
    "go1": "go1_description/urdf/go1.urdf",
    "go2": "go2_description/urdf/go2.urdf",
    "a1": "a1_description/urdf/a1.urdf",
    "b1": "b1_description/urdf/b1.urdf",
    "solo12": "solo_description/robots/solo12.urdf",
    "anymal": "anymal_b_simple_description/robots/anymal.urdf",
    "anymal_c": "anymal_c_simple_description/urdf/anymal.urdf",
    "hyq": "hyq_description/robots/hyq_no_sensors.urdf",
    "panda": "panda_description/urdf/panda.urdf",
    "ur3": "ur_description/urdf/ur3_robot.urdf",
    "ur5": "ur_description/urdf/ur5_robot.urdf",
    "ur10": "ur_description/urdf/ur10_robot.urdf",
    "z1": "z1_description/urdf/z1.urdf",
}
KNOWN_MODELS: tuple[str, ...] = ("spirit", *_ERD_MODELS)
#: Profile → the model its logs imply when none is named (Quad-SDK runs on Spirit 40).
DEFAULT_MODELS: dict[str, str] = {"quad-sdk": "spirit"}
LEG_NAMES: tuple[str, ...] = ("FL", "BL", "FR", "BR")

_MAX_LISTED = 12  # names shown in an error line before "... (+N more)"
_TINY = 1e-6  # m; a joint this close to the root's xz or yz plane gives no side


@dataclass(frozen=True, eq=False)
class Chain:
    """A path of actuated joints from the trunk to a leaf (a foot or an end effector).

    `v_idx` are the joints' indices into pinocchio's v (one per joint, in `joints` order);
    `q_idx` are all their entries in q (two for a continuous joint: cos, sin).
    """

    name: str
    joints: tuple[str, ...]
    foot_frame: str
    v_idx: np.ndarray
    q_idx: np.ndarray


class RobotModel:
    """A pinocchio model whose actuated joints are exactly the log's, split into chains."""

    def __init__(
        self,
        model: pin.Model,
        *,
        name: str,
        path: Path,
        full_model: pin.Model,
        floating_base: bool,
        reduction: Mapping[str, float],
        locked: Mapping[str, float],
        warnings: list[str],
    ) -> None:
        """Wrap a (reduced) model; use `RobotModel.load` rather than this."""
        self._model = model
        self._data = model.createData()
        self._name = name
        self._path = path
        self._root = 1 if floating_base else 0
        self._warnings = warnings
        self._reduction = dict(reduction)
        self._locked = dict(locked)
        first = self._root + 1
        self._joint_names = tuple(model.names[j] for j in range(first, model.njoints))
        self._v_index = {n: model.joints[model.getJointId(n)].idx_v for n in self._joint_names}
        self._q_index = {n: model.joints[model.getJointId(n)].idx_q for n in self._joint_names}
        self._continuous = tuple(
            n for n in self._joint_names if model.joints[model.getJointId(n)].nq == 2
        )
        cont = set(self._continuous)
        self._plain_cols = np.array(
            [i for i, n in enumerate(self._joint_names) if n not in cont], dtype=int
        )
        self._plain_q = np.array(
            [self._q_index[self._joint_names[i]] for i in self._plain_cols], dtype=int
        )
        self._cont_cols = np.array(
            [i for i, n in enumerate(self._joint_names) if n in cont], dtype=int
        )
        self._cont_q = np.array(
            [self._q_index[self._joint_names[i]] for i in self._cont_cols], dtype=int
        )
        self._chains = _split_chains(model, full_model, self._root)
        self._by_name = {c.name: c for c in self._chains}

    # ----------------------------------------------------------------------------- loading
    @classmethod
    def load(
        cls,
        spec: str | Path,
        *,
        lock: Mapping[str, float] | None = None,
        joints: Sequence[str] | None = None,
        floating_base: bool = False,
    ) -> RobotModel:
        """Load a URDF path or a known model name, keeping the log's `joints` (by name).

        Model joints that `joints` omits are locked at 0, or at `lock[name]` (rad or m).
        A fixed base is the default; `floating_base` adds a free-flyer root joint.
        Raises `ModelError` for a bad spec or file, `ModelMismatchError` when names disagree.
        """
        name, path = _resolve(spec)
        full = _build(path, floating_base)
        name = name or str(full.name)
        xml_root = _parse_xml(path)
        first = 2 if floating_base else 1
        actuated = [full.names[j] for j in range(first, full.njoints)]
        for n in actuated:
            jm = full.joints[full.getJointId(n)]
            if jm.nv != 1:
                msg = f"robot model {name!r}: joint {n!r} has {jm.nv} DoF; only 1-DoF joints work"
                raise ModelError(msg)
        if not actuated:
            raise ModelError(f"robot model {name!r} ({path}) has no movable joints")
        locked, warnings = _choose_locked(name, actuated, joints, lock or {})
        model = _lock(full, locked)
        reduction, armature = _read_transmissions(xml_root)
        kept = [n for n in actuated if n not in locked]
        for jname in kept:
            if jname in armature:
                model.armature[model.joints[model.getJointId(jname)].idx_v] = armature[jname]
        return cls(
            model,
            name=name,
            path=path,
            full_model=full,
            floating_base=floating_base,
            reduction={k: v for k, v in reduction.items() if k in kept},
            locked=locked,
            warnings=warnings,
        )

    # -------------------------------------------------------------------------- properties
    @property
    def model(self) -> pin.Model:
        """The pinocchio model (reduced: locked joints are gone)."""
        return self._model

    @property
    def data(self) -> pin.Data:
        """The one pinocchio data of this wrapper, reused by its methods."""
        return self._data

    @property
    def name(self) -> str:
        """The known name ("spirit", "go1", ...), or the URDF's robot name for a path."""
        return self._name

    @property
    def path(self) -> Path:
        """The URDF file the model came from."""
        return self._path

    @property
    def joint_names(self) -> tuple[str, ...]:
        """The actuated joints in pinocchio order (the log's joints, reordered)."""
        return self._joint_names

    @property
    def chains(self) -> tuple[Chain, ...]:
        """The chains: legs in FL, BL, FR, BR order for a quadruped, "arm" for an arm."""
        return self._chains

    @property
    def legs(self) -> dict[str, tuple[str, ...]]:
        """Leg name to joint names (tree order: abad, hip, knee); empty if not legged."""
        return {c.name: c.joints for c in self._chains if c.name in LEG_NAMES}

    @property
    def is_legged(self) -> bool:
        """Whether the chains are four legs."""
        return bool(self.legs)

    @property
    def nq(self) -> int:
        """Size of pinocchio's configuration vector."""
        return int(self._model.nq)

    @property
    def nv(self) -> int:
        """Size of pinocchio's velocity vector."""
        return int(self._model.nv)

    @property
    def v_index(self) -> dict[str, int]:
        """Joint name to its index in v (and in τ)."""
        return dict(self._v_index)

    @property
    def q_index(self) -> dict[str, int]:
        """Joint name to its first index in q (a continuous joint also uses the next one)."""
        return dict(self._q_index)

    @property
    def continuous_joints(self) -> tuple[str, ...]:
        """Joints stored in q as (cos θ, sin θ)."""
        return self._continuous

    @property
    def armature(self) -> dict[str, float]:
        """Joint name to armature (kg·m², reflected rotor inertia N²·I_rotor; 0 if unknown)."""
        return {n: float(self._model.armature[i]) for n, i in self._v_index.items()}

    @property
    def reduction(self) -> dict[str, float]:
        """Joint name to gear ratio, for the joints whose URDF transmission gives one."""
        return dict(self._reduction)

    @property
    def locked(self) -> dict[str, float]:
        """The model joints that the log lacks, and the value each is locked at."""
        return dict(self._locked)

    @property
    def warnings(self) -> list[str]:
        """What loading changed or noticed, one line each (e.g. one per locked joint)."""
        return list(self._warnings)

    # ------------------------------------------------------------------------ conversions
    def chain(self, chain: str | Chain) -> Chain:
        """The chain of that name (a `Chain` passes through)."""
        if isinstance(chain, Chain):
            return chain
        try:
            return self._by_name[chain]
        except KeyError:
            names = ", ".join(self._by_name)
            raise ModelError(
                f"robot model {self._name!r} has no chain {chain!r}; it has: {names}"
            ) from None

    def q_from_angles(self, angles: np.ndarray) -> np.ndarray:
        """Configurations (N × nq) from joint angles (N × n_joints, `joint_names` order).

        Continuous joints become (cos, sin); a floating base is left at the identity.
        A single row (n_joints,) gives a single configuration (nq,).
        """
        a = np.asarray(angles, dtype=float)
        single = a.ndim == 1
        a2 = np.atleast_2d(a)
        if a2.shape[1] != len(self._joint_names):
            raise ValueError(
                f"angles have {a2.shape[1]} columns, the model has {len(self._joint_names)} joints"
            )
        q = np.tile(pin.neutral(self._model), (a2.shape[0], 1))
        q[:, self._plain_q] = a2[:, self._plain_cols]
        if self._cont_cols.size:
            q[:, self._cont_q] = np.cos(a2[:, self._cont_cols])
            q[:, self._cont_q + 1] = np.sin(a2[:, self._cont_cols])
        return q[0] if single else q

    def angles_from_q(self, q: np.ndarray) -> np.ndarray:
        """Joint angles (N × n_joints) from configurations (N × nq); inverse of q_from_angles."""
        q2 = np.atleast_2d(np.asarray(q, dtype=float))
        a = np.empty((q2.shape[0], len(self._joint_names)))
        a[:, self._plain_cols] = q2[:, self._plain_q]
        if self._cont_cols.size:
            a[:, self._cont_cols] = np.arctan2(q2[:, self._cont_q + 1], q2[:, self._cont_q])
        return a[0] if np.ndim(q) == 1 else a

    # --------------------------------------------------------------------------- dynamics
    def mass_matrix(self, q: np.ndarray, *, include_armature: bool = True) -> np.ndarray:
        """The joint-space inertia M(q) (nv × nv), symmetric; with the armature by default."""
        upper = pin.crba(self._model, self._data, np.asarray(q, dtype=float))
        M = np.triu(upper) + np.triu(upper, 1).T
        if not include_armature:
            M -= np.diag(self._model.armature)
        return M

    def coriolis(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """The Coriolis matrix C(q, v) (nv × nv), with Ṁ = C + Cᵀ."""
        C = pin.computeCoriolisMatrix(
            self._model, self._data, np.asarray(q, dtype=float), np.asarray(v, dtype=float)
        )
        return np.array(C, copy=True)

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """The generalised gravity G(q) (nv)."""
        G = pin.computeGeneralizedGravity(self._model, self._data, np.asarray(q, dtype=float))
        return np.array(G, copy=True)

    def foot_position(self, q: np.ndarray, leg: str | Chain) -> np.ndarray:
        """The foot (leaf) frame's position (3,) in the root frame, by forward kinematics."""
        c = self.chain(leg)
        fid = self._model.getFrameId(c.foot_frame, pin.FrameType.BODY)
        pin.forwardKinematics(self._model, self._data, np.asarray(q, dtype=float))
        p = pin.updateFramePlacement(self._model, self._data, fid).translation
        if self._root:
            p = self._data.oMi[self._root].actInv(p)
        return np.array(p, copy=True)

    def body_names_of_chain(self, chain: str | Chain) -> tuple[str, ...]:
        """The URDF links that the chain's joints move (their inertias are its parameters)."""
        ids = {self._model.getJointId(n) for n in self.chain(chain).joints}
        return tuple(
            f.name
            for f in self._model.frames
            if f.type == pin.FrameType.BODY and f.parentJoint in ids
        )

    def with_parameters(
        self,
        inertias: Mapping[str, np.ndarray] | None = None,
        armature: Mapping[str, float] | None = None,
    ) -> RobotModel:
        """A copy whose bodies and armature are replaced, e.g. by identified parameters.

        `inertias` maps a joint name to the 10 dynamic parameters (pinocchio order: m, m·c,
        then Ixx Ixy Iyy Ixz Iyz Izz about the joint frame) of the body that joint moves.
        """
        model = pin.Model(self._model)
        for jname, phi in (inertias or {}).items():
            if jname not in self._v_index:
                raise ModelMismatchError(
                    f"parameters name joint {jname!r}, which model {self._name!r} does not"
                    f" move; its joints: {_listed(self._joint_names)}"
                )
            model.inertias[model.getJointId(jname)] = pin.Inertia.FromDynamicParameters(
                np.asarray(phi, dtype=float)
            )
        for jname, value in (armature or {}).items():
            if jname not in self._v_index:
                raise ModelMismatchError(
                    f"parameters give armature for joint {jname!r}, which model"
                    f" {self._name!r} does not move"
                )
            model.armature[self._v_index[jname]] = float(value)
        other = copy.copy(self)
        other._model = model
        other._data = model.createData()
        return other

    def dynamic_parameters(self) -> dict[str, np.ndarray]:
        """Joint name → the 10 dynamic parameters of the body it moves (pinocchio order)."""
        return {
            n: self._model.inertias[self._model.getJointId(n)].toDynamicParameters().copy()
            for n in self._joint_names
        }

    def __repr__(self) -> str:
        chains = ", ".join(f"{c.name}={list(c.joints)}" for c in self._chains)
        return f"RobotModel({self._name!r}, nq={self.nq}, nv={self.nv}, chains: {chains})"


# ---------------------------------------------------------------------------------- loading
def _listed(names: Sequence[str]) -> str:
    """Names for an error line, cut after _MAX_LISTED."""
    shown = ", ".join(repr(n) for n in names[:_MAX_LISTED])
    more = len(names) - _MAX_LISTED
    return f"[{shown}{f', ... (+{more} more)' if more > 0 else ''}]"


def _erd_robots() -> Path | None:
    """example-robot-data's `robots/` directory, or None if it is not installed."""
    try:
        dist = importlib.metadata.distribution("example-robot-data")
    except importlib.metadata.PackageNotFoundError:
        return None
    root = Path(str(dist.locate_file("cmeel.prefix/share/example-robot-data/robots")))
    return root if root.is_dir() else None


def _resolve(spec: str | Path) -> tuple[str, Path]:
    """A model's name and URDF path, from a known name or a path."""
    known = ", ".join(KNOWN_MODELS)
    text = str(spec)
    key = text.lower()
    if not isinstance(spec, Path) and key in KNOWN_MODELS:
        if key == "spirit":
            ref = importlib.resources.files("mboreplay") / "models" / "spirit.urdf"
            return key, Path(str(ref))
        robots = _erd_robots()
        if robots is None:
            raise ModelError(
                f"robot model {text!r} needs the example-robot-data package, which is not installed"
            )
        path = robots / _ERD_MODELS[key]
        if not path.is_file():
            raise ModelError(f"robot model {text!r}: {path} is missing from example-robot-data")
        return key, path
    path = Path(spec)
    if path.is_file():
        return "", path
    if isinstance(spec, Path) or path.suffix.lower() == ".urdf" or len(path.parts) > 1:
        raise ModelError(f"robot model {text!r}: no such file (known names: {known})")
    raise ModelError(f"unknown robot model {text!r}; known names: {known}, or a .urdf path")


def _build(path: Path, floating_base: bool) -> pin.Model:
    """Build the full pinocchio model from the URDF, without geometry."""
    # urdfdom prints its XML errors on the process's stderr before raising: keep them for the
    # one-line message instead of letting them precede it
    with tempfile.TemporaryFile(mode="w+b") as caught:
        sys.stderr.flush()
        saved = os.dup(2)
        os.dup2(caught.fileno(), 2)
        try:
            if floating_base:
                return pin.buildModelFromUrdf(str(path), pin.JointModelFreeFlyer())
            return pin.buildModelFromUrdf(str(path))
        except (ValueError, RuntimeError) as exc:
            first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
            caught.seek(0)
            said = " ".join(caught.read().decode(errors="replace").split())
            detail = f" ({said[:200]})" if said else ""
            raise ModelError(f"cannot load URDF {path}: {first}{detail}") from exc
        finally:
            os.dup2(saved, 2)
            os.close(saved)


def _parse_xml(path: Path) -> ET.Element:
    """The URDF's XML root (for what pinocchio does not read)."""
    try:
        return ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise ModelError(f"cannot load URDF {path}: {exc}") from exc


def _read_transmissions(root: ET.Element) -> tuple[dict[str, float], dict[str, float]]:
    """Per joint, the gear ratio and the armature N²·I_rotor from <transmission> elements.

    Both the ros_control form (values inside <actuator>) and the older one (values directly
    in <transmission>) are read. The armature needs both values.
    """
    reduction: dict[str, float] = {}
    armature: dict[str, float] = {}
    for tr in root.iter("transmission"):
        joint_names = [name for j in tr.findall("joint") if (name := j.get("name"))]
        places = [*tr.findall("actuator"), tr, *tr.findall("joint")]
        n = _first_float(places, "mechanicalReduction")
        rotor = _first_float(places, "rotorInertia")
        for jn in joint_names:
            if n is not None:
                reduction[jn] = n
            if n is not None and rotor is not None:
                armature[jn] = n * n * rotor
    return reduction, armature


def _first_float(places: Sequence[ET.Element], tag: str) -> float | None:
    """The first <tag> number found as a direct child of one of `places`."""
    for el in places:
        child = el.find(tag)
        if child is not None and child.text and child.text.strip():
            try:
                return float(child.text)
            except ValueError:
                return None
    return None


def _choose_locked(
    name: str,
    actuated: Sequence[str],
    joints: Sequence[str] | None,
    lock: Mapping[str, float],
) -> tuple[dict[str, float], list[str]]:
    """Which model joints to lock, and at what value; raise if the names disagree."""
    model_set = set(actuated)
    label = f"robot model {name!r}"
    unknown_lock = [n for n in lock if n not in model_set]
    if unknown_lock:
        raise ModelMismatchError(
            f"lock= names joints not in {label}: {_listed(unknown_lock)}; "
            f"model joints ({len(actuated)}): {_listed(actuated)}"
        )
    if joints is None:
        keep = [n for n in actuated if n not in lock]
    else:
        log = [str(n) for n in joints]
        dupes = sorted({n for n in log if log.count(n) > 1})
        if dupes:
            raise ModelMismatchError(f"the log names joints twice: {_listed(dupes)}")
        unknown = [n for n in log if n not in model_set]
        if len(unknown) == len(log):
            raise ModelMismatchError(
                f"the log's joints and {label} share no name; log joints ({len(log)}): "
                f"{_listed(log)}; model joints ({len(actuated)}): {_listed(actuated)}"
            )
        if unknown:
            raise ModelMismatchError(
                f"log joints not in {label}: {_listed(unknown)}; "
                f"model joints ({len(actuated)}): {_listed(actuated)}"
            )
        both = [n for n in log if n in lock]
        if both:
            raise ModelMismatchError(f"lock= names joints that the log has: {_listed(both)}")
        keep = log
    if not keep:
        raise ModelMismatchError(f"lock= leaves no joint of {label} free")
    kept = set(keep)
    locked = {n: float(lock.get(n, 0.0)) for n in actuated if n not in kept}
    warnings = [
        f"joint {n!r} locked at {v:g}" + (" (lock=)" if n in lock else " (not in the log)")
        for n, v in locked.items()
    ]
    return locked, warnings


def _lock(full: pin.Model, locked: Mapping[str, float]) -> pin.Model:
    """The model with `locked` joints fixed at their values (a copy even if none are)."""
    q_ref = pin.neutral(full)
    for n, value in locked.items():
        jm = full.joints[full.getJointId(n)]
        if jm.nq == 2:  # continuous: (cos, sin)
            q_ref[jm.idx_q : jm.idx_q + 2] = (np.cos(value), np.sin(value))
        else:
            q_ref[jm.idx_q] = value
    if not locked:
        return pin.Model(full)
    # buildReducedModel looks frames up by name alone, and fails when a link shares its
    # name with a joint (anymal_c): give such links a temporary name, then restore it.
    work = pin.Model(full)
    counts = Counter(f.name for f in work.frames)
    renamed: dict[str, str] = {}
    for i, f in enumerate(work.frames):
        if counts[f.name] > 1 and f.type != pin.FrameType.JOINT:
            frame = work.frames[i]
            renamed[f"{f.name}#{i}"] = f.name
            frame.name = f"{f.name}#{i}"
            work.frames[i] = frame
    ids = [work.getJointId(n) for n in locked]
    try:
        reduced = pin.buildReducedModel(work, ids, q_ref)
    except (ValueError, RuntimeError) as exc:
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        raise ModelError(f"cannot lock joints {_listed(list(locked))}: {first}") from exc
    for i, f in enumerate(reduced.frames):
        if f.name in renamed:
            frame = reduced.frames[i]
            frame.name = renamed[f.name]
            reduced.frames[i] = frame
    return reduced


# ----------------------------------------------------------------------------------- chains
def _split_chains(model: pin.Model, full: pin.Model, root: int) -> tuple[Chain, ...]:
    """The chains of the reduced `model`, found and named on the `full` (unlocked) tree.

    A chain starts at a child of the root or of a branching joint and follows single
    children down to a leaf or to the next branching. Four leaf chains that leave one trunk
    toward four distinct quadrants (x > 0 front, y > 0 left, in the trunk's frame at the
    neutral configuration) are the legs; a tree with one chain from the root is an "arm".
    Names and foot frames come from the full tree, so a leg stays a leg, with the same
    foot, when the log lacks some of its joints.
    """
    children: dict[int, list[int]] = {j: [] for j in range(full.njoints)}
    for j in range(root + 1, full.njoints):
        children[full.parents[j]].append(j)
    segments: list[tuple[int, list[int]]] = []  # (trunk joint, chain joints), full-model ids

    def grow(trunk: int, start: int) -> None:
        path = [start]
        while len(children[path[-1]]) == 1:
            path.append(children[path[-1]][0])
        segments.append((trunk, path))
        for k in children[path[-1]]:
            grow(path[-1], k)

    for start in children[root]:
        grow(root, start)

    every = {full.names[j] for j in range(root + 1, full.njoints)}
    data = full.createData()
    pin.forwardKinematics(full, data, pin.neutral(full))
    pin.updateFramePlacements(full, data)
    feet = [_foot_frame(full, every, p[-1]) for _, p in segments]
    names: dict[int, str] = {}  # segment index -> chain name
    for trunk in sorted({t for t, _ in segments}):
        leaves = [i for i, (t, p) in enumerate(segments) if t == trunk and not children[p[-1]]]
        if len(leaves) != 4:
            continue
        sides = [_side(full, data, trunk, segments[i][1], feet[i]) for i in leaves]
        if sorted(sides) == sorted(LEG_NAMES):
            names.update(zip(leaves, sides, strict=True))
    from_root = [i for i, (t, _) in enumerate(segments) if t == root]
    if not names and len(from_root) == 1:
        names[from_root[0]] = "arm"

    kept = {model.names[j] for j in range(root + 1, model.njoints)}
    chains = []
    for i, (_, p) in enumerate(segments):
        joints = [full.names[j] for j in p if full.names[j] in kept]
        if not joints:
            continue
        joint_models = [model.joints[model.getJointId(n)] for n in joints]
        q_idx = [k for jm in joint_models for k in range(jm.idx_q, jm.idx_q + jm.nq)]
        chains.append(
            Chain(
                name=names.get(i, feet[i]),
                joints=tuple(joints),
                foot_frame=feet[i],
                v_idx=np.array([jm.idx_v for jm in joint_models], dtype=int),
                q_idx=np.array(q_idx, dtype=int),
            )
        )
    order = {n: i for i, n in enumerate(LEG_NAMES)}
    chains.sort(key=lambda c: order.get(c.name, len(order)))  # stable: others keep tree order
    return tuple(chains)


def _side(model: pin.Model, data: pin.Data, trunk: int, path: list[int], foot: str) -> str:
    """FL/BL/FR/BR from where the chain's first joint sits in the trunk frame (else its foot)."""
    p = data.oMi[trunk].actInv(data.oMi[path[0]].translation)
    if abs(p[0]) < _TINY or abs(p[1]) < _TINY:
        fid = model.getFrameId(foot, pin.FrameType.BODY)
        p = data.oMi[trunk].actInv(data.oMf[fid].translation)
    return ("F" if p[0] > 0 else "B") + ("L" if p[1] > 0 else "R")


def _foot_frame(full: pin.Model, kept: set[str], last_joint: int) -> str:
    """The leaf link rigidly attached to joint `last_joint` of `full` (the foot, the hand).

    Walks the full model's links (a reduced model's frame tree is unreliable) through fixed
    joints and joints not in `kept`; picks the deepest leaf, or the common parent of tied
    leaves (ur5's wrist_3_link carries both ee_link and tool0).
    """
    joint_name = full.names[last_joint]
    kids: dict[int, list[int]] = {}
    start = -1
    for i, f in enumerate(full.frames):
        if f.type != pin.FrameType.BODY:
            continue
        link = full.frames[f.parentFrame]  # the joint or fixed-joint frame above the link
        if link.type == pin.FrameType.JOINT and link.name == joint_name:
            start = i
        elif link.type == pin.FrameType.JOINT and link.name in kept:
            continue  # moved by a kept joint: it belongs to another chain
        elif link.parentFrame != f.parentFrame:  # the root link hangs on itself
            kids.setdefault(link.parentFrame, []).append(i)
    parent: dict[int, int] = {}
    depth = {start: 0}
    leaves = []
    stack = [start]
    while stack:
        b = stack.pop()
        if not kids.get(b):
            leaves.append(b)
        for k in kids.get(b, []):
            parent[k], depth[k] = b, depth[b] + 1
            stack.append(k)
    deepest = max(depth[b] for b in leaves)
    tied = [b for b in leaves if depth[b] == deepest]
    while len(set(tied)) > 1:
        tied = [parent[b] for b in tied]
    return str(full.frames[tied[0]].name)


def default_model(log: JointLog) -> str:
    """The model a log implies when none is named: its profile's (`DEFAULT_MODELS`).

    Quad-SDK logs come from Spirit 40; any other log needs a model named. Raises ConfigError.
    """
    profile = log.meta.profile
    if isinstance(profile, str) and profile in DEFAULT_MODELS:
        return DEFAULT_MODELS[profile]
    raise ConfigError(
        f"{(log.meta.path or 'the log')}: no robot model for a {profile} log; give --model "
        f"NAME or a URDF path (only Quad-SDK logs default to spirit). Log joints: "
        f"{list(log.joints)[:_MAX_LISTED]}"
    )


def model_for_log(
    spec: str | Path | None, log: JointLog, *, lock: Mapping[str, float] | None = None
) -> RobotModel:
    """The model of `spec` (None: `default_model(log)`) with the log's joints.

    A mismatch error names the log file too.
    """
    if not spec:
        spec = default_model(log)
    try:
        return RobotModel.load(spec, joints=log.joints, lock=lock)
    except ModelMismatchError as err:
        raise ModelMismatchError(f"{(log.meta.path or 'the log')}: {err}") from None

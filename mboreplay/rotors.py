"""Rotor bodies geared to joints: the motor's spinning mass as a real body, not an armature.

A geared actuator's rotor turns at N·q̇ about its joint's axis and is carried by the joint's
parent body. The diagonal armature N²·I_rotor keeps only the rotor's own spin; a rotor body also
carries the gyroscopic and mass coupling that the spin makes with the links that carry it
(Featherstone's "geared motor" bodies; Lee, Wensing & Park identify them). Quad-SDK's estimator
models Spirit's legs this way (DOMAIN.md §3a).

The geared model is an ordinary pinocchio tree with one extra revolute joint per rotor, added
depth-first next to the joint it drives (so every subtree stays contiguous, which `crba` needs),
plus the gear map T with q̇_ext = T·q̇. Then M = Tᵀ·M_ext·T and β = Tᵀ·(G_ext − C_extᵀ·q̇_ext): the
observer's inputs on the driven joints alone.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from mboreplay.errors import ModelMismatchError


@dataclass(frozen=True)
class Rotor:
    """A rotor driving `joint` through gear ratio `gear`, carried by that joint's parent body.

    `inertia` is about the rotor frame's origin; `placement` is the rotor frame in the parent
    joint's frame (the identity puts the rotor at the parent joint's origin). The rotor turns
    about the driven joint's axis, at `gear` times the joint's angle.
    """

    joint: str
    gear: float
    inertia: pin.Inertia
    placement: pin.SE3 = pin.SE3.Identity()  # noqa: RUF009 (SE3 is immutable in use here)


@dataclass(frozen=True)
class GearedModel:
    """A pinocchio model with rotor joints, and the map from driven joints to all of its joints.

    `gear_map` is T (model_ext.nv × base nv): q̇_ext = T·q̇, and q_ext = T·q on revolute joints
    (a rotor's angle is its gear times the joint's). `base_v` gives, per base velocity index,
    its index in the extended model.
    """

    model: pin.Model
    gear_map: np.ndarray
    base_v: np.ndarray
    rotor_joints: tuple[str, ...]

    def extend_q(self, q: np.ndarray) -> np.ndarray:
        """Joint positions of the extended model from the base model's (…, nq_base)."""
        return np.asarray(q, dtype=float) @ self.gear_map.T

    def extend_v(self, v: np.ndarray) -> np.ndarray:
        """Joint velocities of the extended model from the base model's (…, nv_base)."""
        return np.asarray(v, dtype=float) @ self.gear_map.T

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """M(q) = Tᵀ·M_ext·T on the driven joints (symmetric)."""
        data = self.model.createData()
        m_ext = pin.crba(self.model, data, self.extend_q(q))
        m_ext = np.triu(m_ext) + np.triu(m_ext, 1).T  # crba fills the upper triangle only
        return self.gear_map.T @ m_ext @ self.gear_map

    def beta(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """β(q, q̇) = Tᵀ·(G_ext − C_extᵀ·q̇_ext), the observer's β on the driven joints."""
        data = self.model.createData()
        qe, ve = self.extend_q(q), self.extend_v(v)
        c_ext = pin.computeCoriolisMatrix(self.model, data, qe, ve)
        g_ext = pin.computeGeneralizedGravity(self.model, data, qe)
        return self.gear_map.T @ (g_ext - c_ext.T @ ve)

    def point_jacobian(self, q: np.ndarray, frame: str) -> np.ndarray:
        """The linear Jacobian (3 × nv_base) of a frame's origin, in the base (world) frame."""
        data = self.model.createData()
        pin.computeJointJacobians(self.model, data, self.extend_q(q))
        pin.updateFramePlacements(self.model, data)
        fid = self.model.getFrameId(frame)
        jac = pin.getFrameJacobian(self.model, data, fid, pin.LOCAL_WORLD_ALIGNED)
        return jac[:3] @ self.gear_map


_REVOLUTE = ("JointModelRX", "JointModelRY", "JointModelRZ", "JointModelRevoluteUnaligned")


def is_revolute(joint: pin.JointModel) -> bool:
    """Whether a joint is a bounded 1-DoF revolute joint (the kind a geared rotor drives)."""
    return bool(joint.shortname() in _REVOLUTE)


def with_rotors(model: pin.Model, rotors: Sequence[Rotor]) -> GearedModel:
    """`model` with a rotor joint added for each rotor, depth-first beside the joint it drives.

    Only bounded revolute joints take a rotor. Bodies, placements, limits
    and frames are copied; the rotor joints are named `<joint>_rotor`.
    """
    by_joint = {r.joint: r for r in rotors}
    if len(by_joint) != len(rotors):
        raise ModelMismatchError("two rotors drive the same joint")
    names = list(model.names)
    missing = sorted(set(by_joint) - set(names))
    if missing:
        raise ModelMismatchError(f"rotors for joints the model lacks: {', '.join(missing)}")
    ext = pin.Model()
    ext.name = model.name
    ext.gravity = model.gravity
    new_id = {0: 0}
    rotor_of: dict[int, int] = {}
    for jid in range(1, model.njoints):
        parent = new_id[model.parents[jid]]
        rotor = by_joint.get(names[jid])
        if rotor is not None:
            if not is_revolute(model.joints[jid]):
                kind = model.joints[jid].shortname()
                raise ModelMismatchError(f"joint {names[jid]!r} ({kind}) cannot take a rotor")
            # the rotor turns about the driven joint's own axis: the same joint model
            rid = ext.addJoint(parent, model.joints[jid], rotor.placement, f"{names[jid]}_rotor")
            ext.appendBodyToJoint(rid, rotor.inertia, pin.SE3.Identity())
            rotor_of[jid] = rid
        joint = model.joints[jid]
        nid = ext.addJoint(
            parent,
            joint,
            model.jointPlacements[jid],
            names[jid],
            model.effortLimit[joint.idx_v : joint.idx_v + joint.nv],
            model.velocityLimit[joint.idx_v : joint.idx_v + joint.nv],
            model.lowerPositionLimit[joint.idx_q : joint.idx_q + joint.nq],
            model.upperPositionLimit[joint.idx_q : joint.idx_q + joint.nq],
        )
        ext.appendBodyToJoint(nid, model.inertias[jid], pin.SE3.Identity())
        ext.armature[ext.joints[nid].idx_v : ext.joints[nid].idx_v + joint.nv] = model.armature[
            joint.idx_v : joint.idx_v + joint.nv
        ]
        new_id[jid] = nid
    _copy_frames(model, ext, new_id)
    gear_map = np.zeros((ext.nv, model.nv))
    base_v = np.zeros(model.nv, dtype=int)
    for jid in range(1, model.njoints):
        joint, nj = model.joints[jid], ext.joints[new_id[jid]]
        for k in range(joint.nv):
            gear_map[nj.idx_v + k, joint.idx_v + k] = 1.0
            base_v[joint.idx_v + k] = nj.idx_v + k
        if jid in rotor_of:
            gear_map[ext.joints[rotor_of[jid]].idx_v, joint.idx_v] = by_joint[names[jid]].gear
    return GearedModel(ext, gear_map, base_v, tuple(f"{r.joint}_rotor" for r in rotors))


def _copy_frames(model: pin.Model, ext: pin.Model, new_id: dict[int, int]) -> None:
    """Every frame of `model` onto the matching joints of `ext`, parents before children."""
    for frame in model.frames:
        if ext.existFrame(frame.name):
            continue  # the universe
        parent_frame = model.frames[frame.parentFrame].name
        ext.addFrame(
            pin.Frame(
                frame.name,
                new_id[frame.parentJoint],
                ext.getFrameId(parent_frame),
                frame.placement,
                frame.type,
                frame.inertia,
            ),
            False,  # the frame's inertia is already in its joint's body
        )

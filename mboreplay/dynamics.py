"""Batch rigid-body dynamics over samples: momentum p = M(q)·q̇ and β = G(q) − C(q, q̇)ᵀ·q̇.

The observer needs, at every sample, the generalised momentum and the term β of the momentum
equation ṗ = τ + τ_f − β + τ_ext. Calling pinocchio once per sample costs tens of µs; here one
recursive pass over the joints of a fixed-base tree acts on whole arrays of samples.

For joint k with motion subspace S_k, body twists V_i and subtree spatial momentum H_k
(all in joint k's frame, from the model's own placements, axes and inertias):

    p_k = S_kᵀ H_k + armature_k · q̇_k
    (Cᵀ q̇)_k = ∂T/∂q_k = (V_k ×ₘ S_k)ᵀ H_k     (T the kinetic energy; any C with Ṁ = C + Cᵀ)
    G_k = −S_kᵀ (gravity wrench on the subtree of k)

Armature is constant, so it adds to M's diagonal and not to C. With a fixed base each leg is an
independent chain (M is block-diagonal per chain); the pass handles any fixed-base tree of
revolute and prismatic joints.

Speed: the pass is traced once per model into a straight-line program of numpy ufunc calls
(mboreplay.codegen: constants folded, exact zeros of the geometry dropped, common
subexpressions shared, buffers reused through `out=`), then run chunk by chunk. cos and sin
come from tan(θ/2), because numpy vectorises tan but not cos and sin. Each of the program's
~600 calls per chunk is made cheap: rows, buffers, ufuncs and constants are locals, `out` is
positional, and the scratch rows start on cache lines (numpy's own large arrays do not, which
costs ~15 % in split vector loads).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import pinocchio as pin

from mboreplay.codegen import (
    ZERO,
    Comp,
    Mat,
    Tape,
    Vec,
    add,
    compile_kernel,
    const_mat,
    const_vec,
    cross,
    dot,
    matvec,
    mul,
    sub,
    tan,
    transpose,
    vadd,
    vscale,
)
from mboreplay.errors import ModelError
from mboreplay.timegrid import aligned_empty

if TYPE_CHECKING:
    from mboreplay.robot import RobotModel
    from mboreplay.rotors import GearedModel

#: Samples per chunk: large enough to amortise numpy's per-call cost, small enough for the cache.
CHUNK = 8192
_PAD = 8  # float64s between the rows of a scratch block (rows 2^k apart alias in the cache)


# --------------------------------------------------------------------------------- joints
@dataclass(frozen=True)
class _Joint:
    """What the pass needs of one 1-DoF joint and the body it moves (constants only)."""

    row: int  # index in v
    parent: int  # index into the joint table (= model joint id − 1), −1 for the fixed root
    prismatic: bool
    axis: Vec  # unit axis in the joint frame
    aligned: int  # k if the axis is ±e_k, else −1
    sign: float  # the sign of that component
    rot_p: Mat | None  # placement rotation (parent ← joint at q = 0), None if the identity
    pos_p: Vec  # placement translation, parent frame
    axis_parent: Vec  # R_P · axis (a prismatic joint translates along it)
    mass: float
    mc: Vec  # m·c, c the COM in the joint frame
    inertia_o: Mat  # rotational inertia about the joint origin, joint frame
    armature: float
    subtree_mass: float


def _close(a: np.ndarray, b: np.ndarray) -> bool:
    """np.allclose(a, b) for a finite b, at a fraction of its cost."""
    return bool(np.all(np.abs(np.asarray(a) - b) <= 1e-8 + 1e-5 * np.abs(b)))


def _classify(model: pin.Model, jid: int) -> tuple[bool, np.ndarray]:
    """(prismatic?, unit axis in the joint frame), from the joint's motion subspace and law."""
    jm = model.joints[jid]
    jd = jm.createData()
    jm.calc(jd, pin.neutral(model))
    s = np.asarray(jd.S).reshape(6)
    lin, ang = s[:3], s[3:]
    name = model.names[jid]
    if np.linalg.norm(ang) > 0.5 and np.linalg.norm(lin) < 1e-12:
        prismatic, axis = False, ang / np.linalg.norm(ang)
    elif np.linalg.norm(lin) > 0.5 and np.linalg.norm(ang) < 1e-12:
        prismatic, axis = True, lin / np.linalg.norm(lin)
    else:
        raise ModelError(f"joint {name!r} ({jm.shortname()}) is neither revolute nor prismatic")
    q = pin.neutral(model)
    theta = 0.7
    if jm.nq == 2:  # continuous joint: (cos θ, sin θ)
        q[jm.idx_q : jm.idx_q + 2] = (np.cos(theta), np.sin(theta))
    else:
        q[jm.idx_q] = theta
    jm.calc(jd, q)
    if prismatic:
        ok = _close(jd.M.rotation, np.eye(3)) and _close(jd.M.translation, theta * axis)
    else:
        ok = _close(jd.M.rotation, pin.AngleAxis(theta, axis).matrix()) and _close(
            jd.M.translation, np.zeros(3))
    if not ok:
        raise ModelError(f"joint {name!r} ({jm.shortname()}): unsupported motion law")
    return prismatic, axis


def _joint_table(model: pin.Model) -> list[_Joint]:
    """The joints in tree order, with their constants; raise for what the pass cannot do."""
    if model.njoints > 1 and model.joints[1].nv == 6:
        raise ModelError("batch dynamics needs a fixed-base model (the observer ignores the "
                         "torso's motion); load the robot without a floating base")
    subtree = [float(model.inertias[j].mass) for j in range(model.njoints)]
    for j in range(model.njoints - 1, 0, -1):
        subtree[model.parents[j]] += subtree[j]
    table: list[_Joint] = []
    for j in range(1, model.njoints):
        jm = model.joints[j]
        if jm.nv != 1:
            raise ModelError(f"joint {model.names[j]!r} has {jm.nv} DoF; only 1-DoF joints work")
        prismatic, axis = _classify(model, j)
        k = int(np.argmax(np.abs(axis)))
        placement = model.jointPlacements[j]
        rot = np.asarray(placement.rotation)
        inertia = model.inertias[j]
        m = float(inertia.mass)
        c = np.asarray(inertia.lever)
        i_o = np.asarray(inertia.inertia) + m * (float(c @ c) * np.eye(3) - np.outer(c, c))
        table.append(_Joint(
            row=int(jm.idx_v),
            parent=int(model.parents[j]) - 1,
            prismatic=prismatic,
            axis=const_vec(axis),
            aligned=k if np.count_nonzero(axis) == 1 else -1,
            sign=float(np.sign(axis[k])),
            rot_p=None if np.array_equal(rot, np.eye(3)) else const_mat(rot),
            pos_p=const_vec(np.asarray(placement.translation)),
            axis_parent=const_vec(rot @ axis),
            mass=m,
            mc=const_vec(m * c),
            inertia_o=const_mat(i_o),
            armature=float(model.armature[jm.idx_v]),
            subtree_mass=subtree[j],
        ))
    return table


class _Rotation:
    """R = R_P · Rot(axis, θ) of one joint for a batch of angles, applied to vectors."""

    def __init__(self, joint: _Joint, q: Comp) -> None:
        self.j = joint
        self.full: Mat | None = None
        if joint.prismatic:
            return
        t = tan(q * (0.5 * joint.sign))  # aligned: the angle about +e_k is sign·q
        two_inv = 2.0 / (t * t + 1.0)
        self.c = two_inv - 1.0  # (1 − t²)/(1 + t²)
        self.s = t * two_inv  # 2t/(1 + t²)
        if joint.aligned < 0:  # Rodrigues, entry by entry: c·I + s·[a]× + (1 − c)·a·aᵀ
            a = [0.0 if x is None else x * joint.sign for x in joint.axis]
            skew = ((0.0, -a[2], a[1]), (a[2], 0.0, -a[0]), (-a[1], a[0], 0.0))
            one_c = 1.0 - self.c
            rows = []
            for i in range(3):
                row: list[Comp] = []
                for k in range(3):
                    entry = one_c * (a[i] * a[k]) if a[i] * a[k] != 0.0 else None
                    if i == k:
                        entry = add(entry, self.c)
                    if skew[i][k] != 0.0:
                        entry = add(entry, self.s * skew[i][k])
                    row.append(entry)
                rows.append((row[0], row[1], row[2]))
            self.full = (rows[0], rows[1], rows[2])

    def _rot(self, x: Vec, inverse: bool) -> Vec:
        """Rot(θ)·x, or Rot(θ)ᵀ·x."""
        if self.j.prismatic:
            return x
        if self.full is not None:
            return matvec(transpose(self.full) if inverse else self.full, x)
        k = self.j.aligned
        i, m = (k + 1) % 3, (k + 2) % 3
        xi, xm = x[i], x[m]
        out: list[Comp] = [None, None, None]
        out[k] = x[k]
        if inverse:
            out[i] = add(mul(xi, self.c), mul(xm, self.s))
            out[m] = sub(mul(xm, self.c), mul(xi, self.s))
        else:
            out[i] = sub(mul(xi, self.c), mul(xm, self.s))
            out[m] = add(mul(xm, self.c), mul(xi, self.s))
        return (out[0], out[1], out[2])

    def to_child(self, x: Vec) -> Vec:
        """Rᵀ·x: a vector of the parent frame in the joint frame."""
        if self.j.rot_p is not None:
            x = matvec(transpose(self.j.rot_p), x)
        return self._rot(x, inverse=True)

    def to_parent(self, x: Vec) -> Vec:
        """R·x: a vector of the joint frame in the parent frame."""
        x = self._rot(x, inverse=False)
        if self.j.rot_p is not None:
            x = matvec(self.j.rot_p, x)
        return x


def _subtrees(joints: list[_Joint]) -> list[list[int]]:
    """Table indices of each subtree hanging from the root (each leg, for a legged robot)."""
    root_of: list[int] = []
    for i, j in enumerate(joints):
        root_of.append(i if j.parent < 0 else root_of[j.parent])
    return [[i for i in range(len(joints)) if root_of[i] == r]
            for r in range(len(joints)) if joints[r].parent < 0]


def _momentum_pass(joints: list[_Joint], gravity: Vec, qt: Sequence[Comp],
                   qdt: Sequence[Comp]) -> tuple[dict[int, Comp], dict[int, Comp]]:
    """The recursion itself, on components of any kind; returns p and β by row of v.

    Subtrees of the root are independent and done one after the other, so that a traced
    program keeps only one leg's intermediates alive at a time.
    """
    p: dict[int, Comp] = {}
    beta: dict[int, Comp] = {}
    for tree in _subtrees(joints):
        _subtree_pass(joints, tree, gravity, qt, qdt, p, beta)
    return p, beta


def _subtree_pass(joints: list[_Joint], tree: list[int], gravity: Vec, qt: Sequence[Comp],
                  qdt: Sequence[Comp], p: dict[int, Comp], beta: dict[int, Comp]) -> None:
    """Forward then backward over one subtree (table indices in tree order)."""
    rots: dict[int, _Rotation] = {}
    omega: dict[int, Vec] = {}
    vel: dict[int, Vec] = {}
    grav: dict[int, Vec] = {}
    offset: dict[int, Vec] = {}  # the joint's origin in the parent frame (moves for prismatic)
    mom_l: dict[int, Vec] = {}  # subtree momentum: linear, and angular about the joint origin
    mom_a: dict[int, Vec] = {}
    first: dict[int, Vec] = {}  # subtree Σ m·c, joint frame
    for idx in tree:  # forward: twists and gravity in each joint frame
        j = joints[idx]
        qj, qdj = qt[j.row], qdt[j.row]
        rot = _Rotation(j, qj)
        if j.parent < 0:
            w_par, v_par, g_par = ZERO, ZERO, gravity
        else:
            w_par, v_par, g_par = omega[j.parent], vel[j.parent], grav[j.parent]
        pos = vadd(j.pos_p, vscale(j.axis_parent, qj)) if j.prismatic else j.pos_p
        w = rot.to_child(w_par)
        v = rot.to_child(vadd(v_par, cross(w_par, pos)))
        if j.prismatic:
            v = vadd(v, vscale(j.axis, qdj))
        else:
            w = vadd(w, vscale(j.axis, qdj))
        rots[idx] = rot
        offset[idx] = pos
        omega[idx] = w
        vel[idx] = v
        grav[idx] = rot.to_child(g_par)
        mom_l[idx] = vadd(vscale(v, j.mass), cross(w, j.mc))
        mom_a[idx] = vadd(matvec(j.inertia_o, w), cross(j.mc, v))
        first[idx] = j.mc
    for idx in reversed(tree):  # backward: subtree sums, then the outputs
        j = joints[idx]
        h_l, h_a, mc, w, v, g = mom_l[idx], mom_a[idx], first[idx], omega[idx], vel[idx], grav[idx]
        if j.prismatic:
            pk = dot(j.axis, h_l)
            coriolis = dot(cross(w, j.axis), h_l)
            gk = mul(dot(j.axis, g), -j.subtree_mass)
        else:
            pk = dot(j.axis, h_a)
            coriolis = add(dot(cross(v, j.axis), h_l), dot(cross(w, j.axis), h_a))
            gk = dot(j.axis, cross(g, mc))  # −a·(mc × g)
        if j.armature:
            pk = add(pk, mul(qdt[j.row], j.armature))
        p[j.row] = pk
        beta[j.row] = sub(gk, coriolis)
        if j.parent >= 0:
            rot, pos, k = rots[idx], offset[idx], j.parent
            l_par = rot.to_parent(h_l)
            mom_l[k] = vadd(mom_l[k], l_par)
            mom_a[k] = vadd(mom_a[k], vadd(rot.to_parent(h_a), cross(pos, l_par)))
            first[k] = vadd(first[k], vadd(rot.to_parent(mc), vscale(pos, j.subtree_mass)))


# ------------------------------------------------------------------------------ the API
#: Compiled programs, by model structure, row order and scales: a model is traced once.
_KERNELS: dict[tuple[Any, ...], tuple[Callable[..., None], int]] = {}


def _trace(joints: list[_Joint], gravity: Vec, order: list[int],
           scales: dict[str, list[float]]) -> tuple[Callable[..., None], int]:
    """Trace the pass with symbolic rows in the caller's order, and compile it."""
    row_of = {v: i for i, v in enumerate(order)}  # v index → caller's row
    nv = len(order)
    tape = Tape()
    qs = [tape.input("q", row_of[v]) for v in range(nv)]
    qds = [tape.input("qd", row_of[v]) for v in range(nv)]
    p, beta = _momentum_pass(joints, gravity, qs, qds)
    outputs = []
    for name, values in (("p", p), ("beta", beta)):
        for v, value in values.items():
            k = scales[name][row_of[v]]
            outputs.append((name, row_of[v], value if k == 1.0 else mul(value, k)))
    return compile_kernel(tape, outputs)


class BatchDynamics:
    """p = M(q)·q̇ and β = G(q) − C(q, q̇)ᵀ·q̇ for many samples of one fixed-base model.

    Inputs and outputs are indexed like pinocchio's v (`robot.joint_names` order); angles are
    joint angles in rad (a continuous joint's angle, not its cos and sin).
    """

    def __init__(
        self,
        robot: RobotModel | pin.Model,
        order: Sequence[int] | None = None,
        scale: Sequence[float] | np.ndarray | None = None,
        beta_scale: Sequence[float] | np.ndarray | None = None,
    ) -> None:
        """Trace and compile the pass for `robot`.

        `order[i]` is the v index of row i of the inputs and outputs (default: v order), and
        `scale[i]` multiplies row i of p and of β (e.g. a sign convention), `beta_scale[i]` that
        of β instead when given; all are folded into the compiled program, so they cost nothing
        per sample.
        """
        model = robot if isinstance(robot, pin.Model) else robot.model
        self.model = model
        self.nv = int(model.nv)
        self._joints = _joint_table(model)
        self._gravity = const_vec(np.asarray(model.gravity.linear))
        order = list(range(self.nv)) if order is None else [int(i) for i in order]
        if sorted(order) != list(range(self.nv)):
            raise ValueError(f"order must be a permutation of 0..{self.nv - 1}")
        scale = [1.0] * self.nv if scale is None else [float(s) for s in scale]
        scales = {"p": scale,
                  "beta": scale if beta_scale is None else [float(s) for s in beta_scale]}
        key = (tuple(self._joints), self._gravity, tuple(order), tuple(scales["p"]),
               tuple(scales["beta"]))
        if key not in _KERNELS:
            _KERNELS[key] = _trace(self._joints, self._gravity, order, scales)
        self._kernel, self._n_bufs = _KERNELS[key]

    def momentum_beta(
        self, q: np.ndarray, qd: np.ndarray, *, chunk: int = CHUNK
    ) -> tuple[np.ndarray, np.ndarray]:
        """(p, β), each N × nv (kg·m²/s, Nm), from angles and velocities N × nv (rad, rad/s).

        Columns are in the constructor's `order` (v order by default).
        """
        q = np.asarray(q, dtype=float)
        qd = np.asarray(qd, dtype=float)
        if q.ndim != 2 or q.shape != qd.shape or q.shape[1] != self.nv:
            raise ValueError(f"q and qd must be N × {self.nv}; got {q.shape} and {qd.shape}")
        pt, bt = self.momentum_beta_rows(q.T, qd.T, chunk=chunk)
        return pt.T, bt.T

    def momentum_beta_rows(
        self, qt: np.ndarray, qdt: np.ndarray, *, chunk: int = CHUNK
    ) -> tuple[np.ndarray, np.ndarray]:
        """The same with time along the last axis: nv × N in, two nv × N arrays out."""
        n = qt.shape[1]
        pt = aligned_empty(self.nv, n)
        bt = aligned_empty(self.nv, n)
        size = min(chunk, n)
        scratch = aligned_empty(self._n_bufs + 2 * self.nv, size, pad=_PAD)
        bufs = list(scratch[:self._n_bufs])
        qc = scratch[self._n_bufs:self._n_bufs + self.nv]
        qdc = scratch[self._n_bufs + self.nv:]
        for s in range(0, n, chunk):
            e = min(n, s + chunk)
            m = e - s
            if m != size:
                bufs = [b[:m] for b in bufs]
                qc, qdc = qc[:, :m], qdc[:, :m]
            np.copyto(qc, qt[:, s:e])  # contiguous rows (the log is sample-major)
            np.copyto(qdc, qdt[:, s:e])
            self._kernel(qc, qdc, pt[:, s:e], bt[:, s:e], bufs)  # each row a contiguous run
        return pt, bt

    def frame_positions(self, q: np.ndarray, frames: Sequence[str]) -> dict[str, np.ndarray]:
        """Positions (N × 3, m, root frame) of named frames, by batch forward kinematics."""
        q = np.asarray(q, dtype=float)
        model = self.model
        n = len(q)
        wanted = {}
        for name in frames:
            fid = model.getFrameId(name)
            if fid >= len(model.frames):
                raise ModelError(f"the model has no frame {name!r}")
            wanted[name] = model.frames[fid]
        out = {name: np.empty((n, 3)) for name in frames}
        eye: Mat = ((1.0, None, None), (None, 1.0, None), (None, None, 1.0))
        units: list[Vec] = [(1.0, None, None), (None, 1.0, None), (None, None, 1.0)]
        for s in range(0, n, CHUNK):
            e = min(n, s + CHUNK)
            qt = np.ascontiguousarray(q[s:e].T)
            rot_w: list[Mat] = []  # root ← joint rotation (table order = model order − 1)
            pos_w: list[Vec] = []
            for j in self._joints:
                r_par, o_par = (eye, ZERO) if j.parent < 0 else (rot_w[j.parent],
                                                                     pos_w[j.parent])
                pos = vadd(j.pos_p, vscale(j.axis_parent, qt[j.row])) if j.prismatic else j.pos_p
                rot = _Rotation(j, qt[j.row])
                cols = [matvec(r_par, rot.to_parent(u)) for u in units]
                rot_w.append(transpose((cols[0], cols[1], cols[2])))
                pos_w.append(vadd(o_par, matvec(r_par, pos)))
            for name, frame in wanted.items():
                local = const_vec(np.asarray(frame.placement.translation))
                jid = int(frame.parentJoint)
                p = local if jid == 0 else vadd(pos_w[jid - 1], matvec(rot_w[jid - 1], local))
                for c in range(3):
                    out[name][s:e, c] = 0.0 if p[c] is None else p[c]
        return out


class GearedDynamics:
    """Batch p = M·q̇ and β = G − Cᵀ·q̇ on the driven joints of a model with rotor bodies.

    The extended model (links and rotors, mboreplay.rotors) runs through BatchDynamics at
    q_ext = T·q, q̇_ext = T·q̇; then p = Tᵀ·p_ext and β = Tᵀ·β_ext (T the gear map), so the rotors'
    spin and its coupling with the links that carry them are in both.
    """

    def __init__(self, geared: GearedModel) -> None:
        self.geared = geared
        self.nv = int(geared.gear_map.shape[1])
        self._batch = BatchDynamics(geared.model)
        self._gear = np.ascontiguousarray(geared.gear_map)

    def momentum_beta_rows(
        self, qt: np.ndarray, qdt: np.ndarray, *, chunk: int = CHUNK
    ) -> tuple[np.ndarray, np.ndarray]:
        """(p, β), nv × N each, from joint angles and velocities nv × N (rad, rad/s)."""
        p_ext, beta_ext = self._batch.momentum_beta_rows(
            self._gear @ qt, self._gear @ qdt, chunk=chunk
        )
        return self._gear.T @ p_ext, self._gear.T @ beta_ext


def momentum_and_beta(
    robot: RobotModel, q: np.ndarray, qd: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """P = M(q)·q̇ (armature included) and β = G − Cᵀ·q̇ for N samples (robot.joint_names order)."""
    return BatchDynamics(robot).momentum_beta(q, qd)

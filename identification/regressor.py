"""The identification regressor: τ_m = Y(q, q̇, q̈)·φ + armature·q̈ + c·sign(q̇) + d·q̇.

Y comes from `pinocchio.computeJointTorqueRegressor`, one call per sample (there is no batch
API), in pinocchio's per-body order (see `identification.inertia`). Pinocchio's regressor
omits the armature, so diag(q̈) columns are added, and friction columns sign(q̇) and q̇ (the
friction torque τ_f = −c·sign(q̇) − d·q̇ opposes the motion, so the motor supplies +c, +d).

Rows are grouped per joint: a joint's torque depends only on the bodies of its subtree, so
each group stores just those columns. A legged robot on a fixed base (the torso assumed
still) thus splits into one independent chain per leg. Each group is reduced by a QR
factorisation as it is built (A = Q·R, keep R, Qᵀb and |b − Q·Qᵀb|²), which is all a
least-squares program needs: |A·θ − b|² = |R·θ − Qᵀb|² + |b − Q·Qᵀb|².
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from identification.options import FRICTION_MODELS
from mboreplay.errors import ConfigError
from mboreplay.params import PARAM_NAMES
from mboreplay.robot import RobotModel

KINDS = ("armature", "coulomb", "viscous", "offset")


@dataclass(frozen=True)
class Layout:
    """The parameter vector θ: bodies' φ, then armature, Coulomb, viscous, offset groups.

    Each body has 10 entries; each kind of group only appears when modelled.

    `bodies` are keyed by the joint that moves them (model order). A group is one joint, or,
    with tying, the joints of one type across legs (the abads, the hips, the knees).
    """

    bodies: tuple[str, ...]
    joints: tuple[str, ...]
    groups: tuple[tuple[str, ...], ...]
    armature: bool
    friction: bool
    offset: bool = False

    @property
    def n_inertial(self) -> int:
        """Number of inertial parameters (10 per body)."""
        return 10 * len(self.bodies)

    @property
    def size(self) -> int:
        """Length of θ."""
        return self.n_inertial + len(self.groups) * len(self.kinds)

    @property
    def kinds(self) -> tuple[str, ...]:
        """The per-group kinds present, in θ order."""
        present = {
            "armature": self.armature,
            "coulomb": self.friction,
            "viscous": self.friction,
            "offset": self.offset,
        }
        return tuple(k for k in KINDS if present[k])

    def body_slice(self, body: str) -> slice:
        """θ entries of one body's φ."""
        i = self.bodies.index(body)
        return slice(10 * i, 10 * i + 10)

    def group_of(self, joint: str) -> int:
        """Index of the group a joint belongs to."""
        for g, members in enumerate(self.groups):
            if joint in members:
                return g
        raise KeyError(joint)

    def _offset(self, kind: str) -> int | None:
        if kind not in self.kinds:
            return None
        return self.n_inertial + len(self.groups) * self.kinds.index(kind)

    def index(self, kind: str, joint: str) -> int | None:
        """θ index of a joint's "armature", "coulomb", "viscous" or "offset" entry, or None."""
        off = self._offset(kind)
        return None if off is None else off + self.group_of(joint)

    @property
    def names(self) -> tuple[str, ...]:
        """Readable names of the θ entries."""
        out = [f"{b}.{n}" for b in self.bodies for n in PARAM_NAMES]
        labels = ["+".join(g) for g in self.groups]
        for kind in self.kinds:
            out += [f"{lab}.{kind}" for lab in labels]
        return tuple(out)

    @property
    def nonnegative(self) -> np.ndarray:
        """Mask of θ's entries that physics makes ≥ 0 (armature, Coulomb, viscous)."""
        mask = np.zeros(self.size, dtype=bool)
        for kind in ("armature", "coulomb", "viscous"):
            off = self._offset(kind)
            if off is not None:
                mask[off : off + len(self.groups)] = True
        return mask

    @property
    def inertial_mask(self) -> np.ndarray:
        """Boolean mask of θ's inertial entries."""
        mask = np.zeros(self.size, dtype=bool)
        mask[: self.n_inertial] = True
        return mask


def make_layout(
    robot: RobotModel,
    *,
    armature: bool = True,
    friction: str = "coulomb-viscous",
    tie: bool = False,
) -> Layout:
    """The parameter layout of a robot; `tie` shares friction and armature per joint type.

    Joint types are positions along the legs (abad, hip, knee on Spirit); tying needs a
    legged model whose legs have equal lengths, and is ignored otherwise.
    """
    if friction not in FRICTION_MODELS:
        raise ConfigError(f"friction model {friction!r}; known: {', '.join(FRICTION_MODELS)}")
    joints = robot.joint_names
    legs = list(robot.legs.values())
    if tie and legs and len({len(leg) for leg in legs}) == 1:
        groups = tuple(tuple(leg[k] for leg in legs) for k in range(len(legs[0])))
        tied = {j for g in groups for j in g}
        groups += tuple((j,) for j in joints if j not in tied)
    else:
        groups = tuple((j,) for j in joints)
    return Layout(
        joints, joints, groups, armature, friction != "none", friction == "coulomb-viscous-offset"
    )


@dataclass
class RowBlock:
    """The rows of one joint: its nonzero columns, QR-reduced, and what validation needs.

    `R` (k×k) and `z` (k) with k = len(cols) reduce |A·θ[cols] − b|² to |R·θ[cols] − z|² +
    `rest`. `A` and `b` are kept for predictions; `tau` is the measured torque (b adds back
    what the program does not fit, such as a fixed armature), `t` the sample times.
    """

    joint: str
    cols: np.ndarray
    A: np.ndarray
    b: np.ndarray
    tau: np.ndarray
    t: np.ndarray
    R: np.ndarray = field(init=False)
    z: np.ndarray = field(init=False)
    rest: float = field(init=False)

    def __post_init__(self) -> None:
        if len(self.b):
            Qm, R = np.linalg.qr(self.A, mode="reduced")
            self.R, self.z = R, Qm.T @ self.b
            self.rest = float(np.sum((self.b - Qm @ self.z) ** 2))
        else:
            self.R = np.zeros((0, len(self.cols)))
            self.z = np.zeros(0)
            self.rest = 0.0

    def __len__(self) -> int:
        return len(self.b)

    def predict(self, theta: np.ndarray) -> np.ndarray:
        """The modelled torque (Nm) of these rows, plus what was fixed (b − τ)."""
        return self.A @ theta[self.cols] + (self.tau - self.b)

    def sse(self, theta: np.ndarray) -> float:
        """Sum of squared torque errors (Nm²), from the QR reduction."""
        r = self.R @ theta[self.cols] - self.z
        return float(r @ r) + self.rest


@dataclass
class Regression:
    """All rows of some logs, grouped per joint, for one layout."""

    layout: Layout
    blocks: dict[str, RowBlock]
    samples: int

    @property
    def rows(self) -> int:
        """Number of equations."""
        return sum(len(b) for b in self.blocks.values())

    def merged(self, other: Regression) -> Regression:
        """These rows and another regression's, stacked per joint."""
        blocks = {}
        for j in self.layout.joints:
            a, b = self.blocks[j], other.blocks[j]
            blocks[j] = RowBlock(
                j,
                a.cols,
                np.vstack([a.A, b.A]),
                np.concatenate([a.b, b.b]),
                np.concatenate([a.tau, b.tau]),
                np.concatenate([a.t, b.t]),
            )
        return Regression(self.layout, blocks, self.samples + other.samples)


def subtree_bodies(robot: RobotModel) -> dict[str, list[str]]:
    """Per joint, the bodies (keyed by joint) whose inertia its torque depends on."""
    model = robot.model
    names = set(robot.joint_names)
    return {
        j: [model.names[k] for k in model.subtrees[model.getJointId(j)] if model.names[k] in names]
        for j in robot.joint_names
    }


def build_regression(
    robot: RobotModel,
    layout: Layout,
    q: np.ndarray,
    qd: np.ndarray,
    qdd: np.ndarray,
    tau: np.ndarray,
    t: np.ndarray,
    valid: np.ndarray,
    *,
    coulomb: np.ndarray | None = None,
    fixed_armature: Mapping[str, float] | None = None,
) -> Regression:
    """Rows for samples of joint angles (N × joints, `robot.joint_names` order).

    `valid` (N × joints, bool) selects the rows. `coulomb` is the Coulomb column (default
    sign(q̇); see `identification.filtering.Filtered.coulomb`). With `layout.armature` off,
    `fixed_armature` (joint → kg·m², default the model's) times q̈ is subtracted from τ.
    """
    joints = robot.joint_names
    n = len(t)
    valid = np.asarray(valid, dtype=bool)
    if q.shape != (n, len(joints)) or valid.shape != q.shape:
        raise ValueError(f"expected arrays of shape {(n, len(joints))}")
    coulomb = np.sign(qd) if coulomb is None else coulomb
    model, data = robot.model, robot.model.createData()
    vidx = np.array([robot.v_index[j] for j in joints])
    configs = robot.q_from_angles(q)
    v = np.zeros((n, robot.nv))
    a = np.zeros((n, robot.nv))
    v[:, vidx] = qd
    a[:, vidx] = qdd
    sub = subtree_bodies(robot)
    body_cols = {
        j: np.concatenate(
            [
                np.arange(10 * layout.bodies.index(b), 10 * layout.bodies.index(b) + 10)
                for b in sub[j]
            ]
        )
        for j in joints
    }
    # pinocchio's regressor columns of each body: joint id − 1 (fixed base)
    pin_cols = {
        j: np.concatenate(
            [
                np.arange(10 * (model.getJointId(b) - 1), 10 * (model.getJointId(b) - 1) + 10)
                for b in sub[j]
            ]
        )
        for j in joints
    }
    used = np.flatnonzero(valid.any(axis=1))
    rows = {j: np.zeros((len(used), len(body_cols[j]))) for j in joints}
    for r, k in enumerate(used):
        Y = pin.computeJointTorqueRegressor(model, data, configs[k], v[k], a[k])
        for i, j in enumerate(joints):
            rows[j][r] = Y[vidx[i], pin_cols[j]]
    fixed = dict(robot.armature) if fixed_armature is None else dict(fixed_armature)
    blocks = {}
    for i, j in enumerate(joints):
        keep = valid[used, i]
        k = used[keep]
        extra_cols, extra = [], []
        for kind, column in (
            ("armature", qdd[k, i]),
            ("coulomb", coulomb[k, i]),
            ("viscous", qd[k, i]),
            ("offset", np.ones(len(k))),
        ):
            idx = layout.index(kind, j)
            if idx is not None:
                extra_cols.append(idx)
                extra.append(column)
        A = np.column_stack([rows[j][keep], *extra]) if extra else rows[j][keep]
        b = tau[k, i].astype(float)
        if not layout.armature:
            b = b - fixed.get(j, 0.0) * qdd[k, i]
        cols = np.concatenate([body_cols[j], np.array(extra_cols, dtype=int)]).astype(int)
        blocks[j] = RowBlock(j, cols, A, b, tau[k, i].astype(float), t[k])
    return Regression(layout, blocks, len(used))


def theta_from_parameters(
    layout: Layout,
    bodies: Mapping[str, np.ndarray],
    friction: Mapping[str, tuple[float, float]] | None = None,
    armature: Mapping[str, float] | None = None,
    offset: Mapping[str, float] | None = None,
) -> np.ndarray:
    """θ from per-body φ, per-joint (c, d), armature and offset (Nm).

    A group of tied joints takes its joints' mean.
    """
    theta = np.zeros(layout.size)
    for b in layout.bodies:
        theta[layout.body_slice(b)] = bodies[b]
    for g, members in enumerate(layout.groups):
        del g
        j0 = members[0]
        if layout.armature and armature is not None:
            theta[layout.index("armature", j0)] = np.mean([armature.get(j, 0.0) for j in members])
        if layout.friction and friction is not None:
            c = np.mean([friction.get(j, (0.0, 0.0))[0] for j in members])
            d = np.mean([friction.get(j, (0.0, 0.0))[1] for j in members])
            theta[layout.index("coulomb", j0)] = c
            theta[layout.index("viscous", j0)] = d
        if layout.offset and offset is not None:
            theta[layout.index("offset", j0)] = np.mean([offset.get(j, 0.0) for j in members])
    return theta


def split_theta(
    layout: Layout, theta: np.ndarray
) -> tuple[dict[str, np.ndarray], dict[str, tuple[float, float]], dict[str, float]]:
    """(bodies φ, joint → (c, d), joint → armature) from θ; absent entries are left out.

    Offsets: `offsets(layout, θ)`.
    """
    bodies = {b: np.array(theta[layout.body_slice(b)]) for b in layout.bodies}
    friction: dict[str, tuple[float, float]] = {}
    armature: dict[str, float] = {}
    for j in layout.joints:
        ia, ic, iv = (layout.index(k, j) for k in ("armature", "coulomb", "viscous"))
        if ia is not None:
            armature[j] = float(theta[ia])
        if ic is not None and iv is not None:
            friction[j] = (float(theta[ic]), float(theta[iv]))
    return bodies, friction, armature


def offsets(layout: Layout, theta: np.ndarray) -> dict[str, float]:
    """Joint → constant torque offset (Nm), for layouts that model one."""
    return {
        j: float(theta[i]) for j in layout.joints if (i := layout.index("offset", j)) is not None
    }


@dataclass(frozen=True)
class Identifiability:
    """What the (whitened, column-normalised) regressor determines.

    `rank` is the number of base parameters, `cond` the condition number over them, and
    `identifiable[k]` whether θ[k] alone is determined (orthogonal to the null space).
    """

    rank: int
    cond: float
    identifiable: np.ndarray
    singular_values: np.ndarray


#: Relative singular-value threshold for the rank: structural regroupings give ~1e-14 of the
#: largest, weakly excited but real directions stay above ~1e-7 in practice.
RANK_TOL = 1e-9
#: A parameter is identifiable when its unit vector has less than this share in the null space.
NULL_SHARE_TOL = 1e-6


def identifiability(R: np.ndarray) -> Identifiability:
    """Rank, condition number and identifiable parameters of a reduced regressor R (m × p)."""
    norms = np.linalg.norm(R, axis=0)
    scale = np.where(norms > 0, norms, 1.0)
    _, s, Vt = np.linalg.svd(R / scale, full_matrices=True)
    s_full = np.zeros(R.shape[1])
    s_full[: len(s)] = s
    rank = int(np.sum(s_full > RANK_TOL * s_full[0])) if s_full[0] > 0 else 0
    null = Vt[rank:]
    share = np.linalg.norm(null, axis=0) if len(null) else np.zeros(R.shape[1])
    cond = float(s_full[0] / s_full[rank - 1]) if rank else float("inf")
    return Identifiability(rank, cond, (share < NULL_SHARE_TOL) & (norms > 0), s_full)


def stack_full(
    blocks: Sequence[RowBlock], weights: Mapping[str, float], size: int
) -> tuple[np.ndarray, np.ndarray, float, int]:
    """(A N×p, b, 0, rows): every row of the blocks weighted by `weights[joint]` (1/σ).

    The un-reduced residual that `stack_reduced` replaces; for checks and benchmarks.
    """
    parts, rhs = [], []
    for blk in blocks:
        M = np.zeros((len(blk), size))
        M[:, blk.cols] = weights[blk.joint] * blk.A
        parts.append(M)
        rhs.append(weights[blk.joint] * blk.b)
    A = np.vstack(parts)
    return A, np.concatenate(rhs), 0.0, A.shape[0]


def stack_reduced(
    blocks: Sequence[RowBlock], weights: Mapping[str, float], size: int
) -> tuple[np.ndarray, np.ndarray, float, int]:
    """(R p×p, z, rest, rows) of all blocks weighted by `weights[joint]` (1/σ)."""
    parts, rhs, rest, rows = [], [], 0.0, 0
    for blk in blocks:
        if not len(blk):
            continue
        w = weights[blk.joint]
        M = np.zeros((blk.R.shape[0], size))
        M[:, blk.cols] = w * blk.R
        parts.append(M)
        rhs.append(w * blk.z)
        rest += w * w * blk.rest
        rows += len(blk)
    if not parts:
        raise ConfigError("no samples left to identify from (all were excluded)")
    M = np.vstack(parts)
    y = np.concatenate(rhs)
    Qm, R = np.linalg.qr(M, mode="reduced")
    z = Qm.T @ y
    rest += float(np.sum((y - Qm @ z) ** 2))
    return R, z, rest, rows

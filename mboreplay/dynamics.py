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
(constants folded, exact zeros of the geometry dropped, common subexpressions shared, buffers
reused through `out=`), then run chunk by chunk. cos and sin come from tan(θ/2), because numpy
vectorises tan but not cos and sin. Each of the program's ~600 calls per chunk is made cheap:
rows, buffers, ufuncs and constants are locals, `out` is positional, and the scratch rows start
on cache lines (numpy's own large arrays do not, which costs ~15 % in split vector loads).
"""

from __future__ import annotations

import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
import pinocchio as pin

from mboreplay.errors import ModelError

if TYPE_CHECKING:
    from mboreplay.robot import RobotModel

#: Samples per chunk: large enough to amortise numpy's per-call cost, small enough for the cache.
CHUNK = 8192
_ALIGN = 64  # bytes: a cache line, and one AVX-512 register
_PAD = 8  # float64s between the rows of a scratch block (rows 2^k apart alias in the cache)


def _aligned_empty(rows: int, cols: int, *, pad: int = 0) -> np.ndarray:
    """An uninitialised rows × cols float64 array whose rows start on a cache line.

    numpy's large arrays start 16 bytes past a page, so that every load of an elementwise
    loop straddles cache lines; measured here, aligned rows make the pass about 15 % faster.
    With `pad` > 0 the rows are `cols + pad` apart (a view, C-contiguous only when pad = 0).
    """
    stride = cols + pad
    stride += -stride % (_ALIGN // 8)
    if pad == 0 and cols % (_ALIGN // 8):
        stride = cols  # contiguous: only the start is aligned
    raw = np.empty(rows * stride + _ALIGN // 8)
    start = (-raw.ctypes.data % _ALIGN) // 8
    return raw[start:start + rows * stride].reshape(rows, stride)[:, :cols]


# --------------------------------------------------------------------------- the tracer
class _Sym:
    """A per-sample array that exists only as a node of a `_Tape` while the pass is traced."""

    __slots__ = ("id", "tape")
    __array_ufunc__ = None  # numpy scalars defer to the operators below

    def __init__(self, tape: _Tape, node_id: int) -> None:
        self.tape = tape
        self.id = node_id

    def __add__(self, other: Any) -> Any:
        return self.tape.op("add", self, other)

    __radd__ = __add__

    def __sub__(self, other: Any) -> Any:
        return self.tape.op("sub", self, other)

    def __rsub__(self, other: Any) -> Any:
        return self.tape.op("sub", other, self)

    def __mul__(self, other: Any) -> Any:
        return self.tape.op("mul", self, other)

    __rmul__ = __mul__

    def __truediv__(self, other: Any) -> Any:
        return self.tape.op("div", self, other)

    def __rtruediv__(self, other: Any) -> Any:
        return self.tape.op("div", other, self)

    def __neg__(self) -> Any:
        return self.tape.op("neg", self)


_COMMUTATIVE = {"add", "mul"}
_UFUNC = {"add": "add", "sub": "subtract", "mul": "multiply", "div": "divide",
          "neg": "negative", "tan": "tan"}


class _Tape:
    """The trace: nodes (op, args), args being node ids or float constants; with CSE."""

    def __init__(self) -> None:
        self.nodes: list[tuple[str, tuple[int | float, ...]]] = []
        self._memo: dict[tuple[str, tuple[Any, ...]], _Sym] = {}

    def input(self, name: str, row: int) -> _Sym:
        self.nodes.append((name, (row,)))
        return _Sym(self, len(self.nodes) - 1)

    def op(self, op: str, *args: Any) -> Any:
        vals: list[int | float] = []
        for a in args:
            if isinstance(a, _Sym):
                vals.append(a.id)
            else:
                vals.append(float(a))
        consts = [isinstance(a, float) for a in vals]
        if all(consts):  # fold constants
            x = vals[0]
            y = vals[1] if len(vals) > 1 else 0.0
            return {"add": lambda: x + y, "sub": lambda: x - y, "mul": lambda: x * y,
                    "div": lambda: x / y, "neg": lambda: -x, "tan": lambda: float(np.tan(x))}[op]()
        if op == "mul" and 1.0 in (v for v, c in zip(vals, consts, strict=True) if c):
            return args[1] if consts[0] else args[0]
        if op == "mul" and -1.0 in (v for v, c in zip(vals, consts, strict=True) if c):
            return self.op("neg", args[1] if consts[0] else args[0])
        if op in ("add", "sub") and consts[1] and vals[1] == 0.0:
            return args[0]
        if op == "sub" and consts[1]:  # x − c → x + (−c), so constants can merge below
            return self.op("add", args[0], -float(vals[1]))
        if op in ("mul", "add") and consts.count(True) == 1:  # (y ∘ c1) ∘ c2 → y ∘ (c1 ∘ c2)
            node = int(vals[0] if not consts[0] else vals[1])
            c2 = float(vals[1] if consts[1] else vals[0])
            inner_op, inner = self.nodes[node]
            if inner_op == op and sum(isinstance(v, float) for v in inner) == 1:
                y = next(v for v in inner if not isinstance(v, float))
                c1 = next(v for v in inner if isinstance(v, float))
                return self.op(op, _Sym(self, int(y)), c1 * c2 if op == "mul" else c1 + c2)
        folded = self._fold_negation(op, vals, consts)
        if folded is not None:
            return folded
        key_args = tuple(("c", v) if c else ("n", v) for v, c in zip(vals, consts, strict=True))
        if op in _COMMUTATIVE:
            key_args = tuple(sorted(key_args))
        key = (op, key_args)
        if key in self._memo:
            return self._memo[key]
        self.nodes.append((op, tuple(vals)))
        sym = _Sym(self, len(self.nodes) - 1)
        self._memo[key] = sym
        return sym


    def _sym(self, v: int | float) -> Any:
        return _Sym(self, v) if isinstance(v, int) else v

    def _fold_negation(self, op: str, vals: list[int | float], consts: list[bool]) -> Any:
        """Rewrite so that no node is a bare negation where a sign can go elsewhere.

        −(y·k) → y·(−k); −(−y) → y; −(a − b) → b − a; a + (−b) → a − b; a − (−b) → a + b;
        (−a) + b → b − a; (−a)·k → a·(−k). Returns None when nothing applies.
        """
        def neg_of(i: int | float, is_const: bool) -> int | None:
            if is_const:
                return None
            node_op, node_args = self.nodes[int(i)]
            return int(node_args[0]) if node_op == "neg" else None

        if op == "neg":
            node_op, node_args = self.nodes[int(vals[0])]
            if node_op == "neg":
                return self._sym(node_args[0])
            if node_op == "sub":
                return self.op("sub", self._sym(node_args[1]), self._sym(node_args[0]))
            if node_op == "mul" and any(isinstance(a, float) for a in node_args):
                first_const = isinstance(node_args[0], float)
                y, k = (node_args[1], node_args[0]) if first_const else node_args
                return self.op("mul", self._sym(y), -float(k))
            return None
        if op in ("add", "sub", "mul") and len(vals) == 2:
            a, b = vals
            na, nb = neg_of(a, consts[0]), neg_of(b, consts[1])
            if op == "add" and nb is not None:
                return self.op("sub", self._sym(a), _Sym(self, nb))
            if op == "sub" and nb is not None:
                return self.op("add", self._sym(a), _Sym(self, nb))
            if op == "add" and na is not None:
                return self.op("sub", self._sym(b), _Sym(self, na))
            if op == "mul" and na is not None and consts[1]:
                return self.op("mul", _Sym(self, na), -float(b))
            if op == "mul" and nb is not None and consts[0]:
                return self.op("mul", _Sym(self, nb), -float(a))
        return None


def _tan(x: Any) -> Any:
    return x.tape.op("tan", x) if isinstance(x, _Sym) else np.tan(x)


def _compile(tape: _Tape, outputs: list[tuple[str, int, Any]]) -> tuple[Callable[..., None], int]:
    """Python source for the traced program, and the number of scratch buffers it needs.

    The function is `kernel(qt, qdt, p, beta, bufs)`: rows of `qt`/`qdt` are inputs, rows of
    `p`/`beta` outputs, `bufs` scratch arrays of the chunk's length.
    """
    nodes = tape.nodes
    wanted: dict[int, list[tuple[str, int]]] = {}
    const_out: list[tuple[str, int, float]] = []
    for target, row, value in outputs:
        if isinstance(value, _Sym):
            wanted.setdefault(value.id, []).append((target, row))
        else:
            const_out.append((target, row, 0.0 if value is None else float(value)))
    live = set(wanted)
    for i in range(len(nodes) - 1, -1, -1):  # dead-code elimination
        if i in live:
            op, args = nodes[i]
            if op not in ("q", "qd"):
                live.update(a for a in args if isinstance(a, int))
    last_use: dict[int, int] = {}
    for i in sorted(live):
        op, args = nodes[i]
        if op not in ("q", "qd"):
            for a in args:
                if isinstance(a, int):
                    last_use[a] = i
    where: dict[int, str] = {}
    free: list[int] = []
    n_bufs = 0
    consts: dict[str, tuple[str, float]] = {}  # by float.hex(), which tells −0.0 from 0.0
    body: list[str] = []

    def ref(x: int | float) -> str:
        if isinstance(x, int):
            return where[x]
        return consts.setdefault(float(x).hex(), (f"k{len(consts)}", float(x)))[0]

    for i in sorted(live):
        op, args = nodes[i]
        if op in ("q", "qd"):
            where[i] = f"{op}{args[0]}"
            body.extend(f"    copyto({t}{r}, {where[i]})" for t, r in wanted.get(i, []))
            continue
        refs = [ref(a) for a in args]
        for a in set(args):  # an elementwise ufunc may write over an argument it no longer needs
            if isinstance(a, int) and last_use.get(a) == i and where[a].startswith("b_"):
                free.append(int(where[a][2:]))
        direct = wanted.get(i, [])
        if direct and i not in last_use:
            target, row = direct[0]
            dest = f"{target}{row}"
            direct = direct[1:]
        else:
            if free:
                k = free.pop()
            else:
                k, n_bufs = n_bufs, n_bufs + 1
            dest = f"b_{k}"
        where[i] = dest
        body.append(f"    {_UFUNC[op]}({', '.join(refs)}, {dest})")  # positional out: faster
        body.extend(f"    copyto({target}{row}, {dest})" for target, row in direct)
        if i not in last_use and dest.startswith("b_"):
            free.append(int(dest[2:]))
    for target, row, value in const_out:
        body.append(f"    {target}{row}.fill({value!r})")
    # Prologue: rows, buffers, ufuncs and constants bound to locals once per call, so that each
    # of the hundreds of calls below pays no indexing or lookup; constants are float64 0-d
    # arrays, which numpy takes faster than Python floats (same values, same arithmetic).
    used = {name for line in body for name in re.findall(r"\b(?:qd?|p|beta)\d+\b", line)}
    lines = ["def kernel(qt, qdt, p, beta, bufs):"]
    for name in sorted(used):
        base, row = re.fullmatch(r"([a-z]+)(\d+)", name).groups()  # type: ignore[union-attr]
        array = {"q": "qt", "qd": "qdt"}.get(base, base)
        lines.append(f"    {name} = {array}[{row}]")
    if n_bufs:
        lines.append(f"    {', '.join(f'b_{k}' for k in range(n_bufs))}, = bufs")
    if consts:
        lines.append(f"    {', '.join(name for name, _ in consts.values())}, = _CONSTS")
    lines.append("    " + "; ".join(f"{name} = np.{name}" for name in _UFUNC.values())
                 + "; copyto = np.copyto")
    lines.extend(body)
    lines.append("    return None")
    namespace: dict[str, Any] = {"np": np,
                                 "_CONSTS": tuple(np.array(c) for _, c in consts.values())}
    exec(compile("\n".join(lines), "<mboreplay.dynamics kernel>", "exec"), namespace)
    return namespace["kernel"], n_bufs


# ------------------------------------------------------------------ zero-aware component algebra
# A component of a 3-vector: a per-sample value (array or traced node), a constant, or None
# for an exact zero. Zeros of the geometry are dropped before any per-sample work is done.
Comp = Any
Vec = tuple[Comp, Comp, Comp]
Mat = tuple[Vec, Vec, Vec]  # rows
_ZERO: Vec = (None, None, None)


def _add(a: Comp, b: Comp) -> Comp:
    if a is None:
        return b
    if b is None:
        return a
    return a + b


def _sub(a: Comp, b: Comp) -> Comp:
    if b is None:
        return a
    if a is None:
        return -b
    return a - b


def _mul(a: Comp, b: Comp) -> Comp:
    if a is None or b is None:
        return None
    return a * b


def _vadd(x: Vec, y: Vec) -> Vec:
    return (_add(x[0], y[0]), _add(x[1], y[1]), _add(x[2], y[2]))


def _vscale(x: Vec, k: Comp) -> Vec:
    return (_mul(x[0], k), _mul(x[1], k), _mul(x[2], k))


def _cross(x: Vec, y: Vec) -> Vec:
    return (
        _sub(_mul(x[1], y[2]), _mul(x[2], y[1])),
        _sub(_mul(x[2], y[0]), _mul(x[0], y[2])),
        _sub(_mul(x[0], y[1]), _mul(x[1], y[0])),
    )


def _dot(x: Vec, y: Vec) -> Comp:
    return _add(_add(_mul(x[0], y[0]), _mul(x[1], y[1])), _mul(x[2], y[2]))


def _matvec(m: Mat, x: Vec) -> Vec:
    return (_dot(m[0], x), _dot(m[1], x), _dot(m[2], x))


def _transpose(m: Mat) -> Mat:
    return ((m[0][0], m[1][0], m[2][0]), (m[0][1], m[1][1], m[2][1]),
            (m[0][2], m[1][2], m[2][2]))


def _const_vec(v: np.ndarray) -> Vec:
    a, b, c = (None if float(x) == 0.0 else float(x) for x in v)
    return (a, b, c)


def _const_mat(m: np.ndarray) -> Mat:
    return (_const_vec(m[0]), _const_vec(m[1]), _const_vec(m[2]))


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
            axis=_const_vec(axis),
            aligned=k if np.count_nonzero(axis) == 1 else -1,
            sign=float(np.sign(axis[k])),
            rot_p=None if np.array_equal(rot, np.eye(3)) else _const_mat(rot),
            pos_p=_const_vec(np.asarray(placement.translation)),
            axis_parent=_const_vec(rot @ axis),
            mass=m,
            mc=_const_vec(m * c),
            inertia_o=_const_mat(i_o),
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
        t = _tan(q * (0.5 * joint.sign))  # aligned: the angle about +e_k is sign·q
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
                        entry = _add(entry, self.c)
                    if skew[i][k] != 0.0:
                        entry = _add(entry, self.s * skew[i][k])
                    row.append(entry)
                rows.append((row[0], row[1], row[2]))
            self.full = (rows[0], rows[1], rows[2])

    def _rot(self, x: Vec, transpose: bool) -> Vec:
        """Rot(θ)·x, or Rot(θ)ᵀ·x."""
        if self.j.prismatic:
            return x
        if self.full is not None:
            return _matvec(_transpose(self.full) if transpose else self.full, x)
        k = self.j.aligned
        i, m = (k + 1) % 3, (k + 2) % 3
        xi, xm = x[i], x[m]
        out: list[Comp] = [None, None, None]
        out[k] = x[k]
        if transpose:
            out[i] = _add(_mul(xi, self.c), _mul(xm, self.s))
            out[m] = _sub(_mul(xm, self.c), _mul(xi, self.s))
        else:
            out[i] = _sub(_mul(xi, self.c), _mul(xm, self.s))
            out[m] = _add(_mul(xm, self.c), _mul(xi, self.s))
        return (out[0], out[1], out[2])

    def to_child(self, x: Vec) -> Vec:
        """Rᵀ·x: a vector of the parent frame in the joint frame."""
        if self.j.rot_p is not None:
            x = _matvec(_transpose(self.j.rot_p), x)
        return self._rot(x, transpose=True)

    def to_parent(self, x: Vec) -> Vec:
        """R·x: a vector of the joint frame in the parent frame."""
        x = self._rot(x, transpose=False)
        if self.j.rot_p is not None:
            x = _matvec(self.j.rot_p, x)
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
            w_par, v_par, g_par = _ZERO, _ZERO, gravity
        else:
            w_par, v_par, g_par = omega[j.parent], vel[j.parent], grav[j.parent]
        pos = _vadd(j.pos_p, _vscale(j.axis_parent, qj)) if j.prismatic else j.pos_p
        w = rot.to_child(w_par)
        v = rot.to_child(_vadd(v_par, _cross(w_par, pos)))
        if j.prismatic:
            v = _vadd(v, _vscale(j.axis, qdj))
        else:
            w = _vadd(w, _vscale(j.axis, qdj))
        rots[idx] = rot
        offset[idx] = pos
        omega[idx] = w
        vel[idx] = v
        grav[idx] = rot.to_child(g_par)
        mom_l[idx] = _vadd(_vscale(v, j.mass), _cross(w, j.mc))
        mom_a[idx] = _vadd(_matvec(j.inertia_o, w), _cross(j.mc, v))
        first[idx] = j.mc
    for idx in reversed(tree):  # backward: subtree sums, then the outputs
        j = joints[idx]
        h_l, h_a, mc, w, v, g = mom_l[idx], mom_a[idx], first[idx], omega[idx], vel[idx], grav[idx]
        if j.prismatic:
            pk = _dot(j.axis, h_l)
            coriolis = _dot(_cross(w, j.axis), h_l)
            gk = _mul(_dot(j.axis, g), -j.subtree_mass)
        else:
            pk = _dot(j.axis, h_a)
            coriolis = _add(_dot(_cross(v, j.axis), h_l), _dot(_cross(w, j.axis), h_a))
            gk = _dot(j.axis, _cross(g, mc))  # −a·(mc × g)
        if j.armature:
            pk = _add(pk, _mul(qdt[j.row], j.armature))
        p[j.row] = pk
        beta[j.row] = _sub(gk, coriolis)
        if j.parent >= 0:
            rot, pos, k = rots[idx], offset[idx], j.parent
            l_par = rot.to_parent(h_l)
            mom_l[k] = _vadd(mom_l[k], l_par)
            mom_a[k] = _vadd(mom_a[k], _vadd(rot.to_parent(h_a), _cross(pos, l_par)))
            first[k] = _vadd(first[k], _vadd(rot.to_parent(mc), _vscale(pos, j.subtree_mass)))


# ------------------------------------------------------------------------------ the API
#: Compiled programs, by model structure, row order and scales: a model is traced once.
_KERNELS: dict[tuple[Any, ...], tuple[Callable[..., None], int]] = {}


def _trace(joints: list[_Joint], gravity: Vec, order: list[int],
           scales: dict[str, list[float]]) -> tuple[Callable[..., None], int]:
    """Trace the pass with symbolic rows in the caller's order, and compile it."""
    row_of = {v: i for i, v in enumerate(order)}  # v index → caller's row
    nv = len(order)
    tape = _Tape()
    qs = [tape.input("q", row_of[v]) for v in range(nv)]
    qds = [tape.input("qd", row_of[v]) for v in range(nv)]
    p, beta = _momentum_pass(joints, gravity, qs, qds)
    outputs = []
    for name, values in (("p", p), ("beta", beta)):
        for v, value in values.items():
            k = scales[name][row_of[v]]
            outputs.append((name, row_of[v], value if k == 1.0 else _mul(value, k)))
    return _compile(tape, outputs)


class BatchDynamics:
    """p = M(q)·q̇ and β = G(q) − C(q, q̇)ᵀ·q̇ for many samples of one fixed-base model.

    Inputs and outputs are indexed like pinocchio's v (`robot.joint_names` order); angles are
    joint angles in rad (a continuous joint's angle, not its cos and sin).
    """

    def __init__(
        self,
        robot: RobotModel | pin.Model,
        order: Sequence[int] | None = None,
        scale: Sequence[float] | None = None,
        beta_scale: Sequence[float] | None = None,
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
        self._gravity = _const_vec(np.asarray(model.gravity.linear))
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
        pt = _aligned_empty(self.nv, n)
        bt = _aligned_empty(self.nv, n)
        size = min(chunk, n)
        scratch = _aligned_empty(self._n_bufs + 2 * self.nv, size, pad=_PAD)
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
                r_par, o_par = (eye, _ZERO) if j.parent < 0 else (rot_w[j.parent],
                                                                     pos_w[j.parent])
                pos = _vadd(j.pos_p, _vscale(j.axis_parent, qt[j.row])) if j.prismatic else j.pos_p
                rot = _Rotation(j, qt[j.row])
                cols = [_matvec(r_par, rot.to_parent(u)) for u in units]
                rot_w.append(_transpose((cols[0], cols[1], cols[2])))
                pos_w.append(_vadd(o_par, _matvec(r_par, pos)))
            for name, frame in wanted.items():
                local = _const_vec(np.asarray(frame.placement.translation))
                jid = int(frame.parentJoint)
                p = local if jid == 0 else _vadd(pos_w[jid - 1], _matvec(rot_w[jid - 1], local))
                for c in range(3):
                    out[name][s:e, c] = 0.0 if p[c] is None else p[c]
        return out


def momentum_and_beta(
    robot: RobotModel, q: np.ndarray, qd: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """P = M(q)·q̇ (armature included) and β = G − Cᵀ·q̇ for N samples (robot.joint_names order)."""
    return BatchDynamics(robot).momentum_beta(q, qd)

"""Tracing a numeric pass once into a straight-line numpy program, and compiling it.

The batch dynamics (mboreplay.dynamics) writes its recursion once, on components that may be
arrays of samples, constants, exact zeros (None) or `Sym` nodes. Run on `Sym` inputs, the pass
records itself on a `Tape`, which folds constants, drops exact zeros of the geometry, shares
common subexpressions and moves negations into constants; `compile_kernel` turns the live
part into Python source of positional-`out` ufunc calls on reused scratch rows, so that each
chunk of samples costs only the numpy calls themselves. The zero-aware 3-vector algebra
(`add`, `cross`, `matvec`, ...) works on every kind of component, traced or not.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from typing import Any

import numpy as np


# --------------------------------------------------------------------------- the tracer
class Sym:
    """A per-sample array that exists only as a node of a `Tape` while the pass is traced."""

    __slots__ = ("id", "tape")
    __array_ufunc__ = None  # numpy scalars defer to the operators below

    def __init__(self, tape: Tape, node_id: int) -> None:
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


class Tape:
    """The trace: nodes (op, args), args being node ids or float constants; with CSE."""

    def __init__(self) -> None:
        self.nodes: list[tuple[str, tuple[int | float, ...]]] = []
        self._memo: dict[tuple[str, tuple[Any, ...]], Sym] = {}

    def input(self, name: str, row: int) -> Sym:
        """A new input node: row `row` of the kernel's `name` array ("q" or "qd")."""
        self.nodes.append((name, (row,)))
        return Sym(self, len(self.nodes) - 1)

    def op(self, op: str, *args: Any) -> Any:
        """The node of `op` on `args` (nodes or numbers), simplified; a float if all are numbers."""
        vals: list[int | float] = []
        for a in args:
            if isinstance(a, Sym):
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
                return self.op(op, Sym(self, int(y)), c1 * c2 if op == "mul" else c1 + c2)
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
        sym = Sym(self, len(self.nodes) - 1)
        self._memo[key] = sym
        return sym


    def _sym(self, v: int | float) -> Any:
        return Sym(self, v) if isinstance(v, int) else v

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
                return self.op("sub", self._sym(a), Sym(self, nb))
            if op == "sub" and nb is not None:
                return self.op("add", self._sym(a), Sym(self, nb))
            if op == "add" and na is not None:
                return self.op("sub", self._sym(b), Sym(self, na))
            if op == "mul" and na is not None and consts[1]:
                return self.op("mul", Sym(self, na), -float(b))
            if op == "mul" and nb is not None and consts[0]:
                return self.op("mul", Sym(self, nb), -float(a))
        return None


def tan(x: Any) -> Any:
    """The tangent of a traced node (a new node) or of numbers (numpy's)."""
    return x.tape.op("tan", x) if isinstance(x, Sym) else np.tan(x)


def compile_kernel(
    tape: Tape, outputs: list[tuple[str, int, Any]]
) -> tuple[Callable[..., None], int]:
    """The traced program compiled, and the number of scratch buffers it needs.

    `outputs` are (target "p" or "beta", row, value): a node, a constant or None (zero).

    The function is `kernel(qt, qdt, p, beta, bufs)`: rows of `qt`/`qdt` are inputs, rows of
    `p`/`beta` outputs, `bufs` scratch arrays of the chunk's length.
    """
    nodes = tape.nodes
    wanted: dict[int, list[tuple[str, int]]] = {}
    const_out: list[tuple[str, int, float]] = []
    for target, row, value in outputs:
        if isinstance(value, Sym):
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
    used = {(f"{base}{index}", base, index) for line in body
            for base, index in re.findall(r"\b(qd?|p|beta)(\d+)\b", line)}
    lines = ["def kernel(qt, qdt, p, beta, bufs):"]
    for name, base, index in sorted(used):
        array = {"q": "qt", "qd": "qdt"}.get(base, base)
        lines.append(f"    {name} = {array}[{index}]")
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
    exec(compile("\n".join(lines), "<mboreplay.codegen kernel>", "exec"), namespace)
    return namespace["kernel"], n_bufs


# ------------------------------------------------------------------ zero-aware component algebra
# A component of a 3-vector: a per-sample value (array or traced node), a constant, or None
# for an exact zero. Zeros of the geometry are dropped before any per-sample work is done.
Comp = Any
Vec = tuple[Comp, Comp, Comp]
Mat = tuple[Vec, Vec, Vec]  # rows
ZERO: Vec = (None, None, None)


def add(a: Comp, b: Comp) -> Comp:
    """The sum a + b, None being an exact zero."""
    if a is None:
        return b
    if b is None:
        return a
    return a + b


def sub(a: Comp, b: Comp) -> Comp:
    """The difference a − b, None being an exact zero."""
    if b is None:
        return a
    if a is None:
        return -b
    return a - b


def mul(a: Comp, b: Comp) -> Comp:
    """The product a · b, None being an exact zero."""
    if a is None or b is None:
        return None
    return a * b


def vadd(x: Vec, y: Vec) -> Vec:
    """The vector sum x + y."""
    return (add(x[0], y[0]), add(x[1], y[1]), add(x[2], y[2]))


def vscale(x: Vec, k: Comp) -> Vec:
    """The vector x scaled by k."""
    return (mul(x[0], k), mul(x[1], k), mul(x[2], k))


def cross(x: Vec, y: Vec) -> Vec:
    """The cross product x × y."""
    return (
        sub(mul(x[1], y[2]), mul(x[2], y[1])),
        sub(mul(x[2], y[0]), mul(x[0], y[2])),
        sub(mul(x[0], y[1]), mul(x[1], y[0])),
    )


def dot(x: Vec, y: Vec) -> Comp:
    """The dot product x · y."""
    return add(add(mul(x[0], y[0]), mul(x[1], y[1])), mul(x[2], y[2]))


def matvec(m: Mat, x: Vec) -> Vec:
    """The product m · x (m by rows)."""
    return (dot(m[0], x), dot(m[1], x), dot(m[2], x))


def transpose(m: Mat) -> Mat:
    """The transpose mᵀ."""
    return ((m[0][0], m[1][0], m[2][0]), (m[0][1], m[1][1], m[2][1]),
            (m[0][2], m[1][2], m[2][2]))


def const_vec(v: np.ndarray) -> Vec:
    """A constant 3-vector, exact zeros as None."""
    a, b, c = (None if float(x) == 0.0 else float(x) for x in v)
    return (a, b, c)


def const_mat(m: np.ndarray) -> Mat:
    """A constant 3 × 3 matrix, exact zeros as None."""
    return (const_vec(m[0]), const_vec(m[1]), const_vec(m[2]))

"""The convex programs of the identification (Lee, Wensing & Park 2020), and their checks.

All four methods minimise the same data term, the mean squared whitened torque residual
f(θ) = (|R·θ − z|² + rest) / rows, where R, z, rest come from the QR-reduced regressor whose
rows were divided by each joint's noise level (so f ≈ 1 at the noise floor):

- `ols`: f alone, no constraints (weighted least squares). Where the data leave a direction
  of θ undetermined, the solution is the one closest to the prior (minimum norm in the
  whitened coordinates below), so that non-identifiable parameters keep their URDF values.
- `lmi`: f subject to every body's pseudo-inertia J ⪰ 0 and friction, armature ≥ 0 (torque
  offsets, when modelled, are free). Where the data leave directions free, its optimal set
  is unbounded (a body's mass can grow without limit along a joint axis) and an
  interior-point solver stalls; so lmi is solved with the euclidean program's proximal term
  at the vanishing weight γ = LMI_EPSILON: the unique LMI solution nearest the prior, its
  data term within LMI_EPSILON·Σ ½|Q − I|² of the LMI optimum. (A vanishing log-det term
  was used before; at a target outside the physical set its optimum sits a barrier's width,
  ~1e-9, inside the boundary J ⪰ 0, below the solver's feasibility tolerance, so Clarabel
  returned eigenvalues of −3e-9 or stalled at optimal_inaccurate: a conditioning defect the
  quadratic term does not have.)
- `euclidean`: lmi + γ·Σ ½|Q − I|²_F, the squared distance to the prior in whitened
  coordinates (the local metric of the log-det divergence at the prior; a plain |φ − φ₀|²
  would weigh kg against kg·m² arbitrarily).
- `geometric`: lmi + γ·Σ D(J‖J₀), D(J‖J₀) = tr(J₀⁻¹J) − log det J + log det J₀ − 4, the
  log-det (Bregman) divergence to the prior J₀ (the URDF).

Each body's J is written as J = L·Q·L with L = J₀^½, so the prior is Q = I and the divergence
is tr Q − log det Q − 4: this whitening is what lets Clarabel solve the log-det programs
reliably. Friction and armature variables are scaled so that their columns have unit norm.
Every solution is verified: the solver must say "optimal" (never "optimal_inaccurate"
silently), and the objective and constraints are recomputed in numpy.
"""

from __future__ import annotations

import time
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import cvxpy as cp
import numpy as np
from scipy.linalg import block_diag

from identification.errors import SolverError
from identification.inertia import pseudo_inertia, pseudo_inertia_map
from identification.options import SOLVERS
from identification.regressor import RANK_TOL, Layout

#: Feasibility tolerance on the whitened Q (unit scale at the prior: 1e-5 of the prior's
#: own moments) and on scaled friction; Clarabel meets its constraints to ~1e-8 of its
#: equilibrated problem, which is up to ~1e-6 here.
FEAS_TOL = 1e-5
#: Relative agreement required between the solver's objective and numpy's recomputation.
OBJECTIVE_RTOL = 1e-6
#: γ search range and bisection steps (in log10 γ) of the discrepancy rule; the range starts
#: at LMI_EPSILON, below which the programs are the lmi one.
GAMMA_RANGE = (1e-6, 1e2)
GAMMA_RULE = (
    "largest γ in [1e-6, 1e2] whose whitened χ² exceeds the lmi optimum's by at most the "
    "number of base parameters (discrepancy rule; decades down from 1e2, then 3 bisections "
    "in log10 γ)"
)

#: Clarabel's tolerances. The data term is O(1) (≈ 1 at the noise floor), and what the
#: results depend on is resolved far more coarsely: the γ rule's slack is rank/rows ≥ 1e-4,
#: and the objective check is OBJECTIVE_RTOL. Clarabel's defaults (1e-8) stall on the flat
#: optimal faces of rank-deficient lmi programs and report "optimal_inaccurate" there.
CLARABEL_SETTINGS: dict[str, object] = {
    "tol_gap_abs": 1e-7,
    "tol_gap_rel": 1e-7,
    "tol_feas": 1e-8,
    "max_iter": 500,
}
#: What Clarabel is asked, in order, until it says "optimal"; the name of the one that did
#: goes into the result (`solver.settings`). First the tolerances above with Clarabel's
#: chordal decomposition (its default): on the QR-reduced Spirit programs it ends closest to
#: the optimum (a 4 s bench excitation: the reduced and the full residual's geometric
#: solutions agree to 2e-8 in the data term, against 4e-6 without it). Then without the
#: decomposition: the PSD cones here are small (each body's 4×4 Q; cvxpy's log_det adds an
#: 8×8 one), and on a one-body geometric program at γ = 1e-6 whose target violates the
#: triangle inequality (cvxpy 1.9.4, Clarabel 0.11.1) the decomposed central path stalls
#: ("AlmostSolved" after 12 iterations) where the undecomposed one is "Solved" in 12. Last,
#: more iterations with a smaller static regularisation.
CLARABEL_ATTEMPTS: tuple[tuple[str, dict[str, object]], ...] = (
    ("scaled", {**CLARABEL_SETTINGS}),
    ("scaled, no chordal decomposition",
     {**CLARABEL_SETTINGS, "chordal_decomposition_enable": False}),
    (
        "scaled, tight, no chordal decomposition",
        {
            **CLARABEL_SETTINGS,
            "chordal_decomposition_enable": False,
            "max_iter": 2000,
            "static_regularization_constant": 1e-7,
        },
    ),
)
#: The weight of lmi's proximal term (see the module doc): it moves the data term by
#: LMI_EPSILON·Σ ½|Q − I|² at most, orders below the γ rule's slack (rank/rows ≥ 1e-4),
#: and picks the one LMI optimum nearest the prior.
LMI_EPSILON = 1e-6
SCS_SETTINGS: dict[str, object] = {"eps_abs": 1e-9, "eps_rel": 1e-9, "max_iters": 200_000}
GAMMA_STEPS = 3  # bisection steps within the decade found: 1/8 decade resolution

_BASIS = []  # orthonormal basis of symmetric 4×4 matrices (Frobenius), as column-major vecs
for _i in range(4):
    for _j in range(_i, 4):
        _E = np.zeros((4, 4))
        _E[_i, _j] = _E[_j, _i] = 1.0 if _i == _j else 1.0 / np.sqrt(2.0)
        _BASIS.append(_E.reshape(-1, order="F"))
SYM_BASIS = np.column_stack(_BASIS)  # 16 × 10
_P = pseudo_inertia_map()


@dataclass(frozen=True)
class LeastSquares:
    """The whitened, reduced data: f(θ) = (|R·θ − z|² + rest) / rows."""

    R: np.ndarray
    z: np.ndarray
    rest: float
    rows: int

    def data_term(self, theta: np.ndarray) -> float:
        """f(θ), dimensionless (≈ 1 at the noise floor)."""
        r = self.R @ theta - self.z
        return float((r @ r + self.rest) / self.rows)


@dataclass(frozen=True)
class SolverInfo:
    """Which solver and settings gave the result, what it said, and all solves' wall time (s).

    `attempts` lists every (solver, settings, status) tried for the accepted solve, in order:
    a fallback is never silent.
    """

    name: str
    status: str
    seconds: float
    solves: int = 1
    settings: str = "default"
    attempts: tuple[tuple[str, str, str], ...] = ()

    def to_dict(self) -> dict[str, object]:
        """For JSON."""
        return {
            "name": self.name,
            "status": self.status,
            "settings": self.settings,
            "seconds": round(self.seconds, 4),
            "solves": self.solves,
            "attempts": [
                {"solver": name, "settings": settings, "status": status}
                for name, settings, status in self.attempts
            ],
        }


@dataclass
class Solution:
    """One method's θ, and how it was obtained."""

    method: str
    theta: np.ndarray
    gamma: float | None
    data_term: float
    regulariser: float
    solver: SolverInfo
    warnings: list[str] = field(default_factory=list)
    gamma_trace: list[tuple[float, float]] = field(default_factory=list)


def _sqrtm_psd(J: np.ndarray) -> np.ndarray:
    w, V = np.linalg.eigh(0.5 * (J + J.T))
    if w[0] <= 0:
        raise SolverError("a prior pseudo-inertia is not positive definite (repair it first)")
    return (V * np.sqrt(w)) @ V.T


class Whitening:
    """θ ↔ x: per body J = L·Q·L (L = J₀^½), friction and armature θ_k = s_k·x_k."""

    def __init__(self, layout: Layout, prior: np.ndarray, R: np.ndarray, rows: int) -> None:
        """Build from the layout, the prior θ₀ (strictly consistent bodies) and the data R."""
        self.layout = layout
        self.prior = np.asarray(prior, dtype=float)
        self.L = [
            _sqrtm_psd(pseudo_inertia(self.prior[layout.body_slice(b)])) for b in layout.bodies
        ]
        self.G = [_P @ np.kron(L, L) for L in self.L]  # φ = G·vec(Q), 10 × 16
        n_i = layout.n_inertial
        norms = np.linalg.norm(R[:, n_i:], axis=0)
        self.scale = np.where(norms > 0, np.sqrt(rows) / np.where(norms > 0, norms, 1.0), 1.0)
        # the full linear map θ = T·x, inertial part in the 10-dim symmetric basis
        p = layout.size
        T = np.zeros((p, p))
        for i, b in enumerate(layout.bodies):
            sl = layout.body_slice(b)
            T[sl, sl] = self.G[i] @ SYM_BASIS
        T[n_i:, n_i:] = np.diag(self.scale)
        self.T = T
        x0 = np.zeros(p)
        eye = np.eye(4).reshape(-1, order="F")
        for i in range(len(layout.bodies)):
            x0[10 * i : 10 * i + 10] = SYM_BASIS.T @ eye
        x0[n_i:] = self.prior[n_i:] / self.scale
        self.x0 = x0

    def theta(self, Qs: Sequence[np.ndarray], xf: np.ndarray) -> np.ndarray:
        """θ from whitened body matrices and scaled friction/armature."""
        parts = [
            G @ (0.5 * (Q + Q.T)).reshape(-1, order="F") for G, Q in zip(self.G, Qs, strict=True)
        ]
        return np.concatenate([*parts, self.scale * np.asarray(xf, dtype=float)])


def _regulariser(method: str, Qs: Sequence[np.ndarray]) -> float:
    """The regulariser of a method at whitened Qs (lmi: its vanishing proximal term)."""
    if method == "geometric":
        total = 0.0
        for Q in Qs:
            w = np.linalg.eigvalsh(0.5 * (Q + Q.T))
            total += float(w.sum() - np.sum(np.log(w)) - 4.0) if w[0] > 0 else np.inf
        return total
    return float(sum(0.5 * np.sum((Q - np.eye(4)) ** 2) for Q in Qs))


def solve_ols(ls: LeastSquares, wh: Whitening) -> Solution:
    """Weighted least squares; minimum-norm step from the prior in whitened coordinates."""
    t0 = time.perf_counter()
    RT = ls.R @ wh.T
    dx, *_ = np.linalg.lstsq(RT, ls.z - RT @ wh.x0, rcond=RANK_TOL)
    theta = wh.T @ (wh.x0 + dx)
    seconds = time.perf_counter() - t0
    return Solution(
        "ols", theta, None, ls.data_term(theta), 0.0, SolverInfo("numpy.lstsq", "optimal", seconds)
    )


class ConvexProgram:
    """A compiled lmi, euclidean or geometric program with γ as a parameter.

    Every body has J ⪰ 0 (Q ⪰ 0); armature, Coulomb and viscous friction are ≥ 0 (offsets
    are free). `ellipsoids` maps a body to Q_e (4×4) with tr(Q_e·J) ≥ 0 its bounding
    constraint.
    """

    def __init__(
        self,
        method: str,
        ls: LeastSquares,
        wh: Whitening,
        *,
        ellipsoids: Mapping[str, np.ndarray] | None = None,
        solver: str = "CLARABEL",
        allow_inaccurate: bool = False,
    ) -> None:
        """Build the cvxpy problem once; `solve(γ)` re-solves it."""
        if method not in ("lmi", "euclidean", "geometric"):
            raise ValueError(method)
        if solver not in SOLVERS:
            raise SolverError(f"solver {solver!r}; known: {', '.join(SOLVERS)}")
        self.method, self.ls, self.wh = method, ls, wh
        self.solver, self.allow_inaccurate = solver, allow_inaccurate
        layout = wh.layout
        nb, n_i = len(layout.bodies), layout.n_inertial
        self.Qs = [cp.Variable((4, 4), PSD=True, name=f"Q_{b}") for b in layout.bodies]
        nf = layout.size - n_i
        self.xf = cp.Variable(nf, name="friction_armature") if nf else None
        # data term in the whitened variables: R·θ = A_Q·vec(Q…) + A_f·x_f
        A_Q = ls.R[:, :n_i] @ block_diag(*wh.G) if nb else np.zeros((len(ls.z), 0))
        vecQ = cp.hstack([cp.vec(Q, order="F") for Q in self.Qs])
        resid = A_Q @ vecQ - ls.z
        if self.xf is not None:
            resid = resid + (ls.R[:, n_i:] * wh.scale) @ self.xf
        data = (cp.sum_squares(resid) + ls.rest) / ls.rows
        self.gamma = cp.Parameter(nonneg=True, value=1.0, name="gamma")
        cons: list[cp.Constraint] = []
        nonneg = layout.nonnegative[n_i:]
        if self.xf is not None and nonneg.any():
            cons.append(self.xf[np.flatnonzero(nonneg)] >= 0)
        self.nonneg = nonneg
        for b, Qe in (ellipsoids or {}).items():
            i = layout.bodies.index(b)
            L = wh.L[i]
            cons.append(cp.sum(cp.multiply(L @ Qe @ L, self.Qs[i])) >= 0)
        if method in ("euclidean", "lmi"):  # lmi at the vanishing weight LMI_EPSILON
            reg = sum(0.5 * cp.sum_squares(Q - np.eye(4)) for Q in self.Qs)
        else:  # geometric
            reg = sum(cp.trace(Q) - cp.log_det(Q) - 4.0 for Q in self.Qs)
        objective = data + (self.gamma if method != "lmi" else LMI_EPSILON) * reg
        self.problem = cp.Problem(cp.Minimize(objective), cons)
        self.ellipsoids = {
            b: wh.L[layout.bodies.index(b)] @ Qe @ wh.L[layout.bodies.index(b)]
            for b, Qe in (ellipsoids or {}).items()
        }
        self.seconds = 0.0
        self.solves = 0

    def _attempt(self, solver: str, settings: dict[str, object]) -> str:
        """One solve; its status (a solver error is a status too)."""
        t0 = time.perf_counter()
        try:
            with warnings.catch_warnings():  # the status is checked below, not warned
                warnings.simplefilter("ignore", UserWarning)
                self.problem.solve(solver=solver, **settings)
            return str(self.problem.status)
        except cp.error.SolverError as err:
            return f"solver error: {err}"
        finally:
            self.seconds += time.perf_counter() - t0
            self.solves += 1

    def _run(self) -> tuple[str, str, str, list[tuple[str, str, str]]]:
        """Solve until a solver says "optimal": (solver, settings, status, attempts).

        With CLARABEL: the CLARABEL_ATTEMPTS in order, then, if none is optimal and SCS is
        installed, SCS, whose "optimal" is taken only when its objective is no worse than
        Clarabel's best inaccurate one (SCS has returned "optimal" with wrong answers; here
        Clarabel's near-solution is the check). With SCS: SCS alone. Without an optimal one,
        the best inaccurate Clarabel solution is restored, for `allow_inaccurate`.
        """
        tried: list[tuple[str, str, str]] = []
        if self.solver == "SCS":
            status = self._attempt("SCS", SCS_SETTINGS)
            tried.append(("SCS", "default", status))
            return "SCS", "default", status, tried
        best: tuple[float, str, dict[str, object]] | None = None
        for name, settings in CLARABEL_ATTEMPTS:
            status = self._attempt("CLARABEL", settings)
            tried.append(("CLARABEL", name, status))
            if status == cp.OPTIMAL:
                return "CLARABEL", name, status, tried
            value = self.problem.value
            inaccurate = status == cp.OPTIMAL_INACCURATE and value is not None
            if inaccurate and np.isfinite(value) and (best is None or float(value) < best[0]):
                best = (float(value), name, settings)
        if best is not None and "SCS" in cp.installed_solvers():
            status = self._attempt("SCS", SCS_SETTINGS)
            tried.append(("SCS", "default", status))
            value = self.problem.value
            if (
                status == cp.OPTIMAL
                and value is not None
                and float(value) <= best[0] + OBJECTIVE_RTOL * max(1.0, abs(best[0]))
            ):
                return "SCS", "default (checked against Clarabel)", status, tried
            if status == cp.OPTIMAL:
                tried[-1] = ("SCS", "default", "rejected: worse than Clarabel's inaccurate")
        if best is not None:  # restore the best inaccurate one, for allow_inaccurate
            status = self._attempt("CLARABEL", best[2])
            tried.append(("CLARABEL", best[1], status))
            return "CLARABEL", best[1], status, tried
        return "CLARABEL", tried[-1][1], tried[-1][2], tried

    def solve(self, gamma: float = 0.0) -> Solution:
        """Solve at this γ and verify; raise SolverError unless the result can be trusted."""
        self.gamma.value = float(gamma)
        used, settings, status, tried = self._run()
        notes = []
        weight = f"γ = {gamma:.3g}" if self.method != "lmi" else f"ε = {LMI_EPSILON:g}"
        label = f"{self.method} ({weight}, {used})"
        if used != self.solver:
            notes.append(
                f"{label}: {self.solver} did not solve it accurately "
                f"({'; '.join(f'{n}: {st}' for sv, n, st in tried if sv == self.solver)}); "
                f"{used} did, {settings}"
            )
        if status == cp.OPTIMAL_INACCURATE and self.allow_inaccurate:
            notes.append(f"{label}: the solver reports optimal_inaccurate; accepted on request")
        elif status != cp.OPTIMAL:
            hint = " (allow_inaccurate / --allow-inaccurate accepts it, with a warning)"
            raise SolverError(
                f"{label}: the solver reports {status!r}; no result accepted"
                + (hint if status == cp.OPTIMAL_INACCURATE else "")
            )
        Qs = []
        for Q in self.Qs:
            if Q.value is None:
                raise SolverError(f"{label}: the solver returned no values")
            Qs.append(0.5 * (Q.value + Q.value.T))
        xf = np.array(self.xf.value) if self.xf is not None else np.zeros(0)
        Qs, xf = self._project(label, Qs, xf)
        theta = self.wh.theta(Qs, xf)
        data = self.ls.data_term(theta)
        reg = _regulariser(self.method, Qs)
        g = float(gamma) if self.method != "lmi" else LMI_EPSILON
        obj = data + g * reg
        self._verify(label, Qs, xf, obj)
        info = SolverInfo(used, status, self.seconds, self.solves, settings, tuple(tried))
        return Solution(
            self.method,
            theta,
            None if self.method == "lmi" else float(gamma),
            data,
            reg,
            info,
            notes,
        )

    def _project(
        self, label: str, Qs: list[np.ndarray], xf: np.ndarray
    ) -> tuple[list[np.ndarray], np.ndarray]:
        """Reject a solution outside the constraints by more than FEAS_TOL, else project it.

        Eigenvalues and friction within the tolerance are clipped at 0, so that what is
        reported is exactly physical.
        """
        worst = min(float(np.linalg.eigvalsh(Q)[0]) for Q in Qs)
        if worst < -FEAS_TOL or (self.method == "geometric" and worst <= 0):
            raise SolverError(f"{label}: a pseudo-inertia eigenvalue is {worst:.3g}; rejected")
        if xf.size and self.nonneg.any() and float(xf[self.nonneg].min()) < -FEAS_TOL:
            raise SolverError(
                f"{label}: friction or armature is {xf[self.nonneg].min():.3g}; rejected"
            )
        out = []
        for Q in Qs:
            w, V = np.linalg.eigh(Q)
            out.append((V * np.maximum(w, 0.0)) @ V.T if w[0] < 0 else Q)
        xf = xf.copy()
        xf[self.nonneg] = np.maximum(xf[self.nonneg], 0.0)
        return out, xf

    def _verify(self, label: str, Qs: list[np.ndarray], xf: np.ndarray, obj: float) -> None:
        value = float(self.problem.value)
        if not np.isfinite(obj) or abs(obj - value) > OBJECTIVE_RTOL * max(1.0, abs(value)):
            raise SolverError(
                f"{label}: objective {value:.9g} from the solver, {obj:.9g} recomputed; rejected"
            )
        for b, M in self.ellipsoids.items():
            i = self.wh.layout.bodies.index(b)
            if float(np.trace(M @ Qs[i])) < -FEAS_TOL:
                raise SolverError(f"{label}: body {b} leaves its bounding ellipsoid; rejected")
        # optimality sanity check: no worse than the prior itself, when the prior is feasible
        eye = [np.eye(4)] * len(Qs)
        x0f = self.wh.x0[self.wh.layout.n_inertial :].copy()
        x0f[self.nonneg] = np.maximum(x0f[self.nonneg], 0.0)
        prior_obj = self.ls.data_term(self.wh.theta(eye, x0f))
        prior_ok = all(float(np.trace(M)) >= 0 for M in self.ellipsoids.values())
        if prior_ok and obj > prior_obj + OBJECTIVE_RTOL * max(1.0, obj):
            raise SolverError(
                f"{label}: objective {obj:.6g} is worse than the prior's {prior_obj:.6g}; rejected"
            )


def select_gamma(
    program: ConvexProgram, reference: float, slack: float
) -> tuple[Solution, list[tuple[float, float]]]:
    """The largest γ whose data term stays within `slack` of `reference` (the lmi optimum).

    The discrepancy rule: rows·(f(θ_γ) − f_lmi) is the χ² increase the prior costs; it is
    allowed up to `slack`·rows = the number of base parameters, the size of the data's own
    confidence region. So the prior decides what the data cannot, and moves the fit no
    further than the noise already does. f(θ_γ) grows with γ: decades are tried downwards
    from the top of GAMMA_RANGE until one passes, then the step is bisected in log10 γ.
    A solve the solver cannot finish accurately is never used. If no γ passes, the smallest
    accurately solved one is taken, with a warning; if none solves, SolverError.
    """
    lo_end, hi_end = np.log10(GAMMA_RANGE[0]), np.log10(GAMMA_RANGE[1])
    target = reference + slack
    trace: list[tuple[float, float]] = []
    errors: list[str] = []

    def at(log_g: float) -> Solution | None:
        try:
            sol = program.solve(10.0**log_g)
        except SolverError as err:
            errors.append(str(err))
            trace.append((10.0**log_g, float("nan")))
            return None
        trace.append((10.0**log_g, sol.data_term))
        return sol

    best: Solution | None = None
    smallest: Solution | None = None
    good = bad = None
    for log_g in np.arange(hi_end, lo_end - 0.5, -1.0):
        sol = at(float(log_g))
        if sol is None:
            continue
        smallest = sol
        if sol.data_term <= target:
            best, good, bad = sol, float(log_g), float(log_g) + 1.0
            break
    if best is None or good is None or bad is None:
        if smallest is None:
            detail = f"; last solver message: {errors[-1]}" if errors else ""
            raise SolverError(
                f"{program.method}: no γ in [{GAMMA_RANGE[0]:.0e}, "
                f"{GAMMA_RANGE[1]:.0e}] solves accurately{detail}"
            )
        excess = (smallest.data_term - reference) / slack
        smallest.warnings.append(
            f"{program.method}: no γ keeps the fit within the rule (χ² increase ≤ rank); the "
            f"smallest accurately solved γ = {smallest.gamma:.1e} is used, its χ² increase is "
            f"{excess:.2f}× the bound"
        )
        best = smallest
    elif good < hi_end:
        for _ in range(GAMMA_STEPS):
            mid = 0.5 * (good + bad)
            sol = at(mid)
            if sol is not None and sol.data_term <= target:
                good, best = mid, sol
            else:
                bad = mid
    best.solver = SolverInfo(
        best.solver.name,
        best.solver.status,
        program.seconds,
        program.solves,
        best.solver.settings,
        best.solver.attempts,
    )
    best.gamma_trace = trace
    return best, trace

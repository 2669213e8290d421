"""The identification pipeline: logs and a model in, parameters, fits and checks out.

`identify(logs, robot, options)` filters each log, selects its informative samples, builds the
per-joint regressor, estimates each joint's noise level, whitens and QR-reduces the data,
solves the requested programs (see `identification.programs`) and validates them. It does
no IO beyond reading what it is given; the CLI prints and writes its result.

Sample selection: per log segment, the filter's edge effects are trimmed and the filtered
signals decimated (`FilterSpec`); a leg's rows are dropped while its foot is in contact, and
for `contact_margin_s` around each touchdown and lift-off (the fixed-base model holds in the
air only), using the log's measured contact, else its planned contact; rows of a joint moving
slower than `v_min` are dropped (the Coulomb model is poor at standstill).

Noise levels: an unweighted least-squares fit gives each joint's residual RMS, σ_j; rows are
divided by σ_j, so the data term of every method is a χ² per row, ≈ 1 at the noise floor.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from identification.blas import single_threaded_blas
from identification.consistency import BodyCheck, check_body, nearest_consistent
from identification.errors import IdentificationError, SolverError
from identification.filtering import filter_log
from identification.inertia import urdf_inertial
from identification.options import IdentifyOptions
from identification.programs import (
    GAMMA_RANGE,
    GAMMA_RULE,
    ConvexProgram,
    LeastSquares,
    Solution,
    Whitening,
    select_gamma,
    solve_ols,
)
from identification.regressor import (
    Identifiability,
    Layout,
    Regression,
    build_regression,
    identifiability,
    make_layout,
    offsets,
    split_theta,
    stack_reduced,
    theta_from_parameters,
)
from identification.urdf_out import moving_links
from identification.validation import TorqueErrors, torque_errors
from mboreplay import __version__
from mboreplay.errors import ConfigError, ModelMismatchError
from mboreplay.log import JointLog
from mboreplay.params import PARAM_NAMES, JointParams, Params
from mboreplay.phases import STREAM_OF, phases_from_stream
from mboreplay.robot import RobotModel


@dataclass
class MethodResult:
    """One method's parameters and how well they do."""

    solution: Solution
    train: TorqueErrors
    test: TorqueErrors | None
    checks: dict[str, BodyCheck]

    @property
    def consistent(self) -> bool:
        """Whether every body is physically consistent."""
        return all(c.consistent for c in self.checks.values())

    @property
    def inconsistent_bodies(self) -> list[str]:
        """The bodies (by joint) that are not."""
        return [b for b, c in self.checks.items() if not c.consistent]


@dataclass
class Identification:
    """The result of `identify`: data figures, and per method θ, fits and checks."""

    robot: RobotModel
    layout: Layout
    options: IdentifyOptions
    prior: np.ndarray
    train: Regression
    test: Regression | None
    noise_nm: dict[str, float]
    least_squares: LeastSquares
    whitening: Whitening
    info: Identifiability
    results: dict[str, MethodResult]
    failures: dict[str, str]
    logs: list[str]
    test_logs: list[str]
    contact_source: str | None
    warnings: list[str]
    seconds: float

    @property
    def method(self) -> str:
        """The reported method: the one asked for, or geometric with "all"."""
        return "geometric" if self.options.method == "all" else self.options.method

    @property
    def best(self) -> MethodResult:
        """The reported method's result."""
        return self.results[self.method]

    def evaluate(self, params: Params) -> tuple[TorqueErrors, TorqueErrors | None]:
        """Train and test errors of any parameter set on this identification's rows.

        With the true parameters, that is the noise floor.
        """
        theta = self.theta_of(params)
        test = torque_errors(self.test, theta) if self.test is not None else None
        return torque_errors(self.train, theta), test

    def theta_of(self, params: Params) -> np.ndarray:
        """θ of a parameter set in this layout (bodies missing from it keep the prior)."""
        bodies = {
            b: params.bodies.get(b, self.prior[self.layout.body_slice(b)])
            for b in self.layout.bodies
        }
        fr = {j: (p.c, p.d) for j, p in params.joints.items()}
        arm = {j: p.armature for j, p in params.joints.items() if p.armature is not None}
        off = {j: p.offset for j, p in params.joints.items()}
        return theta_from_parameters(self.layout, bodies, fr, arm, off)

    def params(self, method: str | None = None) -> Params:
        """The identified parameters of `method` (default: the reported one).

        The provenance records the logs, method, γ, filter, options and tool version.
        """
        method = method or self.method
        res = self.results[method]
        bodies, friction, armature = split_theta(self.layout, res.solution.theta)
        off = offsets(self.layout, res.solution.theta)
        fixed = self.robot.armature
        joints = {
            j: JointParams(
                *(friction.get(j, (0.0, 0.0))),
                armature.get(j, fixed.get(j) if not self.layout.armature else None),
                off.get(j, 0.0),
            )
            for j in self.layout.joints
        }
        provenance = {
            "tool": f"mboreplay {__version__}",
            "created_unix_s": round(time.time(), 3),
            "model": self.robot.name,
            "urdf": str(self.robot.path),
            "logs": list(self.logs),
            "validation_logs": list(self.test_logs),
            "method": method,
            "gamma": res.solution.gamma,
            "gamma_rule": GAMMA_RULE if self.options.gamma is None else "given",
            "filter": self.options.filter.to_dict(),
            "options": self.options.to_dict(),
            "solver": res.solution.solver.to_dict(),
            "rank": self.info.rank,
            "parameters": self.layout.size,
            "consistent": res.consistent,
        }
        return Params(bodies, joints, moving_links(self.robot), provenance)

    def method_dict(self, method: str) -> dict[str, Any]:
        """The JSON record of one method."""
        res = self.results[method]
        bodies, friction, armature = split_theta(self.layout, res.solution.theta)
        if not self.layout.armature:  # not identified: the model's values were used
            armature = {j: self.robot.armature[j] for j in self.layout.joints}
        links = moving_links(self.robot)
        out_bodies = {}
        for b, phi in bodies.items():
            m, c, i_com = urdf_inertial(phi)
            out_bodies[b] = {
                "link": links.get(b, ""),
                "mass": m,
                "com": c.tolist(),
                "inertia": i_com.tolist(),
            }
        return {
            "train": res.train.to_dict(),
            "test": res.test.to_dict() if res.test is not None else None,
            "consistent": res.consistent,
            "inconsistent_bodies": res.inconsistent_bodies,
            "min_eig": {b: c.min_eig for b, c in res.checks.items()},
            "friction": {j: {"c": c, "d": d} for j, (c, d) in friction.items()},
            **(
                {"offset_nm": offsets(self.layout, res.solution.theta)}
                if self.layout.offset
                else {}
            ),
            "armature": armature,
            "bodies": out_bodies,
            "gamma": res.solution.gamma,
            "data_term": res.solution.data_term,
            "solver": res.solution.solver.to_dict(),
            "warnings": list(res.solution.warnings),
        }

    def to_dict(self) -> dict[str, Any]:
        """The stable JSON record (keys as the CLI documents them)."""
        top = self.method_dict(self.method)
        ident = self.info.identifiable
        identifiable = {
            b: [n for k, n in enumerate(PARAM_NAMES) if ident[self.layout.body_slice(b)][k]]
            for b in self.layout.bodies
        }
        methods: dict[str, Any] = {m: self.method_dict(m) for m in self.results}
        methods.update({m: {"error": msg} for m, msg in self.failures.items()})
        return {
            "method": self.method,
            "model": self.robot.name,
            "logs": list(self.logs),
            "validation_logs": list(self.test_logs),
            "samples": {
                "train": self.train.samples,
                "test": self.test.samples if self.test is not None else 0,
                "rows_train": self.train.rows,
                "rows_test": self.test.rows if self.test is not None else 0,
            },
            "parameters": self.layout.size,
            "rank": self.info.rank,
            "cond": self.info.cond,
            "identifiable": identifiable,
            "noise_nm": self.noise_nm,
            **{
                k: top[k]
                for k in (
                    "train",
                    "test",
                    "consistent",
                    "inconsistent_bodies",
                    "min_eig",
                    "friction",
                    "armature",
                    "bodies",
                    "gamma",
                    "solver",
                    "offset_nm",
                )
                if k in top
            },
            "gamma_rule": GAMMA_RULE if self.options.gamma is None else "given",
            "filter": self.options.filter.to_dict(),
            "contact_source": self.contact_source,
            "methods": methods,
            "seconds": round(self.seconds, 3),
            "warnings": list(self.warnings)
            + [w for m in self.results.values() for w in m.solution.warnings],
        }


# ------------------------------------------------------------------------------ the data
def _contact(
    log: JointLog, robot: RobotModel, t: np.ndarray, margin: float
) -> tuple[np.ndarray, str | None]:
    """(N × joints) True where a leg is in contact, or within `margin` s of a change.

    From the log's measured contact, else its planned contact (`mboreplay.phases`: each value
    held until the next sample); before a stream's first sample the contact is unknown, so
    those rows count as in contact (excluded) too. Also returns the stream used.
    """
    out = np.zeros((len(t), len(robot.joint_names)), dtype=bool)
    if not robot.is_legged:
        return out, None
    for source in ("measured", "plan"):
        name = STREAM_OF[source]
        s = log.stream(name)
        if s is None or not len(s) or "contact" not in s.fields:
            continue
        phases = phases_from_stream(log, source, [leg for leg in robot.legs if leg in s.columns])
        for leg, lp in phases.legs.items():
            held = lp.stance_at(t) | (t < lp.t[0])
            changes = np.concatenate([lp.lift_off_s, lp.touchdown_s])
            if changes.size and margin > 0:
                held |= np.abs(t[:, None] - changes[None, :]).min(axis=1) <= margin
            for j in robot.legs[leg]:
                out[:, robot.joint_names.index(j)] = held
        return out, name
    return out, None


def _regression(
    log: JointLog,
    robot: RobotModel,
    layout: Layout,
    opts: IdentifyOptions,
    windows: Sequence[tuple[float, float]] = ((-np.inf, np.inf),),
) -> tuple[list[Regression], str | None, list[str]]:
    """Filter one log as a whole, and build the rows of each time window [t0, t1) of it."""
    label = str(log.meta.path or "log")
    missing = set(robot.joint_names) - set(log.joints)
    if missing:
        raise ModelMismatchError(
            f"{label}: lacks joints {sorted(missing)} of model {robot.name!r}; it has "
            f"{list(log.joints)}"
        )
    cols = [log.joint_index(j) for j in robot.joint_names]
    unwrap = [i for i, j in enumerate(robot.joint_names) if j in robot.continuous_joints]
    try:
        f = filter_log(
            log.t, log.q[:, cols], log.qd[:, cols], log.tau[:, cols], opts.filter, unwrap=unwrap
        )
    except (IdentificationError, ConfigError) as err:  # name the log in the one error line
        raise type(err)(f"{label}: {err}") from None
    margin = opts.contact_margin_s
    if margin is None:
        margin = 1.0 / opts.filter.cutoff_hz
    contact, source = _contact(log, robot, f.t, margin)
    valid = ~contact
    if layout.friction and opts.v_min > 0:
        valid &= np.abs(f.qd) >= opts.v_min
    coul = f.coulomb if opts.coulomb == "filtered" else np.sign(f.qd)
    regs = []
    for t0, t1 in windows:
        inside = ((f.t >= t0) & (f.t < t1))[:, None]
        regs.append(
            build_regression(
                robot, layout, f.q, f.qd, f.qdd, f.tau, f.t, valid & inside, coulomb=coul
            )
        )
    return regs, source, [f"{label}: {w}" for w in f.warnings]


def _stack(regs: Sequence[Regression]) -> Regression:
    out = regs[0]
    for r in regs[1:]:
        out = out.merged(r)
    return out


def _prior(robot: RobotModel, layout: Layout) -> tuple[np.ndarray, list[str]]:
    """θ₀: the URDF bodies (made strictly consistent), the model's armature, no friction."""
    bodies, warnings = {}, []
    for j, phi in robot.dynamic_parameters().items():
        fixed, changed = nearest_consistent(phi)
        if changed:
            chk = check_body(phi)
            warnings.append(
                f"the URDF inertia of the body moved by {j!r} is not strictly physical "
                f"(smallest pseudo-inertia eigenvalue {chk.min_eig:.3g}, triangle margin "
                f"{chk.triangle_margin:.3g}); the prior uses the nearest consistent one"
            )
        bodies[j] = fixed
    return theta_from_parameters(layout, bodies, {}, robot.armature), warnings


def _solve(
    opts: IdentifyOptions,
    ls: LeastSquares,
    wh: Whitening,
    ellipsoids: dict[str, np.ndarray] | None,
    rank: int,
) -> tuple[dict[str, Solution], dict[str, str], list[str]]:
    """Run the requested methods: (solutions, method → error message, warnings).

    The γ rule needs the lmi optimum's data term; when lmi cannot be solved accurately the
    reference is the geometric program's at the smallest γ that it solves, with a warning.
    """
    solutions: dict[str, Solution] = {}
    failures: dict[str, str] = {}
    warnings: list[str] = []
    kw: dict[str, Any] = {
        "ellipsoids": ellipsoids,
        "solver": opts.solver,
        "allow_inaccurate": opts.allow_inaccurate,
    }
    rule = opts.gamma is None and any(m in ("euclidean", "geometric") for m in opts.methods)
    if "ols" in opts.methods:
        solutions["ols"] = solve_ols(ls, wh)
    reference = None
    if "lmi" in opts.methods or rule:
        try:
            solutions["lmi"] = ConvexProgram("lmi", ls, wh, **kw).solve()
            reference = solutions["lmi"].data_term
        except SolverError as err:
            failures["lmi"] = str(err)
    programs = {
        m: ConvexProgram(m, ls, wh, **kw) for m in ("euclidean", "geometric") if m in opts.methods
    }
    if rule and reference is None:
        prog = programs.get("geometric") or programs["euclidean"]
        for log_g in np.arange(np.log10(GAMMA_RANGE[0]), np.log10(GAMMA_RANGE[1]) + 0.5):
            try:
                reference = prog.solve(10.0**log_g).data_term
            except SolverError:
                continue
            warnings.append(
                f"lmi could not be solved accurately ({failures['lmi']}); the γ rule's "
                f"reference is {prog.method} at γ = {10.0**log_g:.0e}"
            )
            break
    for m, prog in programs.items():
        try:
            if opts.gamma is not None:
                solutions[m] = prog.solve(opts.gamma)
            elif reference is None:
                failures[m] = f"{m}: no γ can be solved accurately ({failures.get('lmi', '')})"
            else:
                solutions[m], _ = select_gamma(prog, reference, rank / ls.rows)
        except SolverError as err:
            failures[m] = str(err)
    return solutions, failures, warnings


#: Below this many training samples per identifiable parameter, or above this condition
#: number, the run does not excite the parameters enough to pin them down (the well-excited
#: logs here: Panda 14 samples per parameter, cond 12; the bench's excitation 6, cond 52).
MIN_SAMPLES_PER_PARAMETER = 3.0
MAX_COND = 1e3


def excitation_warnings(samples: int, rank: int, cond: float) -> list[str]:
    """A warning, with the numbers, when the training data cannot determine the parameters."""
    per = samples / rank if rank else 0.0
    if per >= MIN_SAMPLES_PER_PARAMETER and cond <= MAX_COND:
        return []
    return [
        f"the excitation is not enough for these parameters: {samples} training samples for"
        f" {rank} identifiable parameters ({per:.1f} per parameter; want"
        f" ≥ {MIN_SAMPLES_PER_PARAMETER:g}), condition number {cond:.3g} (want"
        f" ≤ {MAX_COND:g}); expect poor held-out errors. Use a longer or richer run, fewer"
        " parameters (--tie, --no-armature), or keep more samples (a higher --decimate)"
    ]


def identify(
    logs: Sequence[JointLog],
    robot: RobotModel,
    options: IdentifyOptions | None = None,
    *,
    validate: Sequence[JointLog] = (),
) -> Identification:
    """Identify `robot`'s parameters from `logs`; test on `validate` or the holdout.

    Raises IdentificationError (bad options, no usable rows) or SolverError (a program
    failed or its solution did not verify), or ProfileError when a log has no efforts.
    OpenBLAS runs single-threaded meanwhile (see `identification.blas`).
    """
    for log in [*logs, *validate]:
        log.require_effort("identify")
    with single_threaded_blas():
        return _identify(logs, robot, options, validate)


def _identify(
    logs: Sequence[JointLog],
    robot: RobotModel,
    options: IdentifyOptions | None,
    validate: Sequence[JointLog],
) -> Identification:
    t_start = time.perf_counter()
    opts = options or IdentifyOptions()
    if not logs:
        raise IdentificationError("no logs to identify from")
    if validate and opts.holdout:
        raise IdentificationError("give validation logs or a holdout fraction, not both")
    layout = make_layout(robot, armature=opts.armature, friction=opts.friction, tie=opts.tie)
    warnings: list[str] = []
    if opts.tie and len(layout.groups) == len(layout.joints):
        warnings.append("tie: the model has no legs of equal length; friction is per joint")
    # A holdout splits each filtered log in time, with a guard of half the edge trim on each
    # side of the split so that no filtered test sample mixes in training samples.
    guard = 0.5 * opts.filter.edge_trim_s
    sources = set()
    train_regs, test_regs = [], []
    for log in logs:
        if opts.holdout > 0:
            t_split = log.t[0] + (1.0 - opts.holdout) * (log.t[-1] - log.t[0])
            windows = [(-np.inf, t_split - guard), (t_split + guard, np.inf)]
            (train_reg, test_reg), src, w = _regression(log, robot, layout, opts, windows)
            test_regs.append(test_reg)
        else:
            (train_reg,), src, w = _regression(log, robot, layout, opts)
        train_regs.append(train_reg)
        sources.add(src)
        warnings += w
    for log in validate:
        (reg,), src, w = _regression(log, robot, layout, opts)
        test_regs.append(reg)
        sources.add(src)
        warnings += w
    train = _stack(train_regs)
    test = _stack(test_regs) if test_regs else None
    if test is not None and test.rows == 0:
        warnings.append("the test set has no usable rows (too short, or at standstill)")
    for j, blk in train.blocks.items():
        if len(blk) < 2:
            warnings.append(f"joint {j!r} has {len(blk)} usable training rows")
    if train.rows == 0:
        raise IdentificationError(
            "no usable samples: every sample was excluded (contact, standstill, edges)"
        )
    if robot.is_legged and None in sources:
        warnings.append("no contact stream: every sample is taken as swing (legs in the air)")
    source = next((s for s in sources if s), None)
    prior, w = _prior(robot, layout)
    warnings += w

    # noise levels from an unweighted fit, then the whitened data
    unit = dict.fromkeys(layout.joints, 1.0)
    R1, z1, rest1, rows = stack_reduced(list(train.blocks.values()), unit, layout.size)
    ls1 = LeastSquares(R1, z1, rest1, rows)
    first = solve_ols(ls1, Whitening(layout, prior, R1, rows))
    rank1 = identifiability(R1).rank
    dof = max(1.0 - rank1 / max(rows, 1), 1e-3)
    noise = {}
    for j, blk in train.blocks.items():
        n = len(blk)
        if n == 0:
            noise[j] = 1.0
            continue
        rms = np.sqrt(blk.sse(first.theta) / (n * dof))
        floor = 1e-6 * float(np.sqrt(np.mean(blk.tau**2))) + 1e-12
        noise[j] = float(max(rms, floor))
    weights = {j: 1.0 / s for j, s in noise.items()}
    R, z, rest, rows = stack_reduced(list(train.blocks.values()), weights, layout.size)
    ls = LeastSquares(R, z, rest, rows)
    info = identifiability(R)
    warnings += excitation_warnings(train.samples, info.rank, info.cond)
    wh = Whitening(layout, prior, R, rows)

    ellipsoids = None
    if opts.ellipsoids:
        from identification.ellipsoids import body_ellipsoids

        ellipsoids, w = body_ellipsoids(robot, prior, layout)
        warnings += w

    solutions, failures, w = _solve(opts, ls, wh, ellipsoids, info.rank)
    warnings += w
    if opts.method != "all" and opts.method in failures:
        raise SolverError(failures[opts.method])
    if opts.method == "all" and "geometric" in failures:
        raise SolverError(failures["geometric"])
    results = {}
    for m in (*opts.methods, *(k for k in solutions if k not in opts.methods)):
        if m in results or m not in solutions:
            continue
        sol = solutions[m]
        bodies, _, _ = split_theta(layout, sol.theta)
        results[m] = MethodResult(
            sol,
            torque_errors(train, sol.theta),
            torque_errors(test, sol.theta) if test is not None else None,
            {b: check_body(phi) for b, phi in bodies.items()},
        )
    return Identification(
        robot=robot,
        layout=layout,
        options=opts,
        prior=prior,
        train=train,
        test=test,
        noise_nm=noise,
        least_squares=ls,
        whitening=wh,
        info=info,
        results=results,
        failures=failures,
        logs=[str(lg.meta.path or "") for lg in logs],
        test_logs=[str(lg.meta.path or "") for lg in validate],
        contact_source=source,
        warnings=warnings,
        seconds=time.perf_counter() - t_start,
    )

"""Identification on simulated Spirit legs with known truth, and the pieces it is made of.

The data: pinocchio's RNEA on a Spirit whose bodies differ from the URDF by up to ±20 %
(mass, COM; inertia about the COM scaled with the mass), plus armature·q̈ + c·sign(q̇) + d·q̇,
along a multi-sine excitation of every joint (legs in the air, torso fixed). Sensors: 14-bit
motor encoders (2π/(16384·N) rad at the joint), logged velocity with σ = 0.05 rad/s, and
effort = kt·current with σ_i = 0.1 A, i.e. σ_τ = 0.055 Nm (abad, hip) and 0.109 Nm (knee).
The noise floor of a data set is the NRMSE of the true parameters on its own test rows.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from identification.blas import single_threaded_blas
from identification.consistency import check_body, triangle_inequalities_hold
from identification.errors import IdentificationError, SolverError
from identification.excitation import Excitation, fourier_excitation, joint_limits
from identification.filtering import FilterSpec, filter_log
from identification.identify import Identification, IdentifyOptions, identify
from identification.inertia import phi_from_parts, transform_phi
from identification.programs import ConvexProgram, LeastSquares, Whitening, solve_ols
from identification.regressor import (
    Layout,
    build_regression,
    identifiability,
    make_layout,
    stack_full,
    theta_from_parameters,
)
from identification.synthetic import SensorModel, measure, perturbed_truth, true_torque
from mboreplay.log import JointLog, Stream
from mboreplay.params import Params
from mboreplay.robot import RobotModel

KINDS = ("abad", "hip", "knee")
#: DOMAIN.md §1: Coulomb c and viscous |d| per joint type (Nm, Nm·s/rad).
FRICTION = {"abad": (0.1977, 0.0354), "hip": (0.2242, 0.0451), "knee": (0.4360, 0.0265)}
KT = {"abad": 0.546, "hip": 0.546, "knee": 1.092}  # Nm/A, joint side
NOMINAL = (0.0, 0.76, 1.52)  # rad, the stance pose: the excitation's centre


@pytest.fixture(scope="module")
def spirit() -> RobotModel:
    return RobotModel.load("spirit")


def _kinds(robot: RobotModel) -> dict[str, str]:
    return {j: k for leg in robot.legs.values() for k, j in zip(KINDS, leg, strict=True)}


def _excite(robot: RobotModel, duration_s: float, seed: int) -> Excitation:
    center = {j: c for leg in robot.legs.values() for j, c in zip(leg, NOMINAL, strict=True)}
    return fourier_excitation(
        robot,
        duration_s,
        500.0,
        base_hz=0.25,
        harmonics=8,
        seed=seed,
        center=center,
        amplitude_rad=0.8,
    )


def _simulated(robot: RobotModel, duration_s: float, seed: int) -> tuple[JointLog, Params]:
    kinds = _kinds(robot)
    truth = perturbed_truth(robot, seed, friction={j: FRICTION[k] for j, k in kinds.items()})
    sensors = SensorModel(kt={j: KT[k] for j, k in kinds.items()})
    return measure(robot, truth, _excite(robot, duration_s, seed + 1), sensors, seed + 2), truth


@pytest.fixture(scope="module")
def recovery(spirit: RobotModel) -> tuple[Identification, Params]:
    """4 legs × 60 s at 500 Hz; every method; the last 30 % held out."""
    log, truth = _simulated(spirit, 60.0, seed=11)
    return identify([log], spirit, IdentifyOptions(method="all", holdout=0.3)), truth


def _random_configs(robot: RobotModel, n: int) -> list[np.ndarray]:
    rng = np.random.default_rng(5)
    lim = joint_limits(robot)
    center = {j: c for leg in robot.legs.values() for j, c in zip(leg, NOMINAL, strict=True)}
    return [
        robot.q_from_angles(
            np.array(
                [
                    rng.uniform(max(lim[j][0], center[j] - 0.8), min(lim[j][1], center[j] + 0.8))
                    for j in robot.joint_names
                ]
            )
        )
        for _ in range(n)
    ]


def test_geometric_recovers_simulated_spirit(recovery, spirit: RobotModel) -> None:
    result, truth = recovery
    geo = result.results["geometric"]
    assert result.method == "geometric" and geo.consistent
    assert geo.solution.solver.status == "optimal" and geo.solution.gamma is not None
    params = result.params()
    kinds = _kinds(spirit)
    # Coulomb friction of the knees within 10 % (the bar); the others are as well
    # excited and come out alike.
    for j, k in kinds.items():
        rel = abs(params.joints[j].c / truth.joints[j].c - 1.0)
        assert rel < (0.10 if k == "knee" else 0.15), (j, k, rel)
    # Test NRMSE within 1.2× the noise floor (the truth's own NRMSE on the same rows).
    _, floor = result.evaluate(truth)
    for j in spirit.joint_names:
        assert geo.test.nrmse[j] <= 1.2 * floor.nrmse[j], (j, geo.test.nrmse[j], floor.nrmse[j])
    # The dynamics the masses produce, at random poses within the excited range: the gravity
    # torques G(q) and the mass matrix M(q) (armature included) within 5 % RMS. (Per-body
    # masses are not identifiable from a fixed-base leg: see the next test.)
    model, true_model = params.apply(spirit), truth.apply(spirit)
    configs = _random_configs(spirit, 100)
    g_err = [model.gravity(q) - true_model.gravity(q) for q in configs]
    g_ref = [true_model.gravity(q) for q in configs]
    assert np.sqrt(np.sum(np.square(g_err)) / np.sum(np.square(g_ref))) < 0.05
    m_err = [model.mass_matrix(q) - true_model.mass_matrix(q) for q in configs]
    m_ref = [true_model.mass_matrix(q) for q in configs]
    assert np.sqrt(np.sum(np.square(m_err)) / np.sum(np.square(m_ref))) < 0.05


def test_masses_of_a_fixed_base_leg_are_not_identifiable(recovery, spirit: RobotModel) -> None:
    result, truth = recovery
    # The regressor's null space contains every body's mass direction ...
    for body, names in result.to_dict()["identifiable"].items():
        assert "m" not in names, body
    # ... because a point mass on a joint's axis can move between the two bodies the joint
    # connects without changing any joint torque, for any motion. Moving 30 g from the upper
    # to the lower leg at the knee (an independent construction) leaves the torques equal.
    knee, hip = "1", "0"
    model = spirit.model
    placement = model.jointPlacements[model.getJointId(knee)]  # knee frame in the hip frame
    point = phi_from_parts(0.03, np.zeros(3), np.zeros((3, 3)))  # 30 g at the knee origin
    moved = Params(dict(truth.bodies), dict(truth.joints))
    moved.bodies[knee] = truth.bodies[knee] + point
    moved.bodies[hip] = truth.bodies[hip] - transform_phi(
        point, placement.rotation, placement.translation
    )
    assert check_body(moved.bodies[knee]).consistent and check_body(moved.bodies[hip]).consistent
    ex = _excite(spirit, 2.0, seed=3)
    np.testing.assert_allclose(
        true_torque(spirit, moved, ex), true_torque(spirit, truth, ex), atol=1e-12
    )
    assert abs(moved.bodies[knee][0] / truth.bodies[knee][0] - 1) > 0.2  # a 20 %+ change


def test_methods_compared(recovery, spirit: RobotModel) -> None:
    result, _ = recovery
    rec = result.to_dict()
    assert set(rec["methods"]) == {"ols", "lmi", "euclidean", "geometric"}
    for m in ("lmi", "euclidean", "geometric"):
        assert rec["methods"][m]["consistent"], m
    # whether ols is consistent is reported body by body, as an independent test says
    ols = result.results["ols"]
    bodies = {b: ols.solution.theta[result.layout.body_slice(b)] for b in result.layout.bodies}
    assert ols.inconsistent_bodies == [
        b for b, phi in bodies.items() if not triangle_inequalities_hold(phi)
    ]
    assert ols.inconsistent_bodies  # with unidentifiable masses free, ols is unphysical here
    # the JSON record the CLI prints
    for key in (
        "method",
        "samples",
        "rank",
        "cond",
        "train",
        "test",
        "consistent",
        "min_eig",
        "friction",
        "armature",
        "bodies",
        "solver",
        "methods",
    ):
        assert key in rec
    assert set(rec["friction"]["1"]) == {"c", "d"}
    assert set(rec["bodies"]["1"]) == {"link", "mass", "com", "inertia"}
    assert rec["bodies"]["1"]["link"] == "lower0"
    assert set(rec["solver"]) >= {"name", "status", "seconds"}
    assert set(rec["test"]) == {"rmse_nm", "nrmse"}


def test_rank_matches_the_unreduced_regressor(recovery) -> None:
    result, _ = recovery
    layout, train = result.layout, result.train
    rows = [np.zeros((len(b), layout.size)) for b in train.blocks.values()]
    for M, blk in zip(rows, train.blocks.values(), strict=True):
        M[:, blk.cols] = blk.A / result.noise_nm[blk.joint]
    A = np.vstack(rows)
    norms = np.linalg.norm(A, axis=0)
    with single_threaded_blas():
        s = np.linalg.svd(A / np.where(norms > 0, norms, 1.0), compute_uv=False)
    # Independent rank: the same threshold on the full stacked matrix's singular values.
    assert int(np.sum(s > 1e-9 * s[0])) == result.info.rank
    assert result.info.rank < layout.size  # regroupings exist
    assert result.info.cond == pytest.approx(s[0] / s[result.info.rank - 1], rel=1e-6)


def test_regressor_reproduces_rnea(spirit: RobotModel) -> None:
    rng = np.random.default_rng(2)
    n = 20
    layout = make_layout(spirit)
    q = rng.uniform(-1, 1, (n, 12))
    qd, qdd = rng.normal(size=(n, 12)), rng.normal(size=(n, 12))
    c, d, arm = rng.uniform(0.1, 0.5, 12), rng.uniform(0.01, 0.05, 12), rng.uniform(0, 0.02, 12)
    names = spirit.joint_names
    theta = theta_from_parameters(
        layout,
        spirit.dynamic_parameters(),
        {j: (c[i], d[i]) for i, j in enumerate(names)},
        {j: arm[i] for i, j in enumerate(names)},
    )
    reg = build_regression(
        spirit, layout, q, qd, qdd, np.zeros((n, 12)), np.arange(n), np.ones((n, 12), bool)
    )
    model = pin.Model(spirit.model)
    model.armature[:] = 0.0
    data = model.createData()
    vidx = [spirit.v_index[j] for j in names]
    for i, j in enumerate(names):
        expected = [
            pin.rnea(
                model, data, spirit.q_from_angles(q[k]), _v(spirit, qd[k]), _v(spirit, qdd[k])
            )[vidx[i]]
            for k in range(n)
        ]
        expected = (
            np.array(expected) + arm[i] * qdd[:, i] + c[i] * np.sign(qd[:, i]) + d[i] * qd[:, i]
        )
        blk = reg.blocks[j]
        np.testing.assert_allclose(blk.predict(theta), expected, rtol=1e-10, atol=1e-10)
        # the QR reduction gives the same sum of squares
        assert blk.sse(theta) == pytest.approx(float(np.sum(expected**2)), rel=1e-9)


def _v(robot: RobotModel, values: np.ndarray) -> np.ndarray:
    v = np.zeros(robot.nv)
    v[[robot.v_index[j] for j in robot.joint_names]] = values
    return v


def test_filter_derivatives_of_a_multisine() -> None:
    # q = Σ sin(2π f t): analytic q̇ and q̈. A 10 Hz zero-phase low-pass passes 0.5–2 Hz with
    # gain 1 − O((f/fc)^8) and no delay, and central differences at 500 Hz err by
    # (2πf·dt)²/6 ≈ 1e-4 relative; what is left after the 3/cutoff edge trim of the
    # Butterworth's start-up transient is below 2e-3 of q̈ (differencing q twice amplifies it
    # most). Savitzky-Golay (quartic over 0.1 s) fits 2 Hz to the same accuracy.
    freqs = np.array([0.5, 1.1, 2.0])
    w = 2 * np.pi * freqs

    def exact(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        s, c = np.sin(np.outer(t, w)), np.cos(np.outer(t, w))
        return s, w * c, -(w**2) * s

    t = np.arange(0, 20, 0.002)
    q, qd, _ = exact(t)
    for spec in (FilterSpec(decimate_hz=0), FilterSpec(kind="savgol", decimate_hz=0)):
        for velocity in ("log", "diff"):
            f = filter_log(
                t, q, qd, np.zeros_like(q), FilterSpec(**{**spec.to_dict(), "velocity": velocity})
            )
            q_t, qd_t, qdd_t = exact(f.t)
            assert np.abs(f.q - q_t).max() < 1e-3
            assert np.abs(f.qd - qd_t).max() < 5e-4 * np.abs(qd_t).max(), (spec.kind, velocity)
            assert np.abs(f.qdd - qdd_t).max() < 2e-3 * np.abs(qdd_t).max(), (spec.kind, velocity)
    # decimation and edges: 50 Hz kept, 3/cutoff = 0.3 s trimmed at each end
    f = filter_log(t, q, qd, np.zeros_like(q), FilterSpec())
    assert np.allclose(np.diff(f.t), 0.02) and f.t[0] >= 0.3 and f.t[-1] <= t[-1] - 0.3
    # a gap splits the log into two segments, each filtered on its own
    gap = np.concatenate([t[:5000], t[5000:] + 1.0])
    f = filter_log(gap, q, qd, np.zeros_like(q), FilterSpec())
    assert set(np.unique(f.segment)) == {0, 1}
    assert not np.any((f.t > 10.0 - 0.3) & (f.t < 11.0 + 0.3))


def _one_body_problem(target: np.ndarray, prior: np.ndarray) -> tuple[LeastSquares, Whitening]:
    """Data that determine one body's 10 parameters exactly: |W(φ − target)|²."""
    layout = Layout(("b",), ("b",), (("b",),), armature=False, friction=False)
    W = np.diag(1.0 / np.maximum(np.abs(prior), 1e-4)) * 30.0  # φ to ~3 % per unit of f
    ls = LeastSquares(W, W @ target, 0.0, 10)
    return ls, Whitening(layout, prior, W, 10)


def test_lmi_keeps_physical_bodies_and_corrects_impossible_ones() -> None:
    box = (
        pin.SE3(np.eye(3), np.array([0.05, 0.0, 0.02]))
        .act(pin.Inertia.FromBox(1.0, 0.2, 0.1, 0.05))
        .toDynamicParameters()
    )
    heavier = (
        pin.SE3(np.eye(3), np.array([0.06, 0.01, 0.02]))
        .act(pin.Inertia.FromBox(1.2, 0.22, 0.1, 0.06))
        .toDynamicParameters()
    )
    ls, wh = _one_body_problem(heavier, box)
    sol = ConvexProgram("lmi", ls, wh).solve()
    # a physical target is reached: lmi's vanishing proximal weight (1e-6) moves it ~1e-6
    np.testing.assert_allclose(sol.theta, heavier, rtol=1e-4, atol=1e-7)
    assert sol.data_term < 1e-6
    # principal moments (1, 1, 3)·1e-3 about the COM: positive, but I_xx + I_yy < I_zz
    impossible = phi_from_parts(
        1.0,
        np.array([0.05, 0, 0.02]),
        np.diag([1e-3, 1e-3, 3e-3])
        + 1.0 * (0.0029 * np.eye(3) - np.outer([0.05, 0, 0.02], [0.05, 0, 0.02])),
    )
    assert not check_body(impossible).consistent
    ls, wh = _one_body_problem(impossible, box)
    fixed = ConvexProgram("lmi", ls, wh).solve()
    assert check_body(fixed.theta).consistent and triangle_inequalities_hold(fixed.theta, 1e-6)
    assert fixed.data_term > 1e-3  # it had to move
    assert not check_body(solve_ols(ls, wh).theta).consistent  # ols keeps the impossible one


def _impossible_body(rng: np.random.Generator) -> np.ndarray:
    """A random body whose principal moments violate the triangle inequality (I_z > I_x + I_y):
    positive moments, no physical body; lmi must move it onto the consistent boundary."""
    c = np.array([0.05, 0.0, 0.02]) + rng.normal(0.0, 0.02, 3)
    mom = np.sort(rng.uniform(0.5e-3, 3e-3, 3))
    mom[2] = mom[0] + mom[1] + rng.uniform(0.05e-3, 1e-3)
    rot = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    m = rng.uniform(0.5, 2.0)
    inertia = rot @ np.diag(mom) @ rot.T + m * (c @ c * np.eye(3) - np.outer(c, c))
    return phi_from_parts(m, m * c, inertia)


def test_lmi_solves_accurately_across_impossible_bodies() -> None:
    """Conditioning, not luck: every one of 25 random impossible targets (their optimum on the
    boundary J ⪰ 0, where an interior-point path is worst conditioned) gets an "optimal"
    verified solution, a consistent body, and a record of which settings gave it. With the
    former vanishing log-det term instead of the proximal one, Clarabel 0.11.1 returned
    pseudo-inertia eigenvalues of −3e-9 here (the barrier's optimum lies inside the solver's
    feasibility tolerance), and the test failed."""
    box = pin.Inertia.FromBox(1.0, 0.2, 0.1, 0.05).toDynamicParameters()
    rng = np.random.default_rng(7)
    first = 0
    for _ in range(25):
        target = _impossible_body(rng)
        assert not check_body(target).consistent
        ls, wh = _one_body_problem(target, box)
        sol = ConvexProgram("lmi", ls, wh).solve()
        rec = sol.solver.to_dict()
        assert rec["status"] == "optimal" and rec["name"] in ("CLARABEL", "SCS")
        assert rec["attempts"][-1]["status"] == "optimal"
        assert rec["attempts"][-1]["settings"] == rec["settings"]
        assert check_body(sol.theta).consistent
        first += len(rec["attempts"]) == 1
    # the first settings are the well-conditioned ones: they solve nearly all at once
    assert first >= 20


def test_a_fallback_is_recorded_and_checked(monkeypatch) -> None:
    """When Clarabel cannot finish accurately, SCS is tried, and its answer is taken only when
    its objective is no worse than Clarabel's inaccurate one; the result says so."""
    import cvxpy as cp

    box = pin.Inertia.FromBox(1.0, 0.2, 0.1, 0.05).toDynamicParameters()
    ls, wh = _one_body_problem(_impossible_body(np.random.default_rng(3)), box)
    reference = ConvexProgram("lmi", ls, wh).solve()
    real_solve = cp.Problem.solve

    def clarabel_inaccurate(self, *args, **kwargs):
        out = real_solve(self, *args, **kwargs)
        if kwargs.get("solver") == "CLARABEL":
            self._status = cp.OPTIMAL_INACCURATE
        return out

    monkeypatch.setattr(cp.Problem, "solve", clarabel_inaccurate)
    sol = ConvexProgram("lmi", ls, wh).solve()
    rec = sol.solver.to_dict()
    assert rec["name"] == "SCS" and rec["status"] == "optimal"
    assert [a["status"] for a in rec["attempts"][:3]] == ["optimal_inaccurate"] * 3
    assert any("did not solve it accurately" in w for w in sol.warnings)
    # SCS's eps 1e-9 on an O(1) objective: the same body to well within the 3 % per unit of f
    # that _one_body_problem's weights resolve
    np.testing.assert_allclose(sol.theta, reference.theta, rtol=1e-3, atol=1e-6)

    def scs_worse(self, *args, **kwargs):
        out = clarabel_inaccurate(self, *args, **kwargs)
        if kwargs.get("solver") == "SCS":
            self._value = out + 1.0  # an "optimal" worse than Clarabel's near-solution
        return out

    monkeypatch.setattr(cp.Problem, "solve", scs_worse)
    with pytest.raises(SolverError, match="optimal_inaccurate"):
        ConvexProgram("lmi", ls, wh).solve()


def test_inaccurate_or_wrong_solutions_are_never_accepted(monkeypatch) -> None:
    import cvxpy as cp

    box = pin.Inertia.FromBox(1.0, 0.2, 0.1, 0.05).toDynamicParameters()
    ls, wh = _one_body_problem(box * 1.1, box)
    real_solve = cp.Problem.solve

    def inaccurate(self, *args, **kwargs):
        out = real_solve(self, *args, **kwargs)
        self._status = cp.OPTIMAL_INACCURATE
        return out

    monkeypatch.setattr(cp.Problem, "solve", inaccurate)
    with pytest.raises(SolverError, match="optimal_inaccurate"):
        ConvexProgram("geometric", ls, wh).solve(1e-3)
    accepted = ConvexProgram("geometric", ls, wh, allow_inaccurate=True).solve(1e-3)
    assert any("optimal_inaccurate" in w for w in accepted.warnings)

    def wrong_value(self, *args, **kwargs):
        out = real_solve(self, *args, **kwargs)
        self._value = out + 1.0  # an "optimal" that does not match its own solution
        return out

    monkeypatch.setattr(cp.Problem, "solve", wrong_value)
    with pytest.raises(SolverError, match="recomputed"):
        ConvexProgram("geometric", ls, wh).solve(1e-3)


def test_qr_reduction_gives_the_same_solution(spirit: RobotModel) -> None:
    log, _ = _simulated(spirit, 8.0, seed=21)
    result = identify([log], spirit, IdentifyOptions(method="geometric", gamma=1e-2))
    weights = {j: 1.0 / s for j, s in result.noise_nm.items()}
    full = LeastSquares(*stack_full(list(result.train.blocks.values()), weights,
                                    result.layout.size))
    sol = ConvexProgram("geometric", full, result.whitening).solve(1e-2)
    reduced = result.best.solution
    # same convex program, so the same optimum, to the solver's tolerance (1e-7 on O(1))
    assert sol.data_term == pytest.approx(reduced.data_term, rel=1e-6)
    np.testing.assert_allclose(
        sol.theta, reduced.theta, rtol=2e-3, atol=2e-3 * np.abs(reduced.theta).max()
    )


def test_contact_rows_are_excluded(spirit: RobotModel) -> None:
    log, _ = _simulated(spirit, 6.0, seed=31)
    # FL in stance for the first half (planned contact at 50 Hz), the others always in swing
    ts = np.arange(0, 6.0, 0.02)
    flags = np.zeros((len(ts), 4), bool)
    flags[ts < 3.0, 0] = True
    log.streams["contact_plan"] = Stream(ts, {"contact": flags}, ("FL", "BL", "FR", "BR"))
    opts = IdentifyOptions(method="ols", v_min=0.0)
    res = identify([log], spirit, opts)
    assert res.contact_source == "contact_plan"
    fl = res.train.blocks["1"].t
    margin = 1.0 / opts.filter.cutoff_hz
    assert fl.min() > 3.0 + margin - 1e-9  # stance and the lift-off margin are gone
    br = res.train.blocks["7"].t
    assert br.min() < 0.5  # other legs keep their early rows


def test_holdout_and_bad_requests(spirit: RobotModel) -> None:
    log, _ = _simulated(spirit, 6.0, seed=41)
    opts = IdentifyOptions(method="ols", holdout=0.25)
    res = identify([log], spirit, opts)
    assert res.test is not None
    t_split, guard = 0.75 * log.t[-1], 0.5 * opts.filter.edge_trim_s
    assert max(b.t.max() for b in res.train.blocks.values()) < t_split - guard
    assert min(b.t.min() for b in res.test.blocks.values()) >= t_split + guard
    # validation logs: another run of the same robot is the test set
    other, _ = _simulated(spirit, 6.0, seed=42)
    other.meta.path = "other-run"
    val = identify([log], spirit, IdentifyOptions(method="ols"), validate=[other])
    assert val.test is not None and val.test.rows > 0 and val.test_logs == ["other-run"]
    assert val.to_dict()["validation_logs"] == ["other-run"]
    with pytest.raises(IdentificationError, match="method"):
        IdentifyOptions(method="magic")
    with pytest.raises(IdentificationError, match="holdout"):
        IdentifyOptions(holdout=1.0)
    with pytest.raises(IdentificationError, match="not both"):
        identify([log], spirit, IdentifyOptions(holdout=0.2), validate=[log])
    short = log.slice(0.0, 0.3)
    with pytest.raises(IdentificationError, match="long enough"):
        identify([short], spirit)


def test_bounding_ellipsoids_hold(spirit: RobotModel) -> None:
    from identification.consistency import ellipsoid_margin
    from identification.ellipsoids import body_ellipsoids

    log, _ = _simulated(spirit, 8.0, seed=61)
    res = identify([log], spirit, IdentifyOptions(ellipsoids=True))
    ellipsoids, notes = body_ellipsoids(spirit, res.prior, res.layout)
    assert set(ellipsoids) == set(res.layout.bodies)  # Spirit's geometry is all primitives
    # the upper legs' URDF inertia is larger than their box allows: grown, and said so
    assert any("'0'" in n and "grown" in n for n in notes)
    assert res.best.consistent
    params = res.params()
    for b, Q in ellipsoids.items():
        assert ellipsoid_margin(params.bodies[b], Q) >= -1e-6, b


def test_tied_friction_is_one_per_joint_type(spirit: RobotModel) -> None:
    layout = make_layout(spirit, tie=True)
    assert len(layout.groups) == 3
    assert {len(g) for g in layout.groups} == {4}
    assert layout.size == 120 + 9
    log, truth = _simulated(spirit, 20.0, seed=51)
    res = identify([log], spirit, IdentifyOptions(method="geometric", tie=True))
    fr = res.to_dict()["friction"]
    knees = [fr[j]["c"] for leg in spirit.legs.values() for j in leg[2:]]
    assert np.ptp(knees) == 0.0  # one value for the four knees
    mean_true = np.mean([truth.joints[j].c for leg in spirit.legs.values() for j in leg[2:]])
    assert knees[0] == pytest.approx(mean_true, rel=0.1)


def test_torque_offsets_are_recovered(spirit: RobotModel, tmp_path) -> None:
    # A torque-sensor bias per joint (±0.3 Nm), fitted by the offset friction model.
    kinds = _kinds(spirit)
    truth = perturbed_truth(spirit, 71, friction={j: FRICTION[k] for j, k in kinds.items()})
    rng = np.random.default_rng(72)
    for p in truth.joints.values():
        p.offset = float(rng.uniform(-0.3, 0.3))
    sensors = SensorModel(kt={j: KT[k] for j, k in kinds.items()})
    log = measure(spirit, truth, _excite(spirit, 20.0, 73), sensors, 74)
    res = identify([log], spirit, IdentifyOptions(friction="coulomb-viscous-offset"))
    params = res.params()
    for j in spirit.joint_names:
        # 20 s of data, σ_τ ≤ 0.11 Nm: the offset is pinned to about 0.01 Nm
        assert params.joints[j].offset == pytest.approx(truth.joints[j].offset, abs=0.03), j
    assert Params.load(params.save(tmp_path / "p.yaml")).joints["1"] == params.joints["1"]
    assert set(res.to_dict()["offset_nm"]) == set(spirit.joint_names)


def test_identifiability_of_a_tiny_known_case() -> None:
    # Columns [a, a, b]: rank 2, the third parameter alone identifiable, cond from the SVD.
    a, b = np.array([1.0, 0.0, 1.0]), np.array([0.0, 1.0, 1.0])
    R = np.column_stack([a, a, b])
    info = identifiability(R)
    assert info.rank == 2
    assert list(info.identifiable) == [False, False, True]
    s = np.linalg.svd(R / np.linalg.norm(R, axis=0), compute_uv=False)
    assert info.cond == pytest.approx(s[0] / s[1])

"""The observer against independent truths: a naive tick-by-tick Quad-SDK estimator, a physical
pinocchio simulation with known external torques, analytic cases and a peer library's fixture.

The simulation (`simulate`) integrates the Spirit model (fixed base: four independent legs) with
pinocchio's ABA and RK4 at 0.5 ms under a computed-torque trot controller, Coulomb and viscous
joint friction, a ground-like force at the foot in planned stance and obstacle-like torques in
some swings. It also integrates dr/dt = K(τ_ext − r), the observer's ideal output, at the same
RK4 stages. `write_sim_log` writes it as a Quad-SDK log at 500 Hz, with the truth topics.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field, replace
from functools import cache
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from mboreplay.errors import ConfigError
from mboreplay.ingest import ingest
from mboreplay.log import JointLog, LogMeta, Stream
from mboreplay.observer import (
    QUAD_SDK_FRICTION_F,
    QUAD_SDK_FRICTION_V,
    ObserverError,
    make_config,
    observe,
)
from mboreplay.params import JointParams, Params
from mboreplay.phases import detect_phases
from mboreplay.quadsdk import JOINT_NAMES, LEGS, TOPICS, Builders
from mboreplay.record import LogWriter
from mboreplay.replay import replay
from mboreplay.robot import RobotModel

START_NS = 1_700_000_000_000_000_000
RATE_HZ = 500
SIM_DT = 5e-4  # RK4 step, s: 4 steps per sample
PERIOD_S, DUTY, OFFSETS = 0.54, 0.5, (0.0, 0.5, 0.5, 0.0)  # the paper's trot (DOMAIN.md §2)
GAIT_SHIFT_S = 0.0013  # puts planned lift-offs between joint samples
NOMINAL = np.array([0.0, 0.76, 1.52])  # abad, hip, knee, log convention
DIRS = np.tile([1.0, -1.0, 1.0], 4)  # Quad-SDK's observer sign vector, written out again here
K_O = 25.0


# ------------------------------------------------------------------------- the simulation
def true_params(robot: RobotModel) -> Params:
    """'True' parameters ≈ what identification would find: heavier shanks, a shifted thigh COM,
    more knee armature, Coulomb and viscous friction (DOMAIN.md §1 magnitudes)."""
    phi = robot.dynamic_parameters()
    bodies, joints = {}, {}
    for leg in range(4):
        abad, hip, knee = JOINT_NAMES[3 * leg : 3 * leg + 3]
        thigh = phi[hip].copy()
        thigh[1:4] += thigh[0] * np.array([0.01, 0.0, -0.008])  # COM shift, m (m·c changes)
        bodies[hip] = pin.Inertia.FromDynamicParameters(thigh).toDynamicParameters()
        shank = phi[knee].copy() * 1.25  # mass, first and second moments scale together
        bodies[knee] = shank
        joints[abad] = JointParams(0.20, 0.03, 0.0036)
        joints[hip] = JointParams(0.22, 0.04, 0.0040)
        joints[knee] = JointParams(0.44, 0.02, 0.0170)
    return Params(bodies, joints, {}, {"source": "test truth"})


def gait_stance(t: float | np.ndarray) -> np.ndarray:
    """Planned stance per leg (FL, BL, FR, BR), for a time or an array of times."""
    phase = ((np.asarray(t)[..., None] - GAIT_SHIFT_S) / PERIOD_S + np.asarray(OFFSETS)) % 1.0
    return phase < DUTY


def _min_jerk(s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """10s³ − 15s⁴ + 6s⁵ and its first two derivatives: at rest, unaccelerated, at both ends."""
    return (10 * s**3 - 15 * s**4 + 6 * s**5, 30 * s**2 * (1 - s) ** 2,
            60 * s * (1 - s) * (1 - 2 * s))


def reference(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Joint targets (n × 12, log convention) and their first two derivatives, analytically.

    The hip sweeps from h0 + A to h0 − A through stance and back through swing, each time on a
    minimum-jerk profile (at rest at lift-off and touchdown, as the paper's legs nearly are); in
    swing the knee bends by B·sin⁴(πs), which also starts and ends at rest; the abad sways,
    turning at lift-off and touchdown.
    """
    t = np.atleast_1d(np.asarray(t, dtype=float))
    w = 2 * np.pi / PERIOD_S
    amp, bend = 0.25, 0.6  # rad
    q, qd, qdd = (np.zeros((len(t), 12)) for _ in range(3))
    for leg in range(4):
        phi = (t - GAIT_SHIFT_S) / PERIOD_S + OFFSETS[leg]
        i = 3 * leg
        ph = 2 * np.pi * phi
        q[:, i], qd[:, i], qdd[:, i] = (0.05 * np.cos(ph), -0.05 * w * np.sin(ph),
                                        -0.05 * w * w * np.cos(ph))
        frac = phi % 1.0
        swing = frac >= DUTY
        span = np.where(swing, 1 - DUTY, DUTY) * PERIOD_S  # s
        s = np.where(swing, (frac - DUTY) / (1 - DUTY), frac / DUTY)
        m, md, mdd = _min_jerk(s)
        sign = np.where(swing, 1.0, -1.0)  # swing: −A → +A; stance: +A → −A
        q[:, i + 1] = NOMINAL[1] - sign * amp + sign * 2 * amp * m
        qd[:, i + 1] = sign * 2 * amp * md / span
        qdd[:, i + 1] = sign * 2 * amp * mdd / span**2
        ws = np.pi / span  # d(πs)/dt
        x = np.pi * s
        sn, cs = np.sin(x), np.cos(x)
        q[:, i + 2] = NOMINAL[2] + swing * bend * sn**4
        qd[:, i + 2] = swing * bend * 4 * sn**3 * cs * ws
        qdd[:, i + 2] = swing * bend * (12 * sn**2 * cs**2 - 4 * sn**4) * ws**2
    return q, qd, qdd


def load_profile(t: np.ndarray) -> np.ndarray:
    """Ground-like load per leg (n × 4) in [0, 1]: 1 through stance, 10 ms ramps at its ends."""
    phi = ((np.asarray(t)[:, None] - GAIT_SHIFT_S) / PERIOD_S + np.asarray(OFFSETS)) % 1.0
    ramp = np.minimum(phi * PERIOD_S, (DUTY - phi) * PERIOD_S) / 0.010
    return np.where(phi < DUTY, np.clip(ramp, 0.0, 1.0), 0.0)


def obstacle(t: np.ndarray) -> np.ndarray:
    """Obstacle-like torques (n × 12, log convention): on FL and FR in every other swing, a
    sin² bump of 100 ms starting 120 ms after lift-off (hip −1.5 Nm, knee +1.0 Nm: the hip
    axis is −y, so that is obstruction-positive on both)."""
    t = np.asarray(t, dtype=float)
    tau = np.zeros((len(t), 12))
    for leg in (0, 2):
        phi = (t - GAIT_SHIFT_S) / PERIOD_S + OFFSETS[leg]
        frac = phi % 1.0
        since = (frac - DUTY) * PERIOD_S  # s since this swing's lift-off
        u = (since - 0.120) / 0.100
        on = (frac >= DUTY) & (np.floor(phi) % 2 == 0) & (u > 0.0) & (u < 1.0)
        bump = np.where(on, np.sin(np.pi * u) ** 2, 0.0)
        tau[:, 3 * leg + 1] = -1.5 * bump
        tau[:, 3 * leg + 2] = 1.0 * bump
    return tau


@dataclass
class Sim:
    """A simulated run sampled at 500 Hz (log convention, Quad-SDK joint order)."""

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    effort: np.ndarray
    tau_ext: np.ndarray  # everything external: ground-like + obstacle
    tau_obstacle: np.ndarray
    r_ideal: np.ndarray  # dr/dt = K(τ_ext − r), integrated with the physics
    r_obstacle: np.ndarray  # the same filter of the obstacle torque alone
    stance: np.ndarray  # planned, per sample
    params: Params
    stance_force_n: float
    extras: dict = field(default_factory=dict)


@cache
def simulate(duration_s: float = 3.0, stance_force_n: float = 40.0,
             with_obstacle: bool = True) -> Sim:
    """Integrate the Spirit legs (true parameters) under the trot controller; see module doc."""
    prior = RobotModel.load("spirit")
    params = true_params(prior)
    robot = params.apply(prior)
    model, data = robot.model, robot.model.createData()
    vi = np.array([robot.v_index[n] for n in JOINT_NAMES])  # Quad-SDK order → pinocchio v
    feet = [model.getFrameId(robot.chain(leg).foot_frame) for leg in LEGS]
    c, d = params.friction(JOINT_NAMES)
    kp, kd = 80.0, 2.5
    n = round(duration_s * RATE_HZ)
    sub = round(1.0 / (RATE_HZ * SIM_DT))
    grid = np.arange(2 * n * sub + 1) * (SIM_DT / 2)  # every RK4 stage time
    q_des, qd_des, qdd_des = reference(grid)
    load = load_profile(grid)
    obs_all = obstacle(grid) if with_obstacle else np.zeros((len(grid), 12))

    def to_pin(x: np.ndarray) -> np.ndarray:
        out = np.zeros(model.nv)
        out[vi] = x
        return out

    def forces(j: int, q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray,
                                                                  np.ndarray]:
        """Motor torque, friction and ground-like torque (Quad-SDK order) at grid time j."""
        qp, vp = to_pin(q), to_pin(qd)
        gnd = np.zeros(model.nv)
        if load[j].any():
            pin.computeJointJacobians(model, data, qp)
            for leg in np.flatnonzero(load[j]):
                jac = pin.getFrameJacobian(model, data, feet[leg], pin.LOCAL_WORLD_ALIGNED)
                gnd += jac[2] * (stance_force_n * load[j, leg])  # J_zᵀ·F_z, F upward
        gnd = gnd[vi]
        ff = pin.rnea(model, data, qp, vp, to_pin(qdd_des[j]))[vi]
        motor = ff - gnd + kp * (q_des[j] - q) + kd * (qd_des[j] - qd)
        return motor, -c * np.sign(qd) - d * qd, gnd

    def deriv(j: int, x: np.ndarray) -> np.ndarray:
        q, qd, r, r_obs = x[:12], x[12:24], x[24:36], x[36:]
        motor, fric, gnd = forces(j, q, qd)
        ext = gnd + obs_all[j]
        qdd = pin.aba(model, data, to_pin(q), to_pin(qd), to_pin(motor + fric + ext))[vi]
        return np.concatenate([qd, qdd, K_O * (ext - r), K_O * (obs_all[j] - r_obs)])

    x = np.concatenate([q_des[0], qd_des[0], np.zeros(24)])
    rows = {k: np.zeros((n, 12)) for k in ("q", "qd", "effort", "ext", "obs", "r", "r_obs")}
    for k in range(n):
        j = 2 * sub * k
        motor, _, gnd = forces(j, x[:12], x[12:24])
        rows["q"][k], rows["qd"][k] = x[:12], x[12:24]
        rows["r"][k], rows["r_obs"][k] = x[24:36], x[36:]
        rows["effort"][k], rows["ext"][k], rows["obs"][k] = motor, gnd + obs_all[j], obs_all[j]
        for _ in range(sub):
            k1 = deriv(j, x)
            k2 = deriv(j + 1, x + SIM_DT / 2 * k1)
            k3 = deriv(j + 1, x + SIM_DT / 2 * k2)
            k4 = deriv(j + 2, x + SIM_DT * k3)
            x = x + SIM_DT / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            j += 2
    ts = np.arange(n) / RATE_HZ
    return Sim(ts, rows["q"], rows["qd"], rows["effort"], rows["ext"], rows["obs"], rows["r"],
               rows["r_obs"], gait_stance(ts), params, stance_force_n)


# ------------------------------------------------------------ the naive reference estimator
def naive_quad_sdk(t_ns: np.ndarray, q: np.ndarray, qd: np.ndarray, effort: np.ndarray,
                   plan_ns: np.ndarray, plan: np.ndarray, ticks_ns: np.ndarray,
                   factor: np.ndarray, window_ns: int = 30_000_000) -> np.ndarray:
    """DOMAIN.md §3 in its own words, one tick at a time, with per-tick pinocchio calls.

    At each 250 Hz tick: the latest joint sample and the latest planned contact; observer
    q = dirs·q; τ = k·dirs·effort + f·s + v·q̇ with s = +1 if q̇ > 0 else −1 (DOMAIN §3a);
    r_new = K(p − p̂); p̂ += (τ − β + r_old)/250; a leg in planned contact sets t_up = tick, and
    a leg out of contact with tick − t_up < 30 ms has p̂ = r = 0 (t_up starts at 0). Starts from
    p̂ = r = 0.
    """
    robot = RobotModel.load("spirit")  # the robot's estimator uses its URDF prior
    model, data = robot.model, robot.model.createData()
    vi = np.array([robot.v_index[n] for n in JOINT_NAMES])
    f, v = np.tile(QUAD_SDK_FRICTION_F, 4), np.tile(QUAD_SDK_FRICTION_V, 4)
    p_hat, r_old = np.zeros(12), np.zeros(12)
    t_up = np.zeros(4, dtype=np.int64)
    out = np.zeros((len(ticks_ns), 12))
    for k, tick in enumerate(ticks_ns):
        i = int(np.flatnonzero(t_ns <= tick)[-1])
        j = int(np.flatnonzero(plan_ns <= tick)[-1])
        stance = plan[j]
        t_up[stance] = tick
        qo, qdo = DIRS * q[i], DIRS * qd[i]
        qp, vp = np.zeros(12), np.zeros(12)
        qp[vi], vp[vi] = DIRS * qo, DIRS * qdo  # back to the URDF's convention for pinocchio
        mass = pin.crba(model, data, qp)
        mass = np.triu(mass) + np.triu(mass, 1).T
        cor = pin.computeCoriolisMatrix(model, data, qp, vp)
        grav = pin.computeGeneralizedGravity(model, data, qp)
        d = np.diag(DIRS)
        m_o = d @ mass[np.ix_(vi, vi)] @ d  # M, C, G in the observer's convention
        c_o = d @ cor[np.ix_(vi, vi)] @ d
        g_o = d @ grav[vi]
        p = m_o @ qdo
        beta = g_o - c_o.T @ qdo
        tau = factor * DIRS * effort[i] + f * np.where(qdo > 0, 1.0, -1.0) + v * qdo
        r_new = K_O * (p - p_hat)
        p_hat = p_hat + (tau - beta + r_old) / 250.0
        for leg in range(4):
            if not stance[leg] and tick - t_up[leg] < window_ns:
                r_new[3 * leg : 3 * leg + 3] = 0.0
                p_hat[3 * leg : 3 * leg + 3] = 0.0
        r_old = r_new
        out[k] = r_new
    return out


def write_sim_log(path: Path, sim: Sim, *, factor: np.ndarray | None = None,
                  noise: tuple[float, float] = (0.0, 0.0), seed: int = 1,
                  fmt: str = "bag", tick_offset_ns: int = 1_000_000,
                  plan_offset_ns: int = 500_000, reference_estimator: bool = True) -> dict:
    """Write a Quad-SDK log of the simulation: joints at 500 Hz (with velocity and effort noise
    σ = `noise`), planned contact on control/grfs (stamps offset from the joints'), the naive
    estimator on body_force/joint_torques at 250 Hz (ticks offset from the joints'), and the
    truth topics (obstacle torques and contact, the true parameters and the estimator's
    torque factor). Returns what was written."""
    rng = np.random.default_rng(seed)
    n = len(sim.t)
    t_ns = START_NS + np.round(sim.t * 1e9).astype(np.int64)
    qd = sim.qd + rng.normal(0.0, noise[0], sim.qd.shape)
    effort = sim.effort + rng.normal(0.0, noise[1], sim.effort.shape)
    plan_ns = t_ns + plan_offset_ns
    plan = gait_stance((plan_ns - START_NS) * 1e-9)
    ticks_ns = t_ns[::2] + tick_offset_ns
    factor = np.tile([0.546, 0.546, 1.092], 4) if factor is None else factor
    est = (naive_quad_sdk(t_ns, sim.q, qd, effort, plan_ns, plan, ticks_ns, factor)
           if reference_estimator else None)
    truth = {"params": sim.params.to_dict(), "observer": {"torque_factor": factor[:3].tolist()}}
    contact = np.abs(sim.tau_obstacle).reshape(n, 4, 3).max(axis=2) > 0
    with LogWriter(path, fmt) as w:
        b = Builders(w.store)
        ns = "/robot_1/"
        top = {k: w.topic(ns + TOPICS[k], ty) for k, ty in (
            ("ground_truth", "quad_msgs/msg/RobotState"),
            ("control_grfs", "quad_msgs/msg/GRFArray"),
            ("body_force", "quad_msgs/msg/BodyForceEstimate"),
            ("truth_tau_ext", "sensor_msgs/msg/JointState"),
            ("truth_contact", "quad_msgs/msg/GRFArray"),
            ("truth_params", "std_msgs/msg/String"))}
        w.write(top["truth_params"], int(t_ns[0]), b.string(json.dumps(truth)))
        for k in range(n):
            s = int(t_ns[k])
            w.write(top["ground_truth"], s, b.robot_state(s, JOINT_NAMES, sim.q[k], qd[k],
                                                          effort[k]))
            w.write(top["control_grfs"], int(plan_ns[k]), b.grf_array(int(plan_ns[k]), plan[k]))
            w.write(top["truth_tau_ext"], s, b.joint_state(s, JOINT_NAMES, np.zeros(12),
                                                           np.zeros(12), sim.tau_obstacle[k]))
            w.write(top["truth_contact"], s, b.grf_array(s, contact[k]))
        if est is not None:
            for k, s in enumerate(ticks_ns.tolist()):
                w.write(top["body_force"], s, b.body_force_estimate(s, est[k]))
    return {"t_ns": t_ns, "qd": qd, "effort": effort, "ticks_ns": ticks_ns, "estimate": est,
            "plan_ns": plan_ns, "plan": plan}


# ----------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def sim() -> Sim:
    return simulate()


@pytest.fixture(scope="module")
def faithful_log(tmp_path_factory: pytest.TempPathFactory, sim: Sim) -> tuple[Path, dict]:
    """Noisy sensors, and a torque factor of 1 recorded in truth_params (not Quad-SDK's)."""
    path = tmp_path_factory.mktemp("faithful") / "walk.bag"
    written = write_sim_log(path, sim, factor=np.ones(12), noise=(0.02, 0.05))
    return path, written


# --------------------------------------------------------------------------------- tests
def test_simulation_is_physical(sim: Sim) -> None:
    # The simulation's own consistency: the RK4 momentum change matches the impulse of all
    # torques (a check of the plant that everything below relies on), and tracking is tight.
    robot = sim.params.apply(RobotModel.load("spirit"))
    q_des = reference(sim.t)[0]
    assert np.abs(sim.q - q_des).max() < 0.05  # rad: the controller tracks the trot
    assert sim.stance.any(axis=0).all() and (~sim.stance).any(axis=0).all()
    leg = slice(3, 6)  # BL: a stance torque of tens of Nm at the hip and knee
    assert np.abs(sim.tau_ext[sim.stance[:, 1]][:, leg]).max() > 5.0
    assert robot.nv == 12


def test_quad_sdk_preset_matches_a_naive_tick_by_tick_estimator(faithful_log) -> None:
    path, written = faithful_log
    log = ingest(path)
    # the reference estimator runs on the URDF prior, so the replay is told the model (the
    # preset's default is the robot estimator's own leg model, tested in test_quadsdk_replay)
    res = replay(log, "spirit", preset="quad-sdk", policies=["swing", "none", "match"])
    est = res.estimate
    assert est.grid == "ticks:logged"
    assert est.config.dynamics == "model"
    # The factor is fitted to the logged estimates (made with 1.0, not Quad-SDK's 0.546/1.092);
    # the fit is a closed form on the same recursion, exact to rounding.
    assert res.torque_factor_source.startswith("auto")
    np.testing.assert_allclose(est.config.torque_factor, np.ones(12), rtol=0, atol=1e-9)
    ref = written["estimate"]
    err = est.tau_ext["swing"] - ref
    rms = np.sqrt(np.mean(err**2, axis=0))
    # Both compute the same floating-point recursion from the same logged numbers; the only
    # differences are summation order (batch pass vs pinocchio, ~1e-15 relative). Issue: 1e-3.
    assert rms.max() < 1e-9, rms
    assert np.abs(err).max() < 1e-8
    # and the JSON comparison says so, per joint, after its warm-up
    vs = res.vs_logged["policies"]["swing"]
    assert max(v["rms"] for v in vs.values()) < 1e-9
    assert res.vs_logged["aligned"] == "same ticks"
    # the other policies are different observers: they must not match the robot's
    assert min(v["rms"] for v in res.vs_logged["policies"]["none"].values()) > 1e-3
    # the re-zeroing is visible: zeros on the ticks less than 30 ms after the last stance tick
    # (7 at 250 Hz), and the update resumes on the 8th
    lo = res.phases.legs["FL"].lift_off_s[0]
    t_up = est.t[est.t < lo - 1e-9][-1]
    window = (est.t > t_up + 1e-9) & (est.t < t_up + 0.030 - 1e-9)
    assert window.sum() == 7 and not est.tau_ext["swing"][window][:, :3].any()
    assert est.tau_ext["swing"][np.flatnonzero(window)[-1] + 1, :3].any()


@pytest.fixture(scope="module")
def clean_log(tmp_path_factory: pytest.TempPathFactory, sim: Sim) -> Path:
    path = tmp_path_factory.mktemp("clean") / "walk.bag"
    write_sim_log(path, sim, reference_estimator=False)
    return path


def _first_order(x: np.ndarray, dt: float) -> np.ndarray:
    """The observer's ideal filter r' = K(x − r) of a white sequence, zero-order hold."""
    from scipy.signal import lfilter

    a = np.exp(-K_O * dt)
    return lfilter([1.0 - a], [1.0, -a], x, axis=0)


def _swing_rms(est, reference: np.ndarray, policy: str, after_s: float = 0.3) -> np.ndarray:
    """Per-joint RMS of (estimate in log convention − reference) over swing samples."""
    swing = np.repeat(np.column_stack([~est.stance[leg] for leg in LEGS]), 3, axis=1)
    mask = swing & (est.t >= after_s)[:, None]
    err = est.tau_ext[policy] * est.config.signs - reference
    return np.sqrt(np.array([np.mean(err[mask[:, j], j] ** 2) for j in range(12)]))


def test_exact_recovers_the_external_torque_with_true_parameters(sim, clean_log,
                                                                 faithful_log) -> None:
    # The truth: the observer's own first-order filter of the obstacle torque, integrated with
    # the physics (RK4 stages). In swing the ground-like load is zero, so after `match` resets
    # p̂ = p at lift-off, r must follow exactly that filter.
    clean = replay(ingest(clean_log), params="truth", policies=["match"])
    e0 = _swing_rms(clean.estimate, sim.r_obstacle, "match")
    # Without noise the error is the discretisation: Coulomb friction switches sign inside a
    # 2 ms sample interval (an impulse ≤ c·Δt, i.e. ≤ K·c·Δt = 0.022 Nm on the knee, decaying
    # in 40 ms) and the piecewise-linear input between samples.
    assert e0.max() < 0.015, e0
    noisy_path, written = faithful_log
    noisy = replay(ingest(noisy_path), params="truth", policies=["match"])
    e1 = _swing_rms(noisy.estimate, sim.r_obstacle, "match")
    # Predicted from the injected noise (σ_q̇ = 0.02 rad/s, σ_effort = 0.05 Nm), computed here
    # with pinocchio, not with the replay: r = K(p − p̂) passes K·M·δq̇ straight through, the
    # filter passes σ_τ²·KΔt/2 of the effort noise, and the Coulomb compensation of the noisy
    # velocity injects c·(sign(q̇ + δ) − sign(q̇)), which the filter smooths (from lift-off on:
    # `match` restarts it there, so what went in during stance does not count).
    robot = sim.params.apply(RobotModel.load("spirit"))
    model, data = robot.model, robot.model.createData()
    vi = np.array([robot.v_index[n] for n in JOINT_NAMES])
    swing = ~np.repeat(sim.stance, 3, axis=1)
    m2, count = np.zeros(12), np.zeros(12)
    for k in range(150, len(sim.t), 3):
        qp = np.zeros(12)
        qp[vi] = sim.q[k]
        mass = pin.crba(model, data, qp)
        mass = (np.triu(mass) + np.triu(mass, 1).T)[np.ix_(vi, vi)]
        m2 += swing[k] * (mass**2).sum(axis=1)
        count += swing[k]
    dt = 1.0 / RATE_HZ
    white = np.sqrt(K_O**2 * (m2 / count) * 0.02**2 + 0.05**2 * K_O * dt / 2)
    c = np.array([sim.params.joints[j].c for j in JOINT_NAMES])
    fric = _first_order(swing * c * (np.sign(written["qd"]) - np.sign(sim.qd)), dt)
    mask = swing & (sim.t >= 0.3)[:, None]
    fric_rms = np.sqrt(np.array([np.mean(fric[mask[:, j], j] ** 2) for j in range(12)]))
    # The white part is certain (a lower bound). The friction part assumes the noise-free sign
    # was right, which near zero velocity it is not either (the clean error e0 already holds
    # most of it): an upper bound.
    upper = np.sqrt(e0**2 + white**2 + fric_rms**2)
    assert np.all(e1 < 1.3 * upper), (e1, upper)
    assert np.all(e1 > 0.8 * white), (e1, white)  # the injected noise is really there
    # With the URDF prior instead (lighter shanks, no friction compensation), the error is
    # an order of magnitude larger, and the JSON reports it per joint.
    prior = replay(ingest(clean_log), policies=["match"])
    e_prior = _swing_rms(prior.estimate, sim.r_obstacle, "match")
    assert np.all(e_prior > 5 * e0) and e_prior.min() > 0.1, (e_prior, e0)
    for joint in JOINT_NAMES:
        assert (prior.vs_truth["policies"]["match"][joint]["swing_rms"]
                > clean.vs_truth["policies"]["match"][joint]["swing_rms"])
    assert clean.vs_truth["convention"].startswith("observer")
    # the JSON's filtered comparison (its own filter of the logged 500 Hz truth, after its
    # warm-up) agrees with the one against the physics-integrated filter above
    filtered = np.array([clean.vs_truth["policies"]["match"][j]["swing_rms_filtered"]
                         for j in JOINT_NAMES])
    np.testing.assert_allclose(filtered, e0, atol=0.005)
    assert all(prior.vs_truth["policies"]["match"][j]["swing_rms_filtered"] > 0.1
               for j in JOINT_NAMES)


@pytest.fixture(scope="module")
def walking_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Fig. 6: 65 N per stance foot (13.3 kg on two feet), noisy sensors, no obstacle."""
    walk = simulate(stance_force_n=65.0, with_obstacle=False)
    path = tmp_path_factory.mktemp("walking") / "walk.bag"
    write_sim_log(path, walk, factor=np.ones(12), noise=(0.02, 0.05), reference_estimator=False)
    return path


def test_fig6_swing_rezeroing_cuts_the_early_swing_bias(walking_log) -> None:
    log = ingest(walking_log)
    res = replay(log, params="truth")
    bias = res.early_swing_bias
    assert bias["basis"].startswith("swings that truth_contact")
    assert bias["swings"] >= 16  # 3 s of a 0.54 s trot: about 5 swings per leg
    b = bias["policies"]
    # Without re-zeroing the stance torque (up to 12 Nm) decays through the filter into early
    # swing: e^{−Kt} averaged over 30–130 ms is 0.17 of it. With it, what is left is K·p at the
    # end of the window, decaying, plus noise.
    assert b["none"] > 0.5
    assert b["none"] >= 5 * b["swing"], b
    assert b["match"] < b["swing"]  # p̂ = p leaves no transient at all
    # The robot's own estimator (its URDF prior, factor 1, its friction model) also gains.
    robot = replay(log, preset="quad-sdk")
    rb = robot.early_swing_bias["policies"]
    assert rb["none"] > 3 * rb["swing"], rb


# ------------------------------------------------------------------------- known answers
def two_link_urdf(path: Path) -> Path:
    """The ext_observer plant (README of thirdparty/ext_observer): a planar 2-link arm, m = 1 kg,
    l = 0.5 m, COM at 0.25 m, I1 = 0.3 and I2 = 0.2 kg·m² about the COM, angles from the x axis.

    Its plane is the world's x–z plane turned so that gravity, pinocchio's −z, is the arm's
    −y: the first joint's frame is rotated +90° about x, so its z axis (the joint axis) is the
    world's −y and its y axis the world's +z.
    """
    link = ('<link name="{n}"><inertial><origin xyz="0.25 0 0"/><mass value="1.0"/>'
            '<inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="{i}"/></inertial></link>')
    path.write_text("\n".join([
        '<robot name="twolink">', '<link name="base"/>',
        link.format(n="link1", i=0.3), link.format(n="link2", i=0.2),
        '<joint name="joint1" type="revolute"><parent link="base"/><child link="link1"/>'
        '<origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>'
        '<limit lower="-10" upper="10" effort="100" velocity="100"/></joint>',
        '<joint name="joint2" type="revolute"><parent link="link1"/><child link="link2"/>'
        '<origin xyz="0.5 0 0"/><axis xyz="0 0 1"/>'
        '<limit lower="-10" upper="10" effort="100" velocity="100"/></joint>',
        '</robot>']))
    return path


def test_two_link_urdf_against_the_textbook_model(tmp_path: Path) -> None:
    # The standard planar 2-link equations (Spong, ch. 7) with gravity along −y.
    robot = RobotModel.load(two_link_urdf(tmp_path / "twolink.urdf"))
    m, l1, lc, i1, i2, g = 1.0, 0.5, 0.25, 0.3, 0.2, 9.81
    rng = np.random.default_rng(3)
    from mboreplay.dynamics import BatchDynamics

    qs, vs = rng.uniform(-3, 3, (50, 2)), rng.uniform(-3, 3, (50, 2))
    p, beta = BatchDynamics(robot).momentum_beta(qs, vs)
    for (q1, q2), v, pk, bk in zip(qs, vs, p, beta, strict=True):
        c2 = np.cos(q2)
        mass = np.array([[m * lc**2 + m * (l1**2 + lc**2 + 2 * l1 * lc * c2) + i1 + i2,
                          m * (lc**2 + l1 * lc * c2) + i2],
                         [m * (lc**2 + l1 * lc * c2) + i2, m * lc**2 + i2]])
        grav = np.array([(m * lc + m * l1) * g * np.cos(q1) + m * lc * g * np.cos(q1 + q2),
                         m * lc * g * np.cos(q1 + q2)])
        h = -m * l1 * lc * np.sin(q2)  # Christoffel form: C = [[h q̇2, h(q̇1 + q̇2)], [−h q̇1, 0]]
        cor = np.array([[h * v[1], h * (v[0] + v[1])], [-h * v[0], 0.0]])
        np.testing.assert_allclose(robot.mass_matrix(np.array([q1, q2])), mass, atol=1e-12)
        np.testing.assert_allclose(robot.gravity(np.array([q1, q2])), grav, atol=1e-12)
        np.testing.assert_allclose(pk, mass @ v, atol=1e-12)
        np.testing.assert_allclose(bk, grav - cor.T @ v, atol=1e-12)
    # first row of the fixture: q = 0, effort = G(0) = (9.81, 2.4525)
    np.testing.assert_allclose(robot.gravity(np.zeros(2)), [9.81, 2.4525], atol=1e-12)


def test_known_answer_ext_observer_fixture(thirdparty: Path, tmp_path: Path) -> None:
    csv = thirdparty / "ext_observer" / "input.csv"
    if not csv.is_file():
        pytest.skip(f"{csv} is absent")
    profile = tmp_path / "twolink.toml"
    profile.write_text("\n".join([
        "[profile]", 'base = "csv"', "[csv]", "header = false", 'time = "t"',
        'columns = ["t", "q1", "q2", "qd1", "qd2", "tau1", "tau2"]',
        "[csv.joints.joint1]", 'position = "q1"', 'velocity = "qd1"', 'effort = "tau1"',
        "[csv.joints.joint2]", 'position = "q2"', 'velocity = "qd2"', 'effort = "tau2"']))
    log = ingest(csv, profile)
    res = replay(log, two_link_urdf(tmp_path / "twolink.urdf"))
    assert res.estimate.config.policies == ("none",) and res.phases is None
    t, tau = res.estimate.t, res.estimate.tau_ext["none"]
    settle = 8.0 / K_O  # e^{-8} = 3e-4 of a step is left after 0.32 s
    on = (t > 1.0 + settle) & (t < 2.0)
    off = ((t > settle) & (t < 1.0)) | (t > 2.0 + settle)
    # the README's answer: +0.5 Nm on both joints for 1 s < t < 2 s, 0 elsewhere; 2 % of it
    assert np.abs(tau[on] - 0.5).max() < 0.01, np.abs(tau[on] - 0.5).max(axis=0)
    assert np.abs(tau[off]).max() < 0.01, np.abs(tau[off]).max(axis=0)


def _one_link(path: Path) -> RobotModel:
    path.write_text(
        '<robot name="onelink"><link name="base"/><link name="arm"><inertial>'
        '<origin xyz="0.2 0 0"/><mass value="1.0"/>'
        '<inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.05"/></inertial></link>'
        '<joint name="j1" type="continuous"><parent link="base"/><child link="arm"/>'
        '<axis xyz="0 0 1"/></joint></robot>')
    return RobotModel.load(path)


def test_exact_discretisation_on_irregular_samples(tmp_path: Path) -> None:
    # A link turning about the vertical (no gravity torque, M = I constant, β = 0), pushed by
    # τ_ext = 1 Nm from t0 on with no motor torque: p = (t − t0)⁺, and the observer's answer
    # is r = 1 − e^{−K(t − t0)}. Samples jitter by ±30 %; the input is exactly piecewise
    # linear, which the exact discretisation integrates without error.
    robot = _one_link(tmp_path / "one.urdf")
    inertia = 0.05 + 1.0 * 0.2**2
    rng = np.random.default_rng(1)
    t = np.concatenate([[0.0], np.cumsum(0.002 * (1 + 0.3 * rng.uniform(-1, 1, 3000)))])
    t0 = t[1200]
    p = np.maximum(t - t0, 0.0)
    log = JointLog(t, 0, ("j1",), np.zeros((len(t), 1)), (p / inertia)[:, None],
                   np.zeros((len(t), 1)), {}, LogMeta())
    cfg = make_config("exact", ("j1",), {}, policies=("none",))
    est = observe(log, robot, cfg)
    truth = np.where(t > t0, 1 - np.exp(-K_O * (t - t0)), 0.0)
    np.testing.assert_allclose(est.tau_ext["none"][:, 0], truth, atol=1e-10)
    # a gain per joint, and the step response's time constant: 63 % at t0 + 1/K
    fast = observe(log, robot, make_config("exact", ("j1",), {}, policies=("none",), gain=50.0))
    k = np.searchsorted(t, t0 + 1 / 50.0)
    assert fast.tau_ext["none"][k, 0] == pytest.approx(1 - np.exp(-50.0 * (t[k] - t0)), abs=1e-10)


def test_never_integrates_across_a_gap(clean_log) -> None:
    full = ingest(clean_log)
    keep = np.r_[0:600, 700:len(full.t)]  # 0.2 s of joint samples missing
    cut = JointLog(full.t[keep], full.start_ns, full.joints, full.q[keep], full.qd[keep],
                   full.tau[keep], full.streams, replace(full.meta, gaps=[]))
    res = replay(cut, params="truth", policies=["none", "match"])
    est = res.estimate
    assert len(est.gaps) == 1 and est.gaps[0] == pytest.approx((full.t[599], full.t[700]))
    assert est.restarts.tolist() == [0, 600]
    # after the gap the observer is exactly a fresh one started there (p̂ = p: r = 0)
    tail = JointLog(full.t[700:] - 0.0, full.start_ns, full.joints, full.q[700:], full.qd[700:],
                    full.tau[700:], full.streams, replace(full.meta, gaps=[]))
    fresh = replay(tail, params="truth", policies=["none", "match"]).estimate
    for pol in ("none", "match"):
        np.testing.assert_allclose(est.tau_ext[pol][600:], fresh.tau_ext[pol], atol=1e-9)
        assert not est.tau_ext[pol][600].any()
    # meta.gaps alone also restarts it, even where dt looks regular
    marked = JointLog(full.t, full.start_ns, full.joints, full.q, full.qd, full.tau,
                      full.streams, replace(full.meta, gaps=[(full.t[999], full.t[1000])]))
    again = replay(marked, params="truth", policies=["none"]).estimate
    assert again.restarts.tolist() == [0, 1000] and not again.tau_ext["none"][1000].any()
    assert any("gaps" in w for w in res.warnings)


def test_reset_policies_do_what_they_say(clean_log, sim: Sim) -> None:
    log = ingest(clean_log)
    res = replay(log, params="truth")
    est = res.estimate
    robot = sim.params.apply(RobotModel.load("spirit"))
    model, data = robot.model, robot.model.createData()
    vi = [robot.v_index[n] for n in JOINT_NAMES]
    for leg_i, leg in enumerate(LEGS):
        cols = slice(3 * leg_i, 3 * leg_i + 3)
        for lo in res.phases.legs[leg].lift_off_s[:2]:
            k = int(np.searchsorted(est.t, lo - 1e-10))  # first sample at or after lift-off
            assert est.t[k] >= lo > est.t[k - 1]
            assert not est.tau_ext["match"][k, cols].any()  # p̂ = p: r = 0 at once
            assert est.tau_ext["none"][k, cols].any()
            end = int(np.searchsorted(est.t, lo + 0.030 - 1e-10))
            assert not est.tau_ext["swing"][k:end, cols].any()
            # the first point after the window restarts from p̂ = 0: r = K·p there
            qp, vp = np.zeros(12), np.zeros(12)
            qp[vi], vp[vi] = log.q[end], log.qd[end]
            mass = pin.crba(model, data, qp)
            mass = np.triu(mass) + np.triu(mass, 1).T
            p = DIRS * (mass @ vp)[vi]
            np.testing.assert_allclose(est.tau_ext["swing"][end, cols], K_O * p[cols], rtol=1e-9)


def test_chunk_boundaries_change_nothing(clean_log, monkeypatch: pytest.MonkeyPatch) -> None:
    from mboreplay.observer import run as observer_run

    log = ingest(clean_log)
    for preset in ("exact", "quad-sdk"):
        whole = replay(log, preset=preset, params="truth").estimate
        monkeypatch.setattr(observer_run, "CHUNK", 97)
        pieces = replay(log, preset=preset, params="truth").estimate
        monkeypatch.undo()
        for pol in whole.tau_ext:
            np.testing.assert_allclose(pieces.tau_ext[pol], whole.tau_ext[pol], atol=1e-9)


def test_options_and_errors(clean_log, tmp_path: Path) -> None:
    log = ingest(clean_log)
    legs = RobotModel.load("spirit").legs
    cfg = make_config("exact", log.joints, legs, gain=[20, 25, 30], signs=[1, -1, 1])
    assert cfg.gain[:3].tolist() == [20, 25, 30] and cfg.signs[3:6].tolist() == [1, -1, 1]
    assert make_config("exact", log.joints, legs).signs.tolist() == [1.0] * 12
    qsdk = make_config("quad-sdk", log.joints, legs)
    assert qsdk.rate_hz == 250.0 and qsdk.torque_factor[:3].tolist() == [0.546, 0.546, 1.092]
    with pytest.raises(ConfigError, match="reset policy"):
        make_config("exact", log.joints, legs, policies=["always"])
    with pytest.raises(ConfigError, match="K_O must be positive"):
        make_config("exact", log.joints, legs, gain=-1)
    with pytest.raises(ConfigError, match="give 1, 12"):
        make_config("exact", log.joints, legs, gain=[1, 2])
    arm = _one_link(tmp_path / "one.urdf")
    one = JointLog(log.t[:100], 0, ("j1",), log.q[:100, :1], log.qd[:100, :1],
                   log.tau[:100, :1], {}, LogMeta())
    with pytest.raises(ConfigError, match="quad-sdk needs legs"):
        make_config("quad-sdk", ("j1",), arm.legs)
    with pytest.raises(ObserverError, match="--reset none"):
        observe(one, arm, make_config("exact", ("j1",), {}, policies=("none", "swing")))
    # the sign vector flips exactly the hip columns
    flipped = replay(log, params="truth", policies=["none"], signs=[1, -1, 1]).estimate
    plain = replay(log, params="truth", policies=["none"], signs=1).estimate
    np.testing.assert_allclose(flipped.tau_ext["none"], plain.tau_ext["none"] * DIRS,
                               atol=1e-12)


# ------------------------------------------------- the vectorised replay vs per-sample loops
def _loop_log(n: int, seed: int, jitter: float, gap_at: int | None) -> JointLog:
    """Smooth joint motion with random efforts, planned contact at 333 Hz (stamps between
    joint samples), optionally jittered sampling and a 50 ms gap."""
    rng = np.random.default_rng(seed)
    dt = np.full(n, 0.002) * (1 + jitter * rng.uniform(-1, 1, n))
    t = np.cumsum(dt) - dt[0]
    if gap_at is not None:
        t[gap_at:] += 0.05
    w = np.linspace(1, 3, 12)
    q = 0.5 * np.sin(t[:, None] * w + np.arange(12)) + np.tile(NOMINAL, 4)
    qd = 0.5 * np.cos(t[:, None] * w + np.arange(12)) * w
    tc = np.arange(0, t[-1], 1 / 333.0) + 0.0007
    contact = ((tc[:, None] / PERIOD_S + np.asarray(OFFSETS)) % 1.0) < DUTY
    return JointLog(t, 0, JOINT_NAMES, q, qd, rng.normal(0, 1, (n, 12)),
                    {"contact_plan": Stream(tc, {"contact": contact}, LEGS)}, LogMeta())


def _windows(ph, leg: str, grid: np.ndarray, window_s: float,
             from_last_stance_tick: bool = False) -> list[tuple[int, int]]:
    """[first point at or after lift-off, first at or after min(start + W, touchdown)).

    The window starts at the lift-off, or at the grid point before it (Quad-SDK's t_up; none
    for a lift-off at the first point).
    """
    legp = ph.legs[leg]
    out = []
    for lo in legp.lift_off_s:
        g0 = int(np.searchsorted(grid, lo - 1e-10))
        if from_last_stance_tick and g0 == 0:
            continue
        start = grid[g0 - 1] if from_last_stance_tick else lo
        later = legp.touchdown_s[legp.touchdown_s > lo]
        end = min(start + window_s, later[0] if len(later) else np.inf)
        out.append((g0, int(np.searchsorted(grid, end - 1e-10))))
    return out


@pytest.mark.parametrize(("gain", "chunk"), [([20.0, 25.0, 30.0], 777), (500.0, 4000)])
def test_exact_preset_equals_a_per_sample_loop(gain, chunk, monkeypatch) -> None:
    # The same exact discretisation written as a plain loop over samples, with every policy's
    # resets applied where the module docstring says, across a gap and chunk boundaries. The
    # second case (K·span > 600 in a chunk) takes the direct-exponential path.
    from mboreplay.dynamics import BatchDynamics
    from mboreplay.observer import run as observer_run

    monkeypatch.setattr(observer_run, "CHUNK", chunk)
    log = _loop_log(5000, 0, 0.2, 3000)
    robot = RobotModel.load("spirit")
    ph = detect_phases(log, robot, "plan")
    cfg = make_config("exact", JOINT_NAMES, robot.legs, quad_sdk_signs=True, gain=gain)
    est = observe(log, robot, cfg, ph)
    dyn = BatchDynamics(robot, [robot.v_index[j] for j in JOINT_NAMES])
    p, beta = dyn.momentum_beta(log.q, log.qd)
    p, beta = p * DIRS, beta * DIRS
    k = cfg.gain
    w = log.tau * DIRS - beta + k * p
    t = log.t
    for pol in cfg.policies:
        x = p[0].copy()
        ref = [k * (p[0] - x)]
        zero = np.zeros((len(t), 12), dtype=bool)
        restart_zero = np.zeros((len(t), 12), dtype=bool)
        match = np.zeros((len(t), 12), dtype=bool)
        for li, leg in enumerate(LEGS):
            cols = slice(3 * li, 3 * li + 3)
            for g0, g1 in _windows(ph, leg, t, 0.030):
                if pol == "swing":
                    zero[g0:g1, cols] = True
                    if g1 < len(t):
                        restart_zero[g1, cols] = True
                if pol == "match" and g0 < len(t):
                    match[g0, cols] = True
        for i in range(1, len(t)):
            d = t[i] - t[i - 1]
            a = np.exp(-k * d)
            b0, b1 = (1 - a) / k, (k * d - 1 + a) / (k * k * d)
            x = a * x + (b0 - b1) * w[i - 1] + b1 * w[i]
            if i == 3000:  # after the gap: p̂ = p
                x = p[i].copy()
            x = np.where(match[i], p[i], np.where(restart_zero[i], 0.0, x))
            ref.append(np.where(zero[i], 0.0, k * (p[i] - x)))
        ref = np.array(ref)
        np.testing.assert_allclose(est.tau_ext[pol], ref, atol=1e-10, err_msg=pol)
        assert np.abs(ref).max() > 1.0


@pytest.mark.parametrize("gain", [25.0, 100.0, 62.5])  # real, complex and double roots
def test_quad_sdk_preset_equals_a_tick_loop_on_a_uniform_grid(gain, monkeypatch) -> None:
    from mboreplay.dynamics import BatchDynamics
    from mboreplay.observer import run as observer_run

    monkeypatch.setattr(observer_run, "CHUNK", 1000)
    log = _loop_log(3000, 1, 0.0, None)
    robot = RobotModel.load("spirit")
    ph = detect_phases(log, robot, "plan")
    cfg = make_config("quad-sdk", JOINT_NAMES, robot.legs, gain=gain)
    est = observe(log, robot, cfg, ph, ticks="uniform")
    ticks = est.t
    np.testing.assert_allclose(ticks, log.t[0] + np.arange(len(ticks)) / 250.0)
    dyn = BatchDynamics(robot, [robot.v_index[j] for j in JOINT_NAMES])
    idx = np.searchsorted(log.t, ticks + 1e-10, side="right") - 1
    p, beta = dyn.momentum_beta(log.q[idx], log.qd[idx])
    p, beta, qdo = p * DIRS, beta * DIRS, log.qd[idx] * DIRS
    f, v = np.tile(QUAD_SDK_FRICTION_F, 4), np.tile(QUAD_SDK_FRICTION_V, 4)
    u = cfg.torque_factor * DIRS * log.tau[idx] + f * np.where(qdo > 0, 1, -1) + v * qdo - beta
    for pol in cfg.policies:
        zero = np.zeros((len(ticks), 12), dtype=bool)
        match = np.zeros((len(ticks), 12), dtype=bool)
        for li, leg in enumerate(LEGS):
            cols = slice(3 * li, 3 * li + 3)
            for g0, g1 in _windows(ph, leg, ticks, 0.030, from_last_stance_tick=True):
                if pol == "swing":
                    zero[g0:g1, cols] = True
                if pol == "match" and g0 < len(ticks):
                    match[g0, cols] = True
        # Quad-SDK computes nothing (r = 0) until a plan has arrived
        first_plan = int(np.searchsorted(ticks, log.streams["contact_plan"].t[0] - 1e-10))
        p_hat, r_old, ref = np.zeros(12), np.zeros(12), []
        for i in range(len(ticks)):
            if i < first_plan:
                ref.append(np.zeros(12))
                continue
            p_hat = np.where(match[i], p[i], p_hat)
            r_old = np.where(match[i], 0.0, r_old)
            r_new = gain * (p[i] - p_hat)
            p_hat = p_hat + (u[i] + r_old) / 250.0
            r_new = np.where(zero[i], 0.0, r_new)
            p_hat = np.where(zero[i], 0.0, p_hat)
            r_old = r_new
            ref.append(r_new)
        np.testing.assert_allclose(est.tau_ext[pol], np.array(ref), atol=1e-9, err_msg=pol)


def test_the_fast_median_is_numpys() -> None:
    # timegrid.median skips a full partition of long dt arrays; it must return np.median's
    # value exactly, including ties (jitter-free logs), outliers (gaps), NaN and even lengths.
    from mboreplay.timegrid import median

    rng = np.random.default_rng(5)
    cases = [np.full(70_000, 0.002), rng.integers(0, 3, 70_001).astype(float)]
    for n in (65_536, 100_001, 250_000):
        x = 0.002 * (1 + rng.uniform(-0.02, 0.02, n))
        x[rng.integers(0, n, 20)] = 5.0  # gaps
        cases += [x, np.sort(x), x[::-1].copy()]
    with_nan = cases[3].copy()
    with_nan[7] = np.nan
    cases += [with_nan, rng.standard_cauchy(80_000), np.arange(1000.0)]
    for x in cases:
        want = float(np.median(x))
        got = median(x)
        assert (np.isnan(want) and np.isnan(got)) or got == want, (len(x), got, want)

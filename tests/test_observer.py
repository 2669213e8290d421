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
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from identification.params import JointParams, Params
from mboreplay.errors import ConfigError
from mboreplay.ingest import ingest
from mboreplay.log import JointLog, Stream
from mboreplay.observer import (
    QUAD_SDK_FRICTION_F,
    QUAD_SDK_FRICTION_V,
    ObserverError,
    make_config,
    observe,
)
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


def gait_stance(t: float) -> np.ndarray:
    """Planned stance per leg (FL, BL, FR, BR)."""
    phase = ((t - GAIT_SHIFT_S) / PERIOD_S + np.asarray(OFFSETS)) % 1.0
    return phase < DUTY


def reference(t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Joint targets (12, log convention) and their first two derivatives, analytically.

    hip = h0 + A·cos 2πφ (at rest at lift-off and touchdown); in swing the knee bends by
    B·sin⁴(π s), which starts and ends with zero velocity and acceleration; abad sways.
    """
    w = 2 * np.pi / PERIOD_S
    q, qd, qdd = np.zeros(12), np.zeros(12), np.zeros(12)
    for leg in range(4):
        phi = (t - GAIT_SHIFT_S) / PERIOD_S + OFFSETS[leg]
        ph = 2 * np.pi * phi
        i = 3 * leg
        q[i], qd[i], qdd[i] = 0.05 * np.sin(ph), 0.05 * w * np.cos(ph), -0.05 * w * w * np.sin(ph)
        a = 0.25
        q[i + 1] = NOMINAL[1] + a * np.cos(ph)
        qd[i + 1] = -a * w * np.sin(ph)
        qdd[i + 1] = -a * w * w * np.cos(ph)
        frac = phi % 1.0
        q[i + 2] = NOMINAL[2]
        if frac >= DUTY:
            s = (frac - DUTY) / (1 - DUTY)
            ws = np.pi / ((1 - DUTY) * PERIOD_S)  # d(πs)/dt
            x = np.pi * s
            b = 0.6
            q[i + 2] += b * np.sin(x) ** 4
            qd[i + 2] = b * 4 * np.sin(x) ** 3 * np.cos(x) * ws
            qdd[i + 2] = b * (12 * np.sin(x) ** 2 * np.cos(x) ** 2 - 4 * np.sin(x) ** 4) * ws**2
    return q, qd, qdd


def load_profile(t: float, stance: np.ndarray) -> np.ndarray:
    """Ground-like load per leg in [0, 1]: 1 through stance, 10 ms ramps at its ends."""
    out = np.zeros(4)
    for leg in range(4):
        if not stance[leg]:
            continue
        phi = ((t - GAIT_SHIFT_S) / PERIOD_S + OFFSETS[leg]) % 1.0
        into = phi * PERIOD_S
        left = (DUTY - phi) * PERIOD_S
        out[leg] = min(1.0, into / 0.010, left / 0.010)
    return out


def obstacle(t: float, swing_lo: np.ndarray) -> np.ndarray:
    """Obstacle-like torques (12, log convention): on FL and FR in every other swing, a
    sin² bump of 100 ms starting 120 ms after lift-off (hip −1.5 Nm, knee +1.0 Nm: the hip
    axis is −y, so that is obstruction-positive on both)."""
    tau = np.zeros(12)
    for leg in (0, 2):
        lo = swing_lo[leg]
        if np.isnan(lo) or int(round((lo - GAIT_SHIFT_S) / PERIOD_S)) % 2:
            continue
        u = (t - lo - 0.120) / 0.100
        if 0.0 < u < 1.0:
            tau[3 * leg + 1 : 3 * leg + 3] = np.array([-1.5, 1.0]) * np.sin(np.pi * u) ** 2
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
    stance: np.ndarray  # planned, per sample
    params: Params
    stance_force_n: float
    extras: dict = field(default_factory=dict)


@cache
def simulate(duration_s: float = 3.0, stance_force_n: float = 40.0, seed: int = 0,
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

    def to_pin(x: np.ndarray) -> np.ndarray:
        out = np.zeros(model.nv)
        out[vi] = x
        return out

    def forces(t: float, q: np.ndarray, qd: np.ndarray, lo: np.ndarray
               ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Motor torque, friction, ground-like and obstacle torques (Quad-SDK order)."""
        stance = gait_stance(t)
        qp, vp = to_pin(q), to_pin(qd)
        load = load_profile(t, stance)
        gnd = np.zeros(model.nv)
        if load.any():
            pin.computeJointJacobians(model, data, qp)
            for leg in np.flatnonzero(load):
                jac = pin.getFrameJacobian(model, data, feet[leg], pin.LOCAL_WORLD_ALIGNED)
                gnd += jac[:3].T @ np.array([0.0, 0.0, stance_force_n * load[leg]])
        gnd = gnd[vi]
        obs = obstacle(t, lo) if with_obstacle else np.zeros(12)
        q_des, qd_des, qdd_des = reference(t)
        ff = pin.rnea(model, data, qp, vp, to_pin(qdd_des))[vi]
        motor = ff - gnd + kp * (q_des - q) + kd * (qd_des - qd)
        fric = -c * np.sign(qd) - d * qd
        return motor, fric, gnd, obs

    def deriv(t: float, x: np.ndarray, lo: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        q, qd, r = x[:12], x[12:24], x[24:]
        motor, fric, gnd, obs = forces(t, q, qd, lo)
        ext = gnd + obs
        qdd = pin.aba(model, data, to_pin(q), to_pin(qd), to_pin(motor + fric + ext))[vi]
        return np.concatenate([qd, qdd, K_O * (ext - r)]), ext

    q0, qd0, _ = reference(0.0)
    x = np.concatenate([q0, qd0, np.zeros(12)])
    n = round(duration_s * RATE_HZ)
    sub = round(1.0 / (RATE_HZ * SIM_DT))
    rows = {k: np.zeros((n, 12)) for k in ("q", "qd", "effort", "ext", "obs", "r")}
    stance_log = np.zeros((n, 4), dtype=bool)
    lo = np.full(4, np.nan)
    prev = gait_stance(0.0)
    for k in range(n):
        t = k / RATE_HZ
        motor, _, gnd, obs = forces(t, x[:12], x[12:24], lo)
        rows["q"][k], rows["qd"][k], rows["r"][k] = x[:12], x[12:24], x[24:]
        rows["effort"][k], rows["ext"][k], rows["obs"][k] = motor, gnd + obs, obs
        stance_log[k] = gait_stance(t)
        for _ in range(sub):
            t0 = t
            now = gait_stance(t0)
            for leg in range(4):  # lift-off times of the gait (for the obstacle schedule)
                if prev[leg] and not now[leg]:
                    lo[leg] = GAIT_SHIFT_S + round((t0 - GAIT_SHIFT_S) / (PERIOD_S * 0.5)) * (
                        PERIOD_S * 0.5)
                if now[leg]:
                    lo[leg] = np.nan
            prev = now
            k1, _ = deriv(t0, x, lo)
            k2, _ = deriv(t0 + SIM_DT / 2, x + SIM_DT / 2 * k1, lo)
            k3, _ = deriv(t0 + SIM_DT / 2, x + SIM_DT / 2 * k2, lo)
            k4, _ = deriv(t0 + SIM_DT, x + SIM_DT * k3, lo)
            x = x + SIM_DT / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            t = t0 + SIM_DT
    ts = np.arange(n) / RATE_HZ
    return Sim(ts, rows["q"], rows["qd"], rows["effort"], rows["ext"], rows["obs"], rows["r"],
               stance_log, params, stance_force_n)


# ------------------------------------------------------------ the naive reference estimator
def naive_quad_sdk(t_ns: np.ndarray, q: np.ndarray, qd: np.ndarray, effort: np.ndarray,
                   plan_ns: np.ndarray, plan: np.ndarray, ticks_ns: np.ndarray,
                   factor: np.ndarray, window_ns: int = 30_000_000) -> np.ndarray:
    """DOMAIN.md §3 in its own words, one tick at a time, with per-tick pinocchio calls.

    At each 250 Hz tick: the latest joint sample and the latest planned contact; observer
    q = dirs·q; τ = k·dirs·effort + f·sign(q̇) + v·q̇; r_new = K(p − p̂); p̂ += (τ − β + r_old)/250;
    for 30 ms after a planned lift-off (measured from the plan's own transition stamp), p̂ and r
    of that leg are set to 0. Starts from p̂ = r = 0.
    """
    robot = RobotModel.load("spirit")  # the robot's estimator uses its URDF prior
    model, data = robot.model, robot.model.createData()
    vi = np.array([robot.v_index[n] for n in JOINT_NAMES])
    f, v = np.tile(QUAD_SDK_FRICTION_F, 4), np.tile(QUAD_SDK_FRICTION_V, 4)
    p_hat, r_old = np.zeros(12), np.zeros(12)
    lift_ns = np.full(4, -(10**18), dtype=np.int64)
    was = None
    out = np.zeros((len(ticks_ns), 12))
    for k, tick in enumerate(ticks_ns):
        i = int(np.flatnonzero(t_ns <= tick)[-1])
        j = int(np.flatnonzero(plan_ns <= tick)[-1])
        stance = plan[j]
        if was is not None:
            for leg in range(4):
                if was[leg] and not stance[leg]:  # find the plan message where swing began
                    jj = j
                    while jj > 0 and not plan[jj - 1][leg]:
                        jj -= 1
                    lift_ns[leg] = plan_ns[jj]
        was = stance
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
        tau = factor * DIRS * effort[i] + f * np.sign(qdo) + v * qdo
        r_new = K_O * (p - p_hat)
        p_hat = p_hat + (tau - beta + r_old) / 250.0
        for leg in range(4):
            if not stance[leg] and tick - lift_ns[leg] < window_ns:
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
    plan = np.array([gait_stance((s - START_NS) * 1e-9) for s in plan_ns])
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
    q_des = np.array([reference(t)[0] for t in sim.t])
    assert np.abs(sim.q - q_des).max() < 0.05  # rad: the controller tracks the trot
    assert sim.stance.any(axis=0).all() and (~sim.stance).any(axis=0).all()
    leg = slice(3, 6)  # BL: a stance torque of tens of Nm at the hip and knee
    assert np.abs(sim.tau_ext[sim.stance[:, 1]][:, leg]).max() > 5.0
    assert robot.nv == 12


def test_quad_sdk_preset_matches_a_naive_tick_by_tick_estimator(faithful_log) -> None:
    path, written = faithful_log
    log = ingest(path)
    res = replay(log, preset="quad-sdk", policies=["swing", "none", "match"])
    est = res.estimate
    assert est.grid == "ticks:logged"
    # The factor came from the log (1.0), not Quad-SDK's 0.546/1.092: the reference used 1.0.
    assert res.torque_factor_source.startswith("log")
    np.testing.assert_array_equal(est.config.torque_factor, np.ones(12))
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
    # the re-zeroing is visible: zeros during the 30 ms after each lift-off
    lo = res.phases.legs["FL"].lift_off_s[0]
    window = (est.t >= lo) & (est.t < lo + 0.030)
    assert window.sum() == 8 and not est.tau_ext["swing"][window][:, :3].any()

"""One bench run: the control loop at 500 Hz over physics at 2 kHz, logged as Quad-SDK topics.

The log holds what the robot records (state/ground_truth, control/joint_command, control/grfs,
local_plan at 333 Hz, body_force/joint_torques and body_force/toe_forces at 250 Hz,
control/mode) and the truth beside it
(ground_truth/obstacle_joint_torques, ground_truth/obstacle_contact,
ground_truth/ground_joint_torques, ground_truth/params). The effort and the contact truth are
both averages over the 2 ms tick that ends at their stamp (the physics runs at 2 kHz inside it);
positions and velocities are samples at the stamp.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mboreplay import __version__
from mboreplay.errors import ConfigError
from mboreplay.record import Format, LogWriter
from mboreplay.sim.controller import CONTROLLERS, ControllerConfig, TrotController
from mboreplay.sim.estimator import EstimatorVariant
from mboreplay.sim.excitation import ExcitationController
from mboreplay.sim.gait import Gait
from mboreplay.sim.local_plan import (
    PLAN_DT_S,
    PLAN_PERIOD_NS,
    LocalPlan,
    horizon_states,
    publishes,
)
from mboreplay.sim.obstacles import SCENARIOS
from mboreplay.sim.online_mbo import OnlineMBO
from mboreplay.sim.plant import PHYSICS_DT_S, build_plant
from mboreplay.sim.recorder import Recorder
from mboreplay.sim.sensors import SensorNoise, Sensors, electrical_power_w
from mboreplay.sim.truth import draw_truth
from mboreplay.versions import SIM_PACKAGES, software

CONTROL_HZ = 500
MBO_EVERY = 2  # ticks: 250 Hz
TORQUE_LIMIT = np.tile([21.0, 21.0, 32.0], 4)
SPEED_LIMIT = np.tile([37.7, 37.7, 25.1], 4)
START_NS = 1_700_000_000_000_000_000
NAMESPACE = "/robot_1"
#: Mode values of control/mode (std_msgs/UInt8).
MODE_READY = 1


@dataclass(frozen=True)
class RunOptions:
    """Everything that determines a run (and so its log, bit for bit)."""

    scenario: str = "free"
    controller: str = "default"
    duration_s: float = 8.0
    seed: int = 0
    truth_seed: int = 1
    speed_mps: float = 0.5
    period_s: float = 0.54
    noise: SensorNoise = field(default_factory=SensorNoise)
    estimator: EstimatorVariant = field(default_factory=EstimatorVariant)

    def check(self) -> None:
        """Raise ConfigError for unknown names or impossible values."""
        if self.scenario not in SCENARIOS:
            raise ConfigError(f"unknown scenario {self.scenario!r}; known: {', '.join(SCENARIOS)}")
        if self.controller not in CONTROLLERS:
            raise ConfigError(
                f"unknown controller {self.controller!r}; known: {', '.join(CONTROLLERS)}"
            )
        if not 0 < self.duration_s <= 600:
            raise ConfigError(f"--duration {self.duration_s}: expected 0 < S ≤ 600 seconds")
        if not 0.2 <= self.period_s <= 2.0:
            raise ConfigError(f"--period {self.period_s}: expected 0.2 to 2 s")


def motor_torque(cmd_torque: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """Torque limits, and no drive beyond the speed limit (the motor's back-EMF)."""
    tau = np.clip(cmd_torque, -TORQUE_LIMIT, TORQUE_LIMIT)
    beyond = (np.abs(qd) > SPEED_LIMIT) & (tau * qd > 0)
    return np.where(beyond, 0.0, tau)


def simulate(
    opts: RunOptions,
    out: str | Path,
    fmt: Format = "bag",
    compression: str | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> dict[str, Any]:
    """Run the bench and write the log to `out`; return the run's summary.

    `compression` defaults to LZ4 chunks for ROS 1 bags and none for rosbag2; the sample logs
    use BZ2 (smaller, slower to read). `progress(done, total)` is called with control ticks
    every 0.1 simulated s.
    """
    opts.check()
    wall0 = time.perf_counter()
    truth = draw_truth(opts.truth_seed)
    obstacles = SCENARIOS[opts.scenario]
    stand = opts.scenario == "excitation"
    gait = Gait(period_s=opts.period_s)
    cfg = ControllerConfig.named(opts.controller, speed_mps=opts.speed_mps)
    plant = build_plant(truth, obstacles, stand=stand, reversed_torso=cfg.reversed)
    m, d = plant.model, plant.data
    heading = -1.0 if cfg.reversed else 1.0  # world x per unit of the torso's slide
    ctrl = TrotController(cfg, gait, START_NS)
    exciter = ExcitationController(opts.seed) if stand else None
    mbo = OnlineMBO(variant=opts.estimator)
    sensors = Sensors(opts.noise, opts.seed)
    q0 = exciter.stand_pose() if exciter else ctrl.stand_pose()
    d.qpos[plant.leg_qpos] = q0
    if len(plant.torso_qpos):
        d.qpos[plant.torso_qpos[1]] = cfg.body_height_m
    import mujoco

    mujoco.mj_forward(m, d)
    substeps = round(1.0 / (CONTROL_HZ * PHYSICS_DT_S))
    n_ticks = round(opts.duration_s * CONTROL_HZ)
    tau_applied = np.zeros(12)
    tau_mean = np.zeros(12)  # the applied torque averaged over the last tick
    # The truth of the last tick, averaged over its physics steps like the effort: both are
    # stamped at the tick's end, so that over each logged interval the momentum balance
    # p(t_k) − p(t_{k−1}) = Δt·(effort + truth − β̄) holds with the same averages.
    last_truth = (np.zeros(12), np.zeros(4, dtype=bool), np.zeros((4, 3)), np.zeros(12))
    tau_hat = np.zeros(12)
    plan: LocalPlan | None = None
    n_states = horizon_states(gait)
    x0 = heading * float(d.qpos[plant.torso_qpos[0]]) if len(plant.torso_qpos) else 0.0
    xs, vs, powers, touching = (np.zeros(n_ticks) for _ in range(4))
    if compression is None and fmt == "bag":
        compression = "lz4"
    with LogWriter(out, fmt, compression=compression) as w:
        rec = Recorder(w, NAMESPACE)
        plan_bytes = rec.plan_message_bytes(n_states)  # uncompressed, one local_plan message
        params_text = json.dumps(
            {
                **truth.to_dict(),
                "obstacles": [ob.to_dict() for ob in obstacles],
                "scenario": opts.scenario,
                "controller": opts.controller,
                "seed": opts.seed,
                "sensors": opts.noise.to_dict(),
                "observer": mbo.config(),
                "local_plan": {
                    "rate_hz": 1e9 / PLAN_PERIOD_NS,
                    "clock": "published on each 500 Hz control tick at or after a tick of a 3 ms "
                    "clock (2 of every 3 control ticks)",
                    "horizon": n_states,
                    "timestep_s": PLAN_DT_S,
                    "states": "state 0 at state_timestamp (the tick's robot state), the later "
                    "ones on a fixed 0.03 s grid from the gait's start, as Quad-SDK's "
                    "publishLocalPlan (first_element_duration_)",
                    "horizon_reason": "a whole swing of 0.03 s intervals plus 3 states, so the "
                    "next planned touchdown is always in the plan",
                    "message_bytes": plan_bytes,
                    "log_bytes_per_s": round(plan_bytes * 1e9 / PLAN_PERIOD_NS),
                },
                "physics_hz": 1.0 / PHYSICS_DT_S,
                "tool": f"mboreplay {__version__}",
                "software": software(SIM_PACKAGES),
            }
        )
        rec.params(START_NS, params_text)
        for tick in range(n_ticks):
            if progress is not None and tick % (CONTROL_HZ // 10) == 0:
                progress(tick, n_ticks)
            t = tick / CONTROL_HZ
            stamp = START_NS + round(t * 1e9)
            q_true = d.qpos[plant.leg_qpos].copy()
            qd_true = d.qvel[plant.leg_dof].copy()
            q_m, qd_m, effort = sensors.joints(q_true, qd_true, tau_mean)
            if len(plant.torso_qpos):
                bx, bz = d.qpos[plant.torso_qpos]
                bvx, bvz = d.qvel[plant.torso_dof]
            else:
                bx, bz, bvx, bvz = 0.0, 0.0, 0.0, 0.0
            body_m = sensors.body(bx, bz, bvx, bvz)
            # The plan stamped at this tick counts as received by this tick's estimator and
            # controller; on the stand every planned state is swing.
            if publishes(tick, CONTROL_HZ):
                plan = LocalPlan.from_gait(None if exciter else gait, stamp, START_NS, n_states)
                rec.plan(stamp, plan.state_ns, plan.contact)
            if tick % MBO_EVERY == 0:
                tau_hat = mbo.update(stamp, q_m, qd_m, effort, plan)
                rec.observer(stamp, tau_hat)
                rec.toe_forces(stamp, mbo.toe_forces)
            if exciter is None:
                cmd, planned = ctrl.command(t, q_m, qd_m, body_m, plan, tau_hat)
            else:
                cmd = exciter.command(t)
                planned = plan.contact_at(stamp) if plan else np.zeros(4, dtype=bool)
            rec.truth(stamp, *last_truth)
            tau_sum = np.zeros(12)
            power_sum = 0.0
            tau_ext, force, tau_ground = np.zeros(12), np.zeros((4, 3)), np.zeros(12)
            contact = np.zeros(4, dtype=bool)
            for _ in range(substeps):
                q_now = d.qpos[plant.leg_qpos]
                qd_now = d.qvel[plant.leg_dof]
                tau_applied = motor_torque(cmd.torque(q_now, qd_now), qd_now)
                d.qfrc_applied[plant.leg_dof] = tau_applied
                qd_before = qd_now.copy()
                plant.step()
                tau_sum += tau_applied
                # the step's electrical power: τ is constant over it, q̇ taken at its midpoint
                power_sum += electrical_power_w(
                    tau_applied, 0.5 * (qd_before + d.qvel[plant.leg_dof])
                )
                # after mj_step the contacts are those the step integrated with (its start)
                step_ext, step_contact, step_force, step_ground = plant.contact_truth()
                tau_ext += step_ext
                force += step_force
                tau_ground += step_ground
                contact |= step_contact
            tau_mean = tau_sum / substeps
            last_truth = (tau_ext / substeps, contact, force / substeps, tau_ground / substeps)
            xs[tick], vs[tick] = heading * bx, heading * bvx
            powers[tick] = power_sum / substeps  # over the tick, at the physics' resolution
            touching[tick] = contact.any()
            rec.robot_state(stamp, q_m, qd_m, effort, body_m, planned, heading)
            rec.command(stamp, cmd.kp, cmd.kd, cmd.pos_setpoint, cmd.vel_setpoint, cmd.torque_ff)
            rec.planned_contact(stamp, planned)
            if tick % CONTROL_HZ == 0:
                rec.mode(stamp, MODE_READY)
    return summarize(
        opts, plant, ctrl, xs - x0, vs, powers, touching.astype(bool), time.perf_counter() - wall0
    )


def summarize(
    opts: RunOptions,
    plant: Any,
    ctrl: TrotController,
    x: np.ndarray,
    v: np.ndarray,
    power: np.ndarray,
    touching: np.ndarray,
    wall_s: float,
) -> dict[str, Any]:
    """The JSON summary of a run: distance, obstacles cleared, power and speed, retractions."""
    m, d = plant.model, plant.data
    dt = 1.0 / CONTROL_HZ
    walking = np.arange(len(x)) * dt > 1.5  # after the start-up ramp
    torso_x = x[-1] if len(x) else 0.0
    cleared = 0
    rear_toe_x, front_toe_x = torso_x - 0.30, torso_x + 0.30
    status = []
    for ob, dof, broken in zip(plant.obstacles, plant.bar_dof, plant.broken, strict=True):
        deflection = np.hypot(*d.qpos[m.jnt_qposadr[m.dof_jntid[dof]]]) if len(dof) else 0.0
        # Cleared: every leg is past it, and it is back near rest (not dragged along), or broke.
        if rear_toe_x > ob.x + 0.03 and (broken or deflection < 0.05):
            cleared += 1
            status.append("cleared")
        elif rear_toe_x > ob.x + 0.03:
            status.append("dragged along")
        elif front_toe_x < ob.x:
            status.append("not reached")
        else:
            status.append("reached, not yet passed")
    window = round(1.0 / dt)
    stuck_at = None
    on_stand = len(plant.torso_qpos) == 0
    if len(v) > window and not on_stand:
        mean_v = np.convolve(v, np.ones(window) / window, mode="valid")
        moving = np.flatnonzero((mean_v >= 0.05) | ~walking[window - 1 :])
        last = moving[-1] + 1 if len(moving) else 0
        if last < len(mean_v):  # slow from `last` to the end: stuck for good
            stuck_at = round(float((last + window - 1) * dt), 3)
    free = walking & ~_near(touching, round(0.5 / dt))
    near = walking & _near(touching, round(0.5 / dt))

    def mean(a: np.ndarray, mask: np.ndarray) -> float | None:
        return round(float(a[mask].mean()), 3) if mask.any() else None

    total = len(plant.obstacles)
    success = bool(cleared == total) if total else stuck_at is None
    return {
        "scenario": opts.scenario,
        "controller": opts.controller,
        "estimator": opts.estimator.name,
        "seed": opts.seed,
        "duration_s": opts.duration_s,
        "distance_m": round(float(torso_x), 4),
        "obstacles": {"total": total, "cleared": cleared},
        "success": success,
        "why": _why(success, status, [ob.x for ob in plant.obstacles], stuck_at,
                    float(torso_x), opts.duration_s),
        "obstacle_status": status,
        "stuck_at_s": stuck_at,
        "power_free_w": mean(power, free),
        "power_obstacles_w": mean(power, near),
        "speed_free_mps": mean(v, free),
        "speed_obstacles_mps": mean(v, near),
        "retractions_per_leg": dict(zip(("FL", "BL", "FR", "BR"), ctrl.retractions(), strict=True)),
        "wall_s": round(wall_s, 3),
    }


def _why(success: bool, status: list[str], x_m: list[float], stuck_at: float | None,
         distance_m: float, duration_s: float) -> str:
    """One sentence: why the run counts as a success or not.

    An obstacle not reached within the duration is not a failure to clear it: the sentence
    says so and how far the robot got.
    """
    if success:
        return ("every obstacle cleared" if status else "no obstacle; the robot kept moving")
    if stuck_at is not None:
        return f"the robot stopped for good at {stuck_at:g} s, {distance_m:.2f} m in"
    parts = [f"obstacle at {x:.2f} m: {s}" for s, x in zip(status, x_m, strict=True)
             if s != "cleared"]
    if all(s in ("not reached", "reached, not yet passed") for s in status if s != "cleared"):
        return (f"not a failure to clear: within {duration_s:g} s the robot got {distance_m:.2f}"
                f" m ({'; '.join(parts)}); a longer --duration would show whether it clears")
    return "; ".join(parts)


def _near(flags: np.ndarray, width: int) -> np.ndarray:
    """Samples within `width` samples of a True flag."""
    if not flags.any():
        return np.zeros_like(flags)
    kernel = np.ones(2 * width + 1)
    return np.convolve(flags.astype(float), kernel, mode="same") > 0

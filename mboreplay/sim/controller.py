"""Quad-SDK-like trot controllers for the bench, emitting per-joint motor commands.

Stance legs produce a ground force that holds the height and tracks the speed (mapped through
−Jᵀ, with a light joint PD about the inverse-kinematics pose); swing legs track a foot path
from lift-off to a Raibert foothold with position control. The retraction and the
advance-then-descend extension of DOMAIN.md §4 are shared by `always-retract` and
`underbrush`, which also runs the swing state machine on the online MBO.

Every controller takes stance or swing, lift-off t_LO and touchdown t_TD from the latest
`local_plan`, read as the robot's code reads it (the earlier state of the interval; DOMAIN.md
§4); the swing path runs from t_LO over the gait's swing duration. `underbrush` runs the
source's rules as `underbrush_inverse_dynamics` does: rule 1 else rule 2, then 3, then 4, and
no commands from a plan older than 0.1 s.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mboreplay.sim.gait import Gait
from mboreplay.sim.legs import LegGeometry, fk, ik, jacobian
from mboreplay.sim.local_plan import LocalPlan

GRAVITY = 9.81
#: The most horizontal force the stance legs push with, as a fraction of the weight. A free
#: robot cannot push harder without pitching over (the paper's F_max < μ·m·g); the gantry
#: would otherwise let it drag any cord along.
PUSH_FRACTION = 0.25
TOE_RADIUS_M = 0.02
#: The swing path ends this far above the ground, so the toe meets it after planned touchdown
#: (under stance control) rather than during the last milliseconds of swing.
TOUCHDOWN_CLEARANCE_M = 0.01
STANCE_KP = np.array([10.0, 10.0, 10.0])
STANCE_KD = np.array([0.4, 0.4, 0.4])
SWING_KP = np.array([25.0, 35.0, 35.0])
SWING_KD = np.array([0.6, 0.8, 0.8])
RETRACT_KD_HIP = 0.6
#: DOMAIN.md §4 reaction parameters.
RETRACT_VEL = 15.0
TAU_PUSH = 2.0
TAU_START = 2.0
TAU_END = 2.0
MIN_SWITCH_S = 0.1
T_DOWN_S = 0.135
T_UP_S = 0.04
#: The source produces no commands from a plan older than this.
PLAN_TIMEOUT_S = 0.1
CONTROLLERS = ("default", "high-step", "knee-forward", "always-retract", "underbrush")


@dataclass
class Command:
    """Per-joint motor commands (12, Quad-SDK order), as control/joint_command records them."""

    kp: np.ndarray = field(default_factory=lambda: np.zeros(12))
    kd: np.ndarray = field(default_factory=lambda: np.zeros(12))
    pos_setpoint: np.ndarray = field(default_factory=lambda: np.zeros(12))
    vel_setpoint: np.ndarray = field(default_factory=lambda: np.zeros(12))
    torque_ff: np.ndarray = field(default_factory=lambda: np.zeros(12))

    def torque(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        """The motor driver's law, τ = kp·(q* − q) + kd·(q̇* − q̇) + τ_ff."""
        return (
            self.kp * (self.pos_setpoint - q) + self.kd * (self.vel_setpoint - qd) + self.torque_ff
        )


@dataclass
class _Leg:
    """Swing bookkeeping of one leg."""

    geom: LegGeometry
    was_stance: bool = True
    liftoff_pos: np.ndarray = field(default_factory=lambda: np.zeros(3))
    anchor_x: float | None = None  # world x of the planted toe
    retracting: bool = False
    switched_s: float = 0.0  # t_switch, t_LO and t_TD start at the controller's start (t = 0)
    liftoff_s: float = 0.0
    touchdown_s: float = 0.0
    stuck: bool = False  # the source's last_mode: set by rule 3, cleared only by rule 1
    extend_from: tuple[np.ndarray, float] | None = None  # (toe m, swing progress) to extend from
    commanded_retract: bool = False  # the last tick's command had the retraction signature
    retractions: int = 0


@dataclass
class ControllerConfig:
    """What distinguishes the controllers, and the gait targets."""

    name: str = "default"
    speed_mps: float = 0.5
    step_height_m: float = 0.07
    body_height_m: float = 0.27
    mass_kg: float = 13.3

    @property
    def reversed(self) -> bool:
        """Knees pointing forwards.

        As the paper notes, for Spirit's symmetric legs this is walking backwards, so the torso
        is turned round and walks along its own −x.
        """
        return self.name == "knee-forward"

    @classmethod
    def named(cls, name: str, **kw: float) -> ControllerConfig:
        """The configuration of a named controller (`CONTROLLERS`)."""
        if name not in CONTROLLERS:
            raise ValueError(name)
        cfg = cls(name=name, **kw)
        if name == "high-step":
            cfg.step_height_m = 0.2
        return cfg


class TrotController:
    """Computes motor commands at 500 Hz from the robot's own (noisy) measurements."""

    def __init__(self, cfg: ControllerConfig, gait: Gait, start_ns: int = 0) -> None:
        self.cfg = cfg
        self.gait = gait
        self.start_ns = start_ns  # the stamp of t = 0
        self.legs = [_Leg(LegGeometry(i)) for i in range(4)]
        self._speed_integral = 0.0
        self._last_t: float | None = None
        self._last: tuple[Command, np.ndarray] = (Command(), np.ones(4, dtype=bool))

    def stand_pose(self) -> np.ndarray:
        """Joint angles (12) with every toe under its hip on the ground at the body height."""
        return np.concatenate([ik(leg.geom, self._nominal(leg.geom, 0.0)) for leg in self.legs])

    def _nominal(self, geom: LegGeometry, x: float) -> np.ndarray:
        return np.array([x, geom.hip_offset, TOE_RADIUS_M - self.cfg.body_height_m])

    def speed_target(self, t: float) -> float:
        """Commanded speed, ramped up over a second after the gait starts."""
        ramp = np.clip((t - self.gait.start_s) / 1.0, 0.0, 1.0)
        return float(self.cfg.speed_mps * ramp) * (-1.0 if self.cfg.reversed else 1.0)

    def command(
        self,
        t: float,
        q: np.ndarray,
        qd: np.ndarray,
        body: np.ndarray,
        plan: LocalPlan | None,
        tau_hat: np.ndarray | None = None,
    ) -> tuple[Command, np.ndarray]:
        """Commands and planned contact at t (s), from the latest received local plan.

        `body` is (x, z, vx, vz) along the torso's own axes; `tau_hat` the latest published
        body_force/joint_torques. With no plan, or one older than 0.1 s, no new commands: the
        last ones stand.
        """
        now_ns = self.start_ns + round(t * 1e9)
        if plan is None or now_ns - plan.state_timestamp_ns > round(PLAN_TIMEOUT_S * 1e9):
            return self._last
        x, z, vx, vz = body
        cmd = Command()
        i = plan.index(now_ns)
        stance = plan.contact[i].copy()
        self._plan_times(plan, i, stance)
        n_stance = max(int(stance.sum()), 1)
        v_des = self.speed_target(t)
        fz = self.cfg.mass_kg * GRAVITY + 800.0 * (self.cfg.body_height_m - z) - 60.0 * vz
        dt = 0.0 if self._last_t is None else t - self._last_t
        self._last_t = t
        self._speed_integral = float(np.clip(self._speed_integral + (v_des - vx) * dt, -0.5, 0.5))
        fx = self.cfg.mass_kg * (6.0 * (v_des - vx) + 8.0 * self._speed_integral)
        fx_max = PUSH_FRACTION * self.cfg.mass_kg * GRAVITY
        fx = float(np.clip(fx, -fx_max, fx_max))
        for n, leg in enumerate(self.legs):
            sl = slice(3 * n, 3 * n + 3)
            qi = q[sl]
            if stance[n]:
                leg.commanded_retract = False
                if not leg.was_stance or leg.anchor_x is None:
                    leg.anchor_x = x + leg.geom.abad_pos[0] + fk(leg.geom, qi)[0]
                    if self.cfg.name != "underbrush":  # the source leaves the mode as it is
                        leg.retracting = False
                    leg.extend_from = None
                leg.was_stance = True
                f = np.array(
                    [
                        np.clip(fx / n_stance, -0.6 * fz / n_stance, 0.6 * fz / n_stance),
                        0.0,
                        fz / n_stance,
                    ]
                )
                target = self._nominal(leg.geom, leg.anchor_x - x - leg.geom.abad_pos[0])
                target[2] = TOE_RADIUS_M - z
                cmd.pos_setpoint[sl] = ik(leg.geom, target)
                cmd.kp[sl], cmd.kd[sl] = STANCE_KP, STANCE_KD
                cmd.torque_ff[sl] = -jacobian(leg.geom, qi).T @ f
                continue
            s = self._progress(leg, t)
            if leg.was_stance:
                leg.was_stance = False
                leg.liftoff_pos = fk(leg.geom, qi)
                leg.extend_from = None
                if self.cfg.name == "always-retract":
                    self._start_retract(leg, leg.liftoff_s)
            if self.cfg.name == "underbrush" and tau_hat is not None:
                self._react(leg, t, tau_hat[sl], qi)
            elif (
                self.cfg.name == "always-retract"
                and leg.retracting
                and (t - leg.switched_s > MIN_SWITCH_S or leg.touchdown_s - t < T_DOWN_S)
            ):
                self._stop_retract(leg, t, qi)
            if leg.retracting:
                if not leg.commanded_retract:
                    leg.retractions += 1
                leg.commanded_retract = True
                self._retract_command(cmd, sl, qi)
                continue
            leg.commanded_retract = False
            foothold = self._nominal(leg.geom, vx * self.gait.stance_s / 2 + 0.05 * (vx - v_des))
            foothold[2] = TOE_RADIUS_M + TOUCHDOWN_CLEARANCE_M - z
            p, pdot = self._swing_path(leg, s, foothold)
            q_des = ik(leg.geom, p)
            eps = 1e-4
            q_ahead = ik(leg.geom, p + eps * pdot)
            cmd.pos_setpoint[sl] = q_des
            cmd.vel_setpoint[sl] = (q_ahead - q_des) / eps
            cmd.kp[sl], cmd.kd[sl] = SWING_KP, SWING_KD
        self._last = (cmd, stance)
        return cmd, stance

    def _progress(self, leg: _Leg, t: float) -> float:
        """Swing progress at t: 0 at the plan's lift-off, 1 a swing duration later."""
        return float(np.clip((t - leg.liftoff_s) / self.gait.swing_s, 0.0, 1.0))

    def _plan_times(self, plan: LocalPlan, i: int, stance: np.ndarray) -> None:
        """t_LO and t_TD per leg from the plan's interval i, as the source updates them.

        t_LO: the stamp of states[i+1] when the leg is in stance at i and in swing at i+1.
        t_TD, for a leg in swing: the stamp of the first later state in contact. Otherwise
        both hold their last value.
        """
        later = plan.contact[i + 1 :]
        for n, leg in enumerate(self.legs):
            if len(later) and plan.contact[i, n] and not later[0, n]:
                leg.liftoff_s = (int(plan.state_ns[i + 1]) - self.start_ns) * 1e-9
            if not stance[n]:
                hits = np.flatnonzero(later[:, n])
                if len(hits):
                    leg.touchdown_s = (int(plan.state_ns[i + 1 + hits[0]]) - self.start_ns) * 1e-9

    def _swing_path(
        self, leg: _Leg, s: float, foothold: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Toe target and its velocity (torso frame, m and m/s) at swing progress s."""
        ts = self.gait.swing_s
        if leg.extend_from is not None:
            return self._extension_path(leg.extend_from, s, foothold)
        p0 = leg.liftoff_pos
        blend = 3 * s * s - 2 * s**3
        dblend = (6 * s - 6 * s * s) / ts
        lift = 64 * s**3 * (1 - s) ** 3
        dlift = 64 * (3 * s * s * (1 - s) ** 3 - 3 * s**3 * (1 - s) ** 2) / ts
        p = p0 + (foothold - p0) * blend
        p[2] += self.cfg.step_height_m * lift
        v = (foothold - p0) * dblend
        v[2] += self.cfg.step_height_m * dlift
        return p, v

    def _extension_path(
        self, extend_from: tuple[np.ndarray, float], s: float, foothold: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """After a retraction: keep the toe high, advance above the foothold, then descend.

        `extend_from` is where the toe was (torso frame, m) and the swing progress then.
        """
        start, s0 = extend_from
        remaining = max(1.0 - s0, 1e-3)
        u = np.clip((s - s0) / remaining, 0.0, 1.0)
        ts = self.gait.swing_s * remaining
        high = max(start[2], foothold[2] + self.cfg.step_height_m)
        if u < 0.6:
            w = u / 0.6
            blend, dblend = 3 * w * w - 2 * w**3, (6 * w - 6 * w * w) / (0.6 * ts)
            a = np.array([start[0], start[1], high])
            b = np.array([foothold[0], foothold[1], high])
            return a + (b - a) * blend, (b - a) * dblend
        w = (u - 0.6) / 0.4
        blend, dblend = 3 * w * w - 2 * w**3, (6 * w - 6 * w * w) / (0.4 * ts)
        a = np.array([foothold[0], foothold[1], high])
        return a + (foothold - a) * blend, (foothold - a) * dblend

    def _start_retract(self, leg: _Leg, now: float) -> None:
        leg.retracting = True
        leg.switched_s = now
        leg.extend_from = None

    def _stop_retract(self, leg: _Leg, now: float, qi: np.ndarray, switch: bool = True) -> None:
        leg.retracting = False
        if switch:
            leg.switched_s = now
        leg.extend_from = (fk(leg.geom, qi), self._progress(leg, now))

    def _retract_command(self, cmd: Command, sl: slice, qi: np.ndarray) -> None:
        """DOMAIN.md §4 retraction signature: hip velocity, knee forward push, abad held."""
        a, h, k = sl.start, sl.start + 1, sl.start + 2
        cmd.kp[a], cmd.kd[a] = SWING_KP[0], SWING_KD[0]
        cmd.pos_setpoint[a] = qi[0]
        cmd.kp[h], cmd.kd[h] = 0.0, RETRACT_KD_HIP
        cmd.vel_setpoint[h] = -RETRACT_VEL
        cmd.pos_setpoint[h] = qi[1]
        cmd.kp[k], cmd.kd[k] = 0.0, 0.0
        cmd.pos_setpoint[k] = qi[2]
        cmd.torque_ff[k] = -TAU_PUSH

    def _react(self, leg: _Leg, now: float, tau: np.ndarray, qi: np.ndarray) -> None:
        """The swing rules of DOMAIN.md §4, in the source's order, on one swing tick.

        `tau` holds the latest observer torques of the leg (abad, hip, knee; observer
        convention, where obstacles ahead give positive hip and knee torques); t_LO and t_TD
        are the leg's, from the plan.
        """
        since = now - leg.switched_s
        hip, knee = tau[1], tau[2]
        to_touchdown = leg.touchdown_s - now
        if leg.retracting:
            if since > MIN_SWITCH_S and knee < TAU_END and to_touchdown >= T_DOWN_S:
                self._stop_retract(leg, now, qi)  # 1. leave retraction
                leg.stuck = False
        elif since > MIN_SWITCH_S and (
            knee > TAU_START or (hip > TAU_START and now - leg.liftoff_s > T_UP_S)
        ):
            self._start_retract(leg, now)  # 2. enter retraction
        if leg.retracting and to_touchdown < T_DOWN_S:
            # 3. forced extension (the switch time is left as it is); remembered as stuck
            self._stop_retract(leg, now, qi, switch=False)
            leg.stuck = True
        if leg.stuck and now - leg.liftoff_s < T_UP_S:
            self._start_retract(leg, leg.liftoff_s)  # 4. carry-over, t_switch = t_LO

    def retractions(self) -> list[int]:
        """How many retractions each leg started."""
        return [leg.retractions for leg in self.legs]

"""Quad-SDK-like trot controllers for the bench, emitting per-joint motor commands.

Stance legs produce a ground force that holds the height and tracks the speed (mapped through
−Jᵀ, with a light joint PD about the inverse-kinematics pose); swing legs track a foot path
from lift-off to a Raibert foothold with position control. The retraction and the
advance-then-descend extension of DOMAIN.md §4 are shared by `always-retract` and
`underbrush`, which also runs the swing state machine on the online MBO.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mboreplay.sim.gait import Gait
from mboreplay.sim.legs import LegGeometry, fk, ik, jacobian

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
    switched_s: float = -1.0
    stuck: bool = False
    extend_from: tuple[np.ndarray, float] | None = None  # (toe m, swing progress) to extend from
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

    def __init__(self, cfg: ControllerConfig, gait: Gait) -> None:
        self.cfg = cfg
        self.gait = gait
        self.legs = [_Leg(LegGeometry(i)) for i in range(4)]
        self._speed_integral = 0.0
        self._last_t: float | None = None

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
        tau_hat: np.ndarray | None = None,
    ) -> tuple[Command, np.ndarray]:
        """Commands and planned contact.

        `body` is (x, z, vx, vz) along the torso's own axes; `tau_hat` the online MBO.
        """
        x, z, vx, vz = body
        cmd = Command()
        stance = self.gait.stance(t)
        n_stance = max(int(stance.sum()), 1)
        v_des = self.speed_target(t)
        fz = self.cfg.mass_kg * GRAVITY + 800.0 * (self.cfg.body_height_m - z) - 60.0 * vz
        dt = 0.0 if self._last_t is None else t - self._last_t
        self._last_t = t
        self._speed_integral = float(np.clip(self._speed_integral + (v_des - vx) * dt, -0.5, 0.5))
        fx = self.cfg.mass_kg * (6.0 * (v_des - vx) + 8.0 * self._speed_integral)
        fx_max = PUSH_FRACTION * self.cfg.mass_kg * GRAVITY
        fx = float(np.clip(fx, -fx_max, fx_max))
        progress = self.gait.swing_progress(t)
        for i, leg in enumerate(self.legs):
            sl = slice(3 * i, 3 * i + 3)
            qi = q[sl]
            if stance[i]:
                if not leg.was_stance or leg.anchor_x is None:
                    leg.anchor_x = x + leg.geom.abad_pos[0] + fk(leg.geom, qi)[0]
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
            s = float(progress[i])
            t_lo = float(self.gait.last_liftoff(t)[i])
            t_td = float(self.gait.next_touchdown(t)[i])
            if leg.was_stance:
                leg.was_stance = False
                leg.liftoff_pos = fk(leg.geom, qi)
                leg.extend_from = None
                if self.cfg.name == "always-retract" or (
                    self.cfg.name == "underbrush" and leg.stuck
                ):
                    self._start_retract(leg, t_lo)
                leg.stuck = False
            if self.cfg.name == "underbrush" and tau_hat is not None:
                self._react(leg, t, t_lo, t_td, tau_hat[sl], qi)
            elif (
                self.cfg.name == "always-retract"
                and leg.retracting
                and (t - leg.switched_s > MIN_SWITCH_S or t_td - t < T_DOWN_S)
            ):
                self._stop_retract(leg, t, qi)
            if leg.retracting:
                self._retract_command(cmd, sl, qi)
                continue
            foothold = self._nominal(leg.geom, vx * self.gait.stance_s / 2 + 0.05 * (vx - v_des))
            foothold[2] = TOE_RADIUS_M + TOUCHDOWN_CLEARANCE_M - z
            p, pdot = self._swing_path(leg, s, foothold)
            q_des = ik(leg.geom, p)
            eps = 1e-4
            q_ahead = ik(leg.geom, p + eps * pdot)
            cmd.pos_setpoint[sl] = q_des
            cmd.vel_setpoint[sl] = (q_ahead - q_des) / eps
            cmd.kp[sl], cmd.kd[sl] = SWING_KP, SWING_KD
        return cmd, stance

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
        leg.retractions += 1

    def _stop_retract(self, leg: _Leg, now: float, qi: np.ndarray) -> None:
        leg.retracting = False
        leg.switched_s = now
        s = float(np.nan_to_num(self.gait.swing_progress(now)[leg.geom.index], nan=1.0))
        leg.extend_from = (fk(leg.geom, qi), s)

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

    def _react(
        self, leg: _Leg, now: float, t_lo: float, t_td: float, tau: np.ndarray, qi: np.ndarray
    ) -> None:
        """The swing state machine of DOMAIN.md §4.

        `tau` holds the latest observer torques of the leg (abad, hip, knee; observer
        convention, where obstacles ahead give positive hip and knee torques).
        """
        since = now - leg.switched_s
        hip, knee = tau[1], tau[2]
        if leg.retracting:
            if t_td - now < T_DOWN_S:  # 3. forced extension; the leg is remembered as stuck
                self._stop_retract(leg, now, qi)
                leg.stuck = True
            elif since > MIN_SWITCH_S and knee < TAU_END:  # 1. leave retraction
                self._stop_retract(leg, now, qi)
            return
        if since > MIN_SWITCH_S and (knee > TAU_START or (hip > TAU_START and now - t_lo > T_UP_S)):
            self._start_retract(leg, now)  # 2. enter retraction

    def retractions(self) -> list[int]:
        """How many retractions each leg started."""
        return [leg.retractions for leg in self.legs]

"""The MuJoCo plant: the true Spirit on a gantry, a floor, obstacles, and the truth they cause.

The torso slides in x and z (a gantry holds its rotations level, the paper's assumption); the
legs carry the weight and propel it through ground contact. Obstacles collide with the legs
only. The obstacle-only external joint torque is Jᵀ·F summed over obstacle contacts; the floor's
is summed apart, so that the two together are the whole contact torque an observer sees.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import mujoco
import numpy as np

from mboreplay.quadsdk import JOINT_NAMES, LEGS
from mboreplay.sim.obstacles import BAR_DAMPING, BAR_HALF_LENGTH, BAR_MASS, BAR_RADIUS, Obstacle
from mboreplay.sim.truth import Truth

PHYSICS_DT_S = 0.0005  # 2 kHz
FLOOR_FRICTION = 0.9
BAR_FRICTION = 0.4
#: Collision groups: robot ↔ floor and robot ↔ obstacles; never robot ↔ robot or bar ↔ floor.
ROBOT, FLOOR, BAR = 2, 1, 4


@dataclass
class Plant:
    """A compiled model, its data, and where the quantities of interest live in them."""

    model: mujoco.MjModel
    data: mujoco.MjData
    obstacles: tuple[Obstacle, ...]
    leg_qpos: np.ndarray  # qpos addresses of JOINT_NAMES
    leg_dof: np.ndarray  # dof addresses of JOINT_NAMES
    torso_qpos: np.ndarray  # x, z slide addresses (empty on a fixed stand)
    torso_dof: np.ndarray
    bar_dof: list[np.ndarray]  # per obstacle: x, z dof addresses (empty when rigid)
    bar_geom: list[int]
    bar_body: list[int]
    leg_of_body: dict[int, int] = field(default_factory=dict)
    broken: list[bool] = field(default_factory=list)
    floor_geom: int = -1

    def __post_init__(self) -> None:
        m = self.model
        springs = [i for i, dof in enumerate(self.bar_dof) if len(dof)]
        self._springs = np.array(springs, dtype=int)
        obs = [self.obstacles[i] for i in springs]
        self._qadr = np.array(
            [m.jnt_qposadr[m.dof_jntid[self.bar_dof[i]]] for i in springs], dtype=int
        ).reshape(-1, 2)
        self._dof = np.array([self.bar_dof[i] for i in springs], dtype=int).reshape(-1, 2)
        self._k1 = np.array([o.k1 for o in obs])
        self._k2 = np.array([o.k2 for o in obs])
        self._knee = np.array([o.knee_m for o in obs])
        self._slack = np.array([o.slack_m for o in obs])
        self._rope = np.array([o.kind == "rope" for o in obs], dtype=bool)
        self._break = np.array([o.break_n for o in obs])
        self._intact = np.ones(len(obs), dtype=bool)
        self._bars = frozenset(self.bar_geom)

    def support_forces(self) -> np.ndarray:
        """Support force (N, xz) on each sprung bar, by its kind's law (Obstacle.force)."""
        defl = self.data.qpos[self._qadr]
        d = np.hypot(defl[:, 0], defl[:, 1])
        rope = self._k1 * np.maximum(0.0, d - self._slack)
        soft = np.where(
            d <= self._knee, self._k1 * d, self._k1 * self._knee + self._k2 * (d - self._knee)
        )
        magnitude = np.where(self._rope, rope, soft)
        # Same operation order as Obstacle.force, so the two agree bit for bit.
        safe = np.where(d > 1e-12, d, 1.0)
        force = (-magnitude)[:, None] * defl / safe[:, None]
        force[d <= 1e-12] = 0.0
        return force

    def step(self) -> None:
        """One physics step, with the obstacle support forces applied first."""
        m, d = self.model, self.data
        if len(self._springs):
            force = self.support_forces()
            snapped = self._intact & (np.hypot(force[:, 0], force[:, 1]) > self._break)
            for j in np.flatnonzero(snapped):  # a wire breaks: no spring, no collision
                i = self._springs[j]
                self._intact[j] = False
                self.broken[i] = True
                m.geom_contype[self.bar_geom[i]] = 0
                m.geom_conaffinity[self.bar_geom[i]] = 0
            force[~self._intact] = 0.0
            d.qfrc_applied[self._dof] = force
        mujoco.mj_step(m, d)

    def contact_truth(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The joint torques of the legs' contacts, split by what they touch.

        Returns the obstacle-only joint torques (12, Quad-SDK order), obstacle contact per leg,
        obstacle force per leg (N), and the floor's joint torques (12): together the whole
        external torque a momentum observer sees. For each contact between a leg and a bar or
        the floor: the force on the leg in world axes, mapped through the translational
        Jacobian of the leg body at the contact point.
        """
        m, d = self.model, self.data
        tau = np.zeros(m.nv)
        tau_floor = np.zeros(m.nv)
        contact = np.zeros(len(LEGS), dtype=bool)
        force = np.zeros((len(LEGS), 3))
        f6 = np.zeros(6)
        jacp = np.zeros((3, m.nv))
        bars = self._bars
        for i in range(d.ncon):
            con = d.contact[i]
            g1, g2 = int(con.geom1), int(con.geom2)
            on_bar = (g1 in bars) != (g2 in bars)
            on_floor = self.floor_geom in (g1, g2) and not (g1 in bars or g2 in bars)
            if not (on_bar or on_floor):
                continue
            mujoco.mj_contactForce(m, d, i, f6)
            f_world = con.frame.reshape(3, 3).T @ f6[:3]  # force of geom1 on geom2
            robot_is_g2 = g1 in bars if on_bar else g1 == self.floor_geom
            other = g2 if robot_is_g2 else g1
            f_robot = f_world if other == g2 else -f_world
            body = int(m.geom_bodyid[other])
            leg = self.leg_of_body.get(body)
            if leg is None:
                continue
            mujoco.mj_jac(m, d, jacp, None, con.pos, body)
            if on_bar:
                tau += jacp.T @ f_robot
                contact[leg] = True
                force[leg] += f_robot
            else:
                tau_floor += jacp.T @ f_robot
        return tau[self.leg_dof], contact, force, tau_floor[self.leg_dof]


def build_plant(
    truth: Truth,
    obstacles: tuple[Obstacle, ...] = (),
    *,
    stand: bool = False,
    stand_height_m: float = 0.6,
    friction: bool = True,
    reversed_torso: bool = False,
) -> Plant:
    """Compile the plant: the true URDF, joint friction and armature, gantry or stand, floor.

    `reversed_torso` turns the torso round (yaw π): its slide joints then measure along the
    torso's own x, which points along the world's −x.
    """
    spec = mujoco.MjSpec.from_string(truth.urdf)
    spec.option.timestep = PHYSICS_DT_S
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    for name in JOINT_NAMES:
        joint = spec.joint(name)
        joint.armature = truth.armature[name]
        joint.frictionloss = truth.friction_c[name] if friction else 0.0
        # MuJoCo 4 holds damping as a polynomial in velocity: [linear, quadratic, cubic].
        joint.damping = [truth.friction_d[name] if friction else 0.0, 0.0, 0.0]
    torso = spec.body("body")
    torso.pos = [0.0, 0.0, stand_height_m if stand else 0.0]
    if reversed_torso:
        torso.quat = [0.0, 0.0, 0.0, 1.0]
    if not stand:
        torso.add_joint(name="gantry_x", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[1, 0, 0])
        torso.add_joint(name="gantry_z", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, 0, 1])
    for geom in spec.geoms:
        geom.contype, geom.conaffinity = ROBOT, FLOOR | BAR
        geom.friction = [FLOOR_FRICTION, 0.005, 0.0001]
    for geom in torso.geoms:
        geom.contype, geom.conaffinity = 0, 0
    spec.worldbody.add_geom(
        name="floor",
        type=mujoco.mjtGeom.mjGEOM_PLANE,
        size=[50.0, 5.0, 0.1],
        contype=FLOOR,
        conaffinity=ROBOT,
        friction=[FLOOR_FRICTION, 0.005, 0.0001],
    )
    for ob in obstacles:
        body = spec.worldbody.add_body(name=ob.name, pos=[ob.x, 0.0, ob.z])
        if ob.kind != "rigid":
            for axis, tag in (([1, 0, 0], "x"), ([0, 0, 1], "z")):
                joint = body.add_joint(
                    name=f"{ob.name}_{tag}", axis=axis, type=mujoco.mjtJoint.mjJNT_SLIDE
                )
                joint.damping = [BAR_DAMPING, 0.0, 0.0]
        body.add_geom(
            name=f"{ob.name}_bar",
            type=mujoco.mjtGeom.mjGEOM_CAPSULE,
            fromto=[0, -BAR_HALF_LENGTH, 0, 0, BAR_HALF_LENGTH, 0],
            size=[BAR_RADIUS, 0, 0],
            mass=BAR_MASS,
            contype=BAR,
            conaffinity=ROBOT,
            friction=[BAR_FRICTION, 0.005, 0.0001],
        )
    model = spec.compile()
    data = mujoco.MjData(model)

    def jid(name: str) -> int:
        return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)

    leg_qpos = np.array([model.jnt_qposadr[jid(n)] for n in JOINT_NAMES])
    leg_dof = np.array([model.jnt_dofadr[jid(n)] for n in JOINT_NAMES])
    gantry = [] if stand else [jid("gantry_x"), jid("gantry_z")]
    bar_dof, bar_geom, bar_body = [], [], []
    for ob in obstacles:
        ids = [] if ob.kind == "rigid" else [jid(f"{ob.name}_x"), jid(f"{ob.name}_z")]
        bar_dof.append(np.array([model.jnt_dofadr[j] for j in ids], dtype=int))
        bar_geom.append(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"{ob.name}_bar"))
        bar_body.append(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, ob.name))
    leg_of_body = {}
    for i in range(len(LEGS)):
        for prefix in ("hip", "upper", "lower", "toe"):
            leg_of_body[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"{prefix}{i}")] = i
    return Plant(
        model,
        data,
        obstacles,
        leg_qpos,
        leg_dof,
        np.array([model.jnt_qposadr[j] for j in gantry], dtype=int),
        np.array([model.jnt_dofadr[j] for j in gantry], dtype=int),
        bar_dof,
        bar_geom,
        bar_body,
        leg_of_body,
        [False] * len(obstacles),
        mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "floor"),
    )

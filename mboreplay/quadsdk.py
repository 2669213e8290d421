"""Quad-SDK conventions (DOMAIN.md §2): leg and joint order, topics, and message builders.

The builders make rosbags message objects for a type store of either ROS version, so the bench,
the sample-log script and the tests write real Quad-SDK messages the same way.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from collections.abc import Sequence

    from rosbags.typesys.store import Typestore

LEGS: tuple[str, ...] = ("FL", "BL", "FR", "BR")
JOINT_KINDS: tuple[str, ...] = ("abad", "hip", "knee")
#: RobotState.joints.name on Spirit: leg-major, (abad, hip, knee) per leg; also the URDF names.
JOINT_NAMES: tuple[str, ...] = ("8", "0", "1", "9", "2", "3", "10", "4", "5", "11", "6", "7")

TOPICS: dict[str, str] = {
    "ground_truth": "state/ground_truth",
    "estimate": "state/estimate",
    "joints": "state/joints",
    "state_grfs": "state/grfs",
    "local_plan": "local_plan",
    "joint_command": "control/joint_command",
    "control_grfs": "control/grfs",
    "mode": "control/mode",
    "body_force": "body_force/joint_torques",
    "toe_forces": "body_force/toe_forces",
    "truth_tau_ext": "ground_truth/obstacle_joint_torques",
    "truth_contact": "ground_truth/obstacle_contact",
    "truth_tau_ground": "ground_truth/ground_joint_torques",
    "truth_params": "ground_truth/params",
}
COMMAND_FIELDS: tuple[str, ...] = ("kp", "kd", "pos_setpoint", "vel_setpoint", "torque_ff")


def legs_of(joint_names: Sequence[str]) -> dict[str, list[str]]:
    """Leg → joint names, for a leg-major list of 3 joints per leg (Quad-SDK order)."""
    names = list(joint_names)
    if len(names) != 3 * len(LEGS):
        return {}
    return {leg: names[3 * i : 3 * i + 3] for i, leg in enumerate(LEGS)}


class Builders:
    """Message constructors for one type store (ROS 1 or ROS 2 flavour)."""

    def __init__(self, store: Typestore) -> None:
        self.store = store
        self.t = store.types
        header_fields = dict(store.fielddefs["std_msgs/msg/Header"][1])
        self._ros1 = "seq" in header_fields

    def time(self, ns: int) -> Any:
        """builtin_interfaces/Time from integer nanoseconds."""
        return self.t["builtin_interfaces/msg/Time"](sec=int(ns // 10**9), nanosec=int(ns % 10**9))

    def header(self, stamp_ns: int, frame_id: str = "", seq: int = 0) -> Any:
        """std_msgs/Header."""
        if self._ros1:
            return self.t["std_msgs/msg/Header"](
                seq=seq, stamp=self.time(stamp_ns), frame_id=frame_id
            )
        return self.t["std_msgs/msg/Header"](stamp=self.time(stamp_ns), frame_id=frame_id)

    def vector3(self, v: Sequence[float] | np.ndarray) -> Any:
        """geometry_msgs/Vector3."""
        return self.t["geometry_msgs/msg/Vector3"](x=float(v[0]), y=float(v[1]), z=float(v[2]))

    def point(self, v: Sequence[float] | np.ndarray) -> Any:
        """geometry_msgs/Point."""
        return self.t["geometry_msgs/msg/Point"](x=float(v[0]), y=float(v[1]), z=float(v[2]))

    def joint_state(
        self,
        stamp_ns: int,
        names: Sequence[str],
        position: Sequence[float] | np.ndarray,
        velocity: Sequence[float] | np.ndarray,
        effort: Sequence[float] | np.ndarray,
    ) -> Any:
        """sensor_msgs/JointState."""
        return self.t["sensor_msgs/msg/JointState"](
            header=self.header(stamp_ns),
            name=list(names),
            position=np.ascontiguousarray(position, dtype=np.float64),
            velocity=np.ascontiguousarray(velocity, dtype=np.float64),
            effort=np.ascontiguousarray(effort, dtype=np.float64),
        )

    def body_state(
        self, stamp_ns: int, pose: Sequence[float] | np.ndarray,
        twist: Sequence[float] | np.ndarray,
    ) -> Any:
        """quad_msgs/BodyState from pose (x, y, z, qx, qy, qz, qw) and twist (v, w)."""
        g = self.t
        pose_msg = g["geometry_msgs/msg/Pose"](
            position=self.point(pose[0:3]),
            orientation=g["geometry_msgs/msg/Quaternion"](
                x=float(pose[3]), y=float(pose[4]), z=float(pose[5]), w=float(pose[6])
            ),
        )
        twist_msg = g["geometry_msgs/msg/Twist"](
            linear=self.vector3(twist[0:3]), angular=self.vector3(twist[3:6])
        )
        return g["quad_msgs/msg/BodyState"](
            header=self.header(stamp_ns), traj_index=0, pose=pose_msg, twist=twist_msg
        )

    def multi_foot_state(
        self,
        stamp_ns: int,
        contact: Sequence[bool],
        position: np.ndarray | None = None,
    ) -> Any:
        """quad_msgs/MultiFootState with one FootState per leg."""
        pos = np.zeros((len(contact), 3)) if position is None else np.asarray(position)
        zero = self.vector3((0.0, 0.0, 0.0))
        feet = [
            self.t["quad_msgs/msg/FootState"](
                header=self.header(stamp_ns),
                traj_index=0,
                position=self.vector3(pos[i]),
                velocity=zero,
                acceleration=zero,
                contact=bool(c),
            )
            for i, c in enumerate(contact)
        ]
        return self.t["quad_msgs/msg/MultiFootState"](
            header=self.header(stamp_ns), traj_index=0, feet=feet
        )

    def robot_state(
        self,
        stamp_ns: int,
        names: Sequence[str],
        q: np.ndarray,
        qd: np.ndarray,
        tau: np.ndarray,
        *,
        pose: Sequence[float] | np.ndarray = (0, 0, 0, 0, 0, 0, 1),
        twist: Sequence[float] | np.ndarray = (0, 0, 0, 0, 0, 0),
        contact: Sequence[bool] = (False,) * 4,
        frame_id: str = "map",
    ) -> Any:
        """quad_msgs/RobotState."""
        return self.t["quad_msgs/msg/RobotState"](
            header=self.header(stamp_ns, frame_id),
            traj_index=0,
            body=self.body_state(stamp_ns, pose, twist),
            joints=self.joint_state(stamp_ns, names, q, qd, tau),
            feet=self.multi_foot_state(stamp_ns, contact),
        )

    def grf_array(
        self,
        stamp_ns: int,
        contact: Sequence[bool],
        forces: np.ndarray | None = None,
        points: np.ndarray | None = None,
    ) -> Any:
        """quad_msgs/GRFArray: per-leg force, application point and contact flag."""
        n = len(contact)
        f = np.zeros((n, 3)) if forces is None else np.asarray(forces).reshape(n, 3)
        p = np.zeros((n, 3)) if points is None else np.asarray(points).reshape(n, 3)
        return self.t["quad_msgs/msg/GRFArray"](
            header=self.header(stamp_ns),
            vectors=[self.vector3(v) for v in f],
            points=[self.point(v) for v in p],
            contact_states=np.asarray(contact, dtype=bool),
            traj_index=0,
        )

    def leg_command_array(self, stamp_ns: int, **fields: np.ndarray) -> Any:
        """quad_msgs/LegCommandArray from 12-vectors (leg-major) of the MotorCommand fields."""
        g = self.t
        zeros = np.zeros(12)
        get = {k: np.asarray(fields.get(k, zeros), dtype=np.float64) for k in COMMAND_FIELDS}
        legs = []
        for i in range(4):
            motors = []
            for j in range(3):
                k = 3 * i + j
                motors.append(
                    g["quad_msgs/msg/MotorCommand"](
                        header=self.header(stamp_ns),
                        pos_setpoint=float(get["pos_setpoint"][k]),
                        vel_setpoint=float(get["vel_setpoint"][k]),
                        kp=float(get["kp"][k]),
                        kd=float(get["kd"][k]),
                        torque_ff=float(get["torque_ff"][k]),
                        pos_component=0.0,
                        vel_component=0.0,
                        fb_component=0.0,
                        effort=0.0,
                        fb_ratio=0.0,
                    )
                )
            legs.append(
                g["quad_msgs/msg/LegCommand"](header=self.header(stamp_ns), motor_commands=motors)
            )
        return g["quad_msgs/msg/LegCommandArray"](header=self.header(stamp_ns), leg_commands=legs)

    def body_force_estimate(self, stamp_ns: int, joint_torques: np.ndarray) -> Any:
        """quad_msgs/BodyForceEstimate in whichever schema this store holds."""
        cls = self.t["quad_msgs/msg/BodyForceEstimate"]
        tau = np.asarray(joint_torques, dtype=np.float64)
        fields = dict(self.store.fielddefs["quad_msgs/msg/BodyForceEstimate"][1])
        if "joint_torques" in fields:
            return cls(header=self.header(stamp_ns), joint_torques=tau)
        wrench = self.t["geometry_msgs/msg/Wrench"]
        wrenches = [
            wrench(force=self.vector3((0, 0, 0)), torque=self.vector3(tau[3 * i : 3 * i + 3]))
            for i in range(len(tau) // 3)
        ]
        return cls(header=self.header(stamp_ns), body_wrenches=wrenches)

    def robot_plan(
        self,
        stamp_ns: int,
        state_stamps_ns: Sequence[int] | np.ndarray,
        contacts: np.ndarray,
        names: Sequence[str] = JOINT_NAMES,
    ) -> Any:
        """quad_msgs/RobotPlan whose states carry the planned foot contacts (K × legs)."""
        zeros = np.zeros(len(names))
        states = [
            self.robot_state(int(s), names, zeros, zeros, zeros, contact=contacts[k])
            for k, s in enumerate(state_stamps_ns)
        ]
        grfs = [self.grf_array(int(s), contacts[k]) for k, s in enumerate(state_stamps_ns)]
        diagnostics = self.t["quad_msgs/msg/RobotPlanDiagnostics"](
            compute_time=0.0,
            cost=0.0,
            iterations=0,
            horizon_length=len(states),
            complexity_schedule=np.zeros(len(states), dtype=np.int32),
            element_times=np.zeros(len(states)),
        )
        return self.t["quad_msgs/msg/RobotPlan"](
            header=self.header(stamp_ns),
            global_plan_timestamp=self.time(stamp_ns),
            state_timestamp=self.time(stamp_ns),
            states=states,
            grfs=grfs,
            plan_indices=np.arange(len(states), dtype=np.uint32),
            primitive_ids=np.zeros(len(states), dtype=np.uint32),
            compute_time=0.0,
            diagnostics=diagnostics,
        )

    def uint8(self, value: int) -> Any:
        """std_msgs/UInt8."""
        return self.t["std_msgs/msg/UInt8"](data=int(value))

    def string(self, text: str) -> Any:
        """std_msgs/String."""
        return self.t["std_msgs/msg/String"](data=text)

"""Writing the bench's Quad-SDK topics fast.

Each per-tick message is a byte template, a real serialized example, with its numbers
overwritten (mboreplay.record.Template).
"""

from __future__ import annotations

import numpy as np

from mboreplay.quadsdk import JOINT_NAMES, TOPICS, Builders
from mboreplay.record import LogWriter, Template

ROBOT_STATE = "quad_msgs/msg/RobotState"
LEG_COMMANDS = "quad_msgs/msg/LegCommandArray"
GRF_ARRAY = "quad_msgs/msg/GRFArray"
BODY_FORCE = "quad_msgs/msg/BodyForceEstimate"
JOINT_STATE = "sensor_msgs/msg/JointState"


class Recorder:
    """The bench's topics under one namespace, on an open LogWriter."""

    def __init__(self, writer: LogWriter, namespace: str) -> None:
        self.w = writer
        self.b = Builders(writer.store)
        ns = namespace.rstrip("/")
        self.topics = {
            key: writer.topic(f"{ns}/{TOPICS[key]}", msgtype)
            for key, msgtype in (
                ("ground_truth", ROBOT_STATE),
                ("joint_command", LEG_COMMANDS),
                ("control_grfs", GRF_ARRAY),
                ("local_plan", "quad_msgs/msg/RobotPlan"),
                ("body_force", BODY_FORCE),
                ("mode", "std_msgs/msg/UInt8"),
                ("truth_tau_ext", JOINT_STATE),
                ("truth_contact", GRF_ARRAY),
                ("truth_tau_ground", JOINT_STATE),
                ("truth_params", "std_msgs/msg/String"),
            )
        }
        z12, f4 = np.zeros(12), (False,) * 4
        examples = {
            ROBOT_STATE: self.b.robot_state(0, JOINT_NAMES, z12, z12, z12, contact=f4),
            LEG_COMMANDS: self.b.leg_command_array(0),
            GRF_ARRAY: self.b.grf_array(0, f4),
            BODY_FORCE: self.b.body_force_estimate(0, z12),
            JOINT_STATE: self.b.joint_state(0, JOINT_NAMES, z12, z12, z12),
        }
        cdr = not writer.ros1
        self.templates = {
            t: Template(writer.store, t, writer.serialize(msg, t), cdr)
            for t, msg in examples.items()
        }

    def _put(self, key: str, msgtype: str, stamp: int, values: dict) -> None:
        raw = self.templates[msgtype].fill(values, stamp_ns=stamp)
        self.w.write_raw(self.topics[key], stamp, raw)

    def robot_state(
        self,
        stamp: int,
        q: np.ndarray,
        qd: np.ndarray,
        effort: np.ndarray,
        body: np.ndarray,
        contact: np.ndarray,
        heading: float = 1.0,
    ) -> None:
        """state/ground_truth: joints, body pose and twist in the world, planned contact.

        `body` is (x, z, vx, vz) along the torso's axes; `heading` −1 for a turned-round
        torso (yaw π), whose x runs along the world's −x.
        """
        self._put(
            "ground_truth",
            ROBOT_STATE,
            stamp,
            {
                "joints.position": q,
                "joints.velocity": qd,
                "joints.effort": effort,
                "body.pose.position.x": heading * body[0],
                "body.pose.position.z": body[1],
                "body.pose.orientation.w": 1.0 if heading > 0 else 0.0,
                "body.pose.orientation.z": 0.0 if heading > 0 else 1.0,
                "body.twist.linear.x": heading * body[2],
                "body.twist.linear.z": body[3],
                "feet.feet.*.contact": contact,
            },
        )

    def command(
        self,
        stamp: int,
        kp: np.ndarray,
        kd: np.ndarray,
        pos: np.ndarray,
        vel: np.ndarray,
        ff: np.ndarray,
    ) -> None:
        """control/joint_command."""
        pre = "leg_commands.*.motor_commands.*."
        self._put(
            "joint_command",
            LEG_COMMANDS,
            stamp,
            {
                pre + "kp": kp,
                pre + "kd": kd,
                pre + "pos_setpoint": pos,
                pre + "vel_setpoint": vel,
                pre + "torque_ff": ff,
            },
        )

    def planned_contact(self, stamp: int, contact: np.ndarray) -> None:
        """control/grfs contact_states."""
        self._put("control_grfs", GRF_ARRAY, stamp, {"contact_states": contact})

    def observer(self, stamp: int, tau: np.ndarray) -> None:
        """body_force/joint_torques, in whichever BodyForceEstimate schema the store has."""
        fields = dict(self.w.store.fielddefs[BODY_FORCE][1])
        key = "joint_torques" if "joint_torques" in fields else "body_wrenches.*.torque.*"
        self._put("body_force", BODY_FORCE, stamp, {key: tau})

    def truth(
        self,
        stamp: int,
        tau_ext: np.ndarray,
        contact: np.ndarray,
        force: np.ndarray,
        tau_ground: np.ndarray,
    ) -> None:
        """The truth topics: obstacle torques and contact, and the floor's torques.

        ground_truth/obstacle_joint_torques, ground_truth/obstacle_contact and
        ground_truth/ground_joint_torques (the floor's share of the external torque).
        """
        self._put("truth_tau_ext", JOINT_STATE, stamp, {"effort": tau_ext})
        self._put("truth_tau_ground", JOINT_STATE, stamp, {"effort": tau_ground})
        self._put(
            "truth_contact", GRF_ARRAY, stamp, {"contact_states": contact, "vectors.*.*": force}
        )

    def plan(self, stamp: int, state_stamps: np.ndarray, states: np.ndarray) -> None:
        """local_plan (reduced rate and horizon, stated in ground_truth/params)."""
        self.w.write(
            self.topics["local_plan"], stamp, self.b.robot_plan(stamp, state_stamps, states)
        )

    def mode(self, stamp: int, value: int) -> None:
        """control/mode."""
        self.w.write(self.topics["mode"], stamp, self.b.uint8(value))

    def params(self, stamp: int, text: str) -> None:
        """ground_truth/params (once)."""
        self.w.write(self.topics["truth_params"], stamp, self.b.string(text))

"""Writing the bench's Quad-SDK topics fast.

Each per-tick message is a byte template, a real serialized example, with its numbers
overwritten (mboreplay.record.Template).
"""

from __future__ import annotations

import re

import numpy as np

from mboreplay.quadsdk import JOINT_NAMES, TOPICS, Builders
from mboreplay.record import LogWriter, Template

ROBOT_STATE = "quad_msgs/msg/RobotState"
LEG_COMMANDS = "quad_msgs/msg/LegCommandArray"
GRF_ARRAY = "quad_msgs/msg/GRFArray"
BODY_FORCE = "quad_msgs/msg/BodyForceEstimate"
JOINT_STATE = "sensor_msgs/msg/JointState"
ROBOT_PLAN = "quad_msgs/msg/RobotPlan"
TOE_FORCES = "body_force/toe_forces"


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
                ("local_plan", ROBOT_PLAN),
                ("body_force", BODY_FORCE),
                ("mode", "std_msgs/msg/UInt8"),
                ("truth_tau_ext", JOINT_STATE),
                ("truth_contact", GRF_ARRAY),
                ("truth_tau_ground", JOINT_STATE),
                ("truth_params", "std_msgs/msg/String"),
            )
        }
        self.topics["toe_forces"] = writer.topic(f"{ns}/{TOE_FORCES}", GRF_ARRAY)
        self._plan_template: tuple[int, Template, list[tuple[str, bool]]] | None = None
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

    def toe_forces(self, stamp: int, forces: np.ndarray) -> None:
        """body_force/toe_forces: the estimator's toe force per leg (4 × 3, N), as vectors."""
        self._put("toe_forces", GRF_ARRAY, stamp, {"vectors.*.*": forces})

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
        """local_plan: the states' stamps (ns) and planned contact (K × 4), templated.

        Every header in state k (and grfs[k]) carries state k's stamp; the plan's own header,
        global_plan_timestamp and state_timestamp carry `stamp`, as Builders.robot_plan does.
        """
        _, template, stamps = self._plan_template_for(len(state_stamps))
        values: dict[str, np.ndarray] = {
            "states.*.feet.feet.*.contact": states,
            "grfs.*.contact_states": states,
        }
        per_state_ns = np.asarray(state_stamps, dtype=np.int64)
        for pattern, per_state in stamps:
            ns = per_state_ns if per_state else np.array([stamp], dtype=np.int64)
            if pattern.count("*") == 2:  # per foot of each state
                ns = np.repeat(ns, states.shape[1])
            last = pattern.endswith(".nanosec")
            values[pattern] = ns % 1_000_000_000 if last else ns // 1_000_000_000
        self.w.write_raw(self.topics["local_plan"], stamp, template.fill(values))

    def plan_message_bytes(self, n_states: int) -> int:
        """The serialized size of one local_plan message of `n_states` states (bytes)."""
        return len(self._plan_template_for(n_states)[1].raw)

    def _plan_template_for(self, n_states: int) -> tuple[int, Template, list[tuple[str, bool]]]:
        """The RobotPlan template for plans of `n_states` states, and its stamp patterns."""
        if self._plan_template is None or self._plan_template[0] != n_states:
            zeros = np.zeros(n_states, dtype=np.int64)
            example = self.b.robot_plan(0, zeros, np.zeros((n_states, 4), dtype=bool))
            raw = self.w.serialize(example, ROBOT_PLAN)
            template = Template(self.w.store, ROBOT_PLAN, raw, not self.w.ros1)
            patterns = {
                re.sub(r"\.\d+(?=\.)", ".*", path)
                for path in template.leaves
                if path.endswith((".sec", ".nanosec"))
            }
            stamps = [(p, p.startswith(("states.", "grfs."))) for p in sorted(patterns)]
            self._plan_template = (n_states, template, stamps)
        return self._plan_template

    def mode(self, stamp: int, value: int) -> None:
        """control/mode."""
        self.w.write(self.topics["mode"], stamp, self.b.uint8(value))

    def params(self, stamp: int, text: str) -> None:
        """ground_truth/params (once)."""
        self.w.write(self.topics["truth_params"], stamp, self.b.string(text))

"""A synthetic Quad-SDK log: every topic and message type the quad-sdk profile reads.

Its motion is a kinematic trot (DOMAIN.md §2: period 0.54 s, duty 0.5, offsets 0/.5/.5/0), not
physics; the simulation bench makes physical logs. This one exists so the ingestion can be
tested against exactly known arrays in every format, and so a fresh clone has a sample log.
It lives with the bench (`mboreplay.sim`) as the other maker of logs, but needs no MuJoCo.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mboreplay.quadsdk import COMMAND_FIELDS, JOINT_NAMES, TOPICS, Builders
from mboreplay.record import Format, LogWriter

PERIOD_S = 0.54
DUTY = 0.5
OFFSETS = (0.0, 0.5, 0.5, 0.0)
#: Nominal (abad, hip, knee) stance pose, rad, in the log's convention.
NOMINAL = np.array([0.0, 0.76, 1.52])


def planned_contact(t_s: np.ndarray) -> np.ndarray:
    """Trot contact schedule (N × 4): stance for the first `DUTY` of each leg's cycle."""
    phase = (t_s[:, None] / PERIOD_S + np.asarray(OFFSETS)[None, :]) % 1.0
    return phase < DUTY


@dataclass
class Written:
    """What a synthetic log holds, to compare ingestion against."""

    stamps_ns: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    tau: np.ndarray
    contact: np.ndarray
    streams: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    params: dict[str, Any] = field(default_factory=dict)


def motion(t_s: np.ndarray, seed: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Joint positions, velocities and efforts (N × 12) of a kinematic trot."""
    rng = np.random.default_rng(seed)
    w = 2 * np.pi / PERIOD_S
    phase = w * t_s[:, None] + 2 * np.pi * np.repeat(OFFSETS, 3)[None, :]
    amp = np.tile([0.05, 0.35, 0.5], 4)
    base = np.tile(NOMINAL, 4)
    q = base + amp * np.sin(phase)
    qd = amp * w * np.cos(phase)
    tau = np.tile([0.5, -4.0, 6.0], 4) * (0.6 + 0.4 * np.cos(phase))
    tau = tau + rng.normal(0.0, 0.05, tau.shape)
    return q, qd, tau


def write_synthetic_log(
    path: str | Path,
    fmt: Format = "bag",
    *,
    duration_s: float = 2.0,
    rate_hz: float = 500.0,
    seed: int = 0,
    namespace: str = "/robot_1",
    legacy_body_force: bool = False,
    local_plan: bool = True,
    control_grfs: bool = True,
    compression: str | None = None,
    start_ns: int = 1_700_000_000_000_000_000,
    latency_ns: int = 150_000,
) -> Written:
    """Write a synthetic Quad-SDK log; return the arrays it holds.

    Header stamps lag the log (receive) times by `latency_ns`, so a reader that used the log
    time instead of the header stamp would be caught.
    """
    n = round(duration_s * rate_hz)
    stamps = start_ns + np.round(np.arange(n) * 1e9 / rate_hz).astype(np.int64)
    t_s = (stamps - start_ns) * 1e-9
    q, qd, tau = motion(t_s, seed)
    contact = planned_contact(t_s)
    out = Written(stamps, q, qd, tau, contact)
    rng = np.random.default_rng(seed + 1)
    ns = namespace.rstrip("/")

    with LogWriter(path, fmt, legacy_body_force=legacy_body_force, compression=compression) as w:
        b = Builders(w.store)
        topic = {k: f"{ns}/{v}" for k, v in TOPICS.items()}
        gt = w.topic(topic["ground_truth"], "quad_msgs/msg/RobotState")
        cmd = w.topic(topic["joint_command"], "quad_msgs/msg/LegCommandArray")
        grfs = w.topic(topic["control_grfs"], "quad_msgs/msg/GRFArray") if control_grfs else None
        force = w.topic(topic["body_force"], "quad_msgs/msg/BodyForceEstimate")
        truth = w.topic(topic["truth_tau_ext"], "sensor_msgs/msg/JointState")
        tcon = w.topic(topic["truth_contact"], "quad_msgs/msg/GRFArray")
        mode = w.topic(topic["mode"], "std_msgs/msg/UInt8")
        params = w.topic(topic["truth_params"], "std_msgs/msg/String")
        plan = w.topic(topic["local_plan"], "quad_msgs/msg/RobotPlan") if local_plan else None

        # the module's name when logs/sample_trot.bag was made: kept so it regenerates byte for byte
        out.params = {"seed": seed, "generator": "mboreplay.synthetic", "masses": [0.575, 0.792]}
        w.write(params, int(stamps[0]), b.string(json.dumps(out.params)))
        body = {
            k: np.zeros((n, d))
            for k, d in (("position", 3), ("orientation", 4), ("linear", 3), ("angular", 3))
        }
        body["position"][:, 0] = 0.5 * t_s
        body["position"][:, 2] = 0.27
        body["orientation"][:, 3] = 1.0
        body["linear"][:, 0] = 0.5
        commands = {f: np.zeros((n, 12)) for f in COMMAND_FIELDS}
        commands["kp"][:] = np.where(np.repeat(contact, 3, axis=1), 50.0, 20.0)
        commands["kd"][:] = 1.0
        commands["pos_setpoint"][:] = q
        commands["vel_setpoint"][:] = qd
        commands["torque_ff"][:] = np.where(np.repeat(contact, 3, axis=1), tau, 0.0)
        observer: list[np.ndarray] = []
        observer_ns: list[int] = []
        truth_tau = np.zeros((n, 12))
        truth_contact = np.zeros((n, 4), dtype=bool)
        truth_force = np.zeros((n, 4, 3))
        modes_ns: list[int] = []
        plan_ns: list[int] = []
        plan_states: list[np.ndarray] = []
        for k in range(n):
            s = int(stamps[k])
            log_ns = s + latency_ns
            w.write(
                gt,
                log_ns,
                b.robot_state(
                    s,
                    JOINT_NAMES,
                    q[k],
                    qd[k],
                    tau[k],
                    pose=np.concatenate([body["position"][k], body["orientation"][k]]),
                    twist=np.concatenate([body["linear"][k], body["angular"][k]]),
                    contact=contact[k],
                ),
            )
            w.write(cmd, log_ns, b.leg_command_array(s, **{f: commands[f][k] for f in commands}))
            if grfs is not None:
                w.write(grfs, log_ns, b.grf_array(s, contact[k]))
            if k % 2 == 0:
                est = tau[k] * 0.01 + rng.normal(0, 0.02, 12)
                observer.append(est)
                observer_ns.append(s)
                w.write(force, log_ns, b.body_force_estimate(s, est))
            if 0.8 < t_s[k] < 1.1:
                truth_tau[k, 1] = 3.0 * np.sin(np.pi * (t_s[k] - 0.8) / 0.3)
                truth_contact[k, 0] = True
                truth_force[k, 0] = (-20.0 * np.sin(np.pi * (t_s[k] - 0.8) / 0.3), 0.0, 0.0)
            w.write(
                truth,
                log_ns,
                b.joint_state(s, JOINT_NAMES, np.zeros(12), np.zeros(12), truth_tau[k]),
            )
            w.write(tcon, log_ns, b.grf_array(s, truth_contact[k], forces=truth_force[k]))
            if k % round(rate_hz) == 0:
                modes_ns.append(s)
                w.write(mode, log_ns, b.uint8(1))
            if plan is not None and k % 5 == 0:
                horizon = s + np.arange(4) * 30_000_000
                states = planned_contact((horizon - start_ns) * 1e-9)
                plan_ns.append(s)
                plan_states.append(states)
                w.write(plan, log_ns, b.robot_plan(s, horizon, states))
    out.streams = {
        "body": body,
        "command": commands,
        "observer_logged": {"t_ns": np.array(observer_ns), "tau": np.array(observer)},
        "truth_tau_ext": {"tau": truth_tau},
        "truth_contact": {"contact": truth_contact, "force": truth_force},
        "mode": {"t_ns": np.array(modes_ns)},
        "local_plan": {"t_ns": np.array(plan_ns), "states": np.array(plan_states)},
    }
    return out

"""The swing controller's decisions, read back from what `control/joint_command` records.

No Quad-SDK topic carries the reaction's mode (DOMAIN.md §4). A retracting leg is recognised by
its command signature: the hip under pure velocity control (kp = 0, a nonzero velocity
setpoint) and the knee under a pure feed-forward push (kp = kd = 0, a nonzero torque_ff).
Normal swing and stance have position gains on both, and a limp or safety command that zeroes
every gain carries no push, so the signature needs no sign convention and no threshold.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from collections.abc import Mapping, Sequence

    from mboreplay.log import JointLog


def retracting(log: JointLog, legs: Mapping[str, Sequence[str]]) -> dict[str, np.ndarray] | None:
    """Leg → per command sample (the `command` stream's times): commanded to retract.

    `legs` maps each leg to its (abad, hip, knee) joint names. None when the log has no
    commands; legs whose joints the commands lack are left out.
    """
    cmd = log.stream("command")
    if cmd is None or len(cmd) == 0:
        return None
    kp = np.asarray(cmd.fields["kp"], dtype=float)
    kd = np.asarray(cmd.fields["kd"], dtype=float)
    vel = np.asarray(cmd.fields["vel_setpoint"], dtype=float)
    push = np.asarray(cmd.fields["torque_ff"], dtype=float)
    out: dict[str, np.ndarray] = {}
    for leg, joints in legs.items():
        if len(joints) != 3 or not all(j in cmd.columns for j in joints):
            continue
        hip, knee = cmd.columns.index(joints[1]), cmd.columns.index(joints[2])
        out[leg] = ((kp[:, hip] == 0) & (vel[:, hip] != 0)
                    & (kp[:, knee] == 0) & (kd[:, knee] == 0) & (push[:, knee] != 0))
    return out

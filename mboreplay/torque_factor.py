"""The torque factor a robot's estimator used, read back from the estimates it logged.

Quad-SDK's estimator takes τ = k·dirs·effort with its own k (MO_ktau, DOMAIN §3a); on hardware
that is a second kt factor, in simulation it may be 1. Every other input of the estimator is
fixed by the log, and its output r is affine in each joint's k (the update is linear in τ, and
a joint's r depends on its own τ only), so two replays, at k = 0 and k = 1, give r(k) = a + k·b
per joint and the least-squares k against the logged r in closed form. The fit is exact when
the rest of the replay is the robot's; the residual says how far it is.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any

import numpy as np

from mboreplay.plan import to_ns

if TYPE_CHECKING:
    from mboreplay.log import JointLog
    from mboreplay.observer import ObserverConfig
    from mboreplay.phases import Phases
    from mboreplay.robot import RobotModel

#: The policy of the robot's own estimator: it re-zeroes at swing start.
ROBOT_POLICY = "swing"


@dataclass(frozen=True)
class TorqueFactorFit:
    """Per joint (the log's order): the factor found, its residual and the ticks it used."""

    joints: tuple[str, ...]
    factor: np.ndarray
    residual_rms_nm: np.ndarray
    ticks: int

    def to_dict(self) -> dict[str, Any]:
        """Plain data for JSON."""
        return {
            "factor": dict(zip(self.joints, np.round(self.factor, 12).tolist(), strict=True)),
            "residual_rms_nm": dict(
                zip(self.joints, np.round(self.residual_rms_nm, 12).tolist(), strict=True)
            ),
            "ticks": self.ticks,
        }


def fit_torque_factor(
    log: JointLog, robot: RobotModel, config: ObserverConfig, phases: Phases | None,
    policy: str = ROBOT_POLICY,
) -> TorqueFactorFit | None:
    """The least-squares torque factor per joint against `observer_logged`, or None without it.

    `config` is the replay's (its own factor is ignored); the logged estimates must be in the
    configuration's sign convention, as they are with the quad-sdk preset (Quad-SDK's signs).
    `policy` is the robot's reset policy (a bench variant's log may record `match`).
    """
    from mboreplay.metrics import stream_columns
    from mboreplay.observer import observe

    logged = log.stream("observer_logged")
    if logged is None or len(logged) == 0:
        return None
    pol = policy if phases is not None else "none"
    base = replace(config, policies=(pol,))
    zero, one = (
        observe(log, robot, replace(base, torque_factor=np.full(len(config.joints), k)), phases,
                ticks="logged")
        for k in (0.0, 1.0)
    )
    # each logged tick against the replay's tick at the same stamp
    where = np.searchsorted(to_ns(zero.t), to_ns(logged.t))
    found = where < len(zero.t)
    found[found] = to_ns(zero.t)[where[found]] == to_ns(logged.t)[found]
    cols = stream_columns(logged.columns, zero.joints, "observer_logged")
    target = np.asarray(logged.fields["tau"], dtype=float)[:, cols]
    a = zero.tau_ext[pol][where[found]]
    b = one.tau_ext[pol][where[found]] - a
    y = target[found]
    ok = np.isfinite(a) & np.isfinite(b) & np.isfinite(y)
    a, b, y = (np.where(ok, x, 0.0) for x in (a, b, y))
    bb = np.sum(b * b, axis=0)
    factor = np.where(bb > 0, np.sum(b * (y - a), axis=0) / np.where(bb > 0, bb, 1.0),
                      config.torque_factor)
    resid = y - a - factor * b
    n = np.maximum(ok.sum(axis=0), 1)
    return TorqueFactorFit(tuple(config.joints), factor, np.sqrt(np.sum(resid**2, axis=0) / n),
                           int(found.sum()))

"""The robot estimator a bench log records (`ground_truth/params` → observer), for the replay.

The bench can run a variant of Quad-SDK's estimator (its reset rule, friction terms, K_O or
window; mboreplay.sim.estimator). The replay's `quad-sdk` preset reproduces the robot's
estimator, so on such a log it must run the variant the log says the robot ran: this module
reads that record into the preset's settings. A log without the record (a robot's own log, or an
older bench log) gets None: the preset's coded defaults. The replay never imports the bench; the
record is plain JSON with the estimator's numbers.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from mboreplay.errors import ReplayError

if TYPE_CHECKING:
    from collections.abc import Mapping, Sequence

    from mboreplay.log import JointLog

#: The robot's reset rule → the replay's policy that reproduces it.
POLICY_OF_RESET = {"source": "swing", "match": "match"}


@dataclass(frozen=True)
class LoggedEstimator:
    """The estimator variant a log records: its name, policy, K_O, window and friction."""

    variant: str
    policy: str  # the replay's reset policy for the robot's rule: swing or match
    gain: float  # 1/s
    window_ms: float
    coulomb_nm: np.ndarray | None  # per log joint, observer convention; None: not recorded
    viscous_nms: np.ndarray | None

    def to_dict(self) -> dict[str, Any]:
        """Plain data for JSON."""
        return {"variant": self.variant, "policy": self.policy, "gain": self.gain,
                "window_ms": self.window_ms}


def logged_estimator(log: JointLog, legs: Mapping[str, Sequence[str]]) -> LoggedEstimator | None:
    """The variant `log`'s ground_truth/params records, or None (no record: as coded).

    Friction values come per joint name (`joints`) or, in older logs, one per leg joint
    (abad, hip, knee); ReplayError names a record that cannot be read.
    """
    truth = log.meta.truth_params
    obs = truth.get("observer") if isinstance(truth, dict) else None
    if not isinstance(obs, dict):
        return None
    where = f"{log.meta.path or 'the log'}: ground_truth/params observer"
    reset = obs.get("reset", "source")
    if reset not in POLICY_OF_RESET:
        raise ReplayError(f"{where}: reset {reset!r}, expected source or match")
    try:
        gain = float(obs.get("gain", 25.0))
        window_ms = float(obs.get("window_ms", 30.0))
        coulomb = _per_joint(obs.get("friction_f"), obs.get("joints"), log, legs)
        viscous = _per_joint(obs.get("friction_v"), obs.get("joints"), log, legs)
    except (TypeError, ValueError, KeyError) as err:
        raise ReplayError(f"{where}: unreadable ({type(err).__name__}: {err})") from None
    return LoggedEstimator(str(obs.get("variant", "as-coded")), POLICY_OF_RESET[reset], gain,
                           window_ms, coulomb, viscous)


def _per_joint(values: Any, names: Any, log: JointLog,
               legs: Mapping[str, Sequence[str]]) -> np.ndarray | None:
    """Values per log joint: matched by name, or 3 per leg joint (abad, hip, knee)."""
    if values is None:
        return None
    vals = [float(v) for v in values]
    if names is not None:
        by_name = dict(zip([str(n) for n in names], vals, strict=True))
        return np.array([by_name[j] for j in log.joints])
    if len(vals) != 3:
        raise ValueError(f"{len(vals)} friction values without joint names")
    out = np.zeros(len(log.joints))
    for leg_joints in legs.values():
        for k, name in enumerate(leg_joints):
            out[list(log.joints).index(name)] = vals[k]
    return out

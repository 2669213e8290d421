"""The robot's own momentum observer, run tick by tick inside the bench (DOMAIN.md §3, §3a).

This is the bench's copy of Quad-SDK's `body_force_estimator`, line for line: a 250 Hz loop on
the latest received joint state and local_plan; planned contact from the plan (the earlier
state of the interval); the `t_up` re-zeroing rule counted from the last contact tick; the
source's friction terms (sign(0) = −1, its positive viscous coefficients included), update
order, K_O and leg model (mboreplay.quadsdk_leg, the source's M[1][2] quirk included); and the
toe forces solving J_MOᵀ·f = r. A variant (mboreplay.sim.estimator) changes the reset rule
(`match`: p̂ = p on the first swing tick instead of the zeroed window), the friction terms, K_O
or the window; as coded is the default. Its effort is the bench's true motor torque, so its torque
factor is 1 (`TORQUE_FACTOR_REASON`). Only the leg model is shared with the offline replay;
the ticks, contact, `t_up` rule and update are written here again, so that the replay's
`quad-sdk` preset agreeing with these logged estimates is a test.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mboreplay.quadsdk import JOINT_NAMES
from mboreplay.quadsdk_leg import estimator_leg, mirror_sign, source_momentum, toe_jacobian
from mboreplay.sim.estimator import EstimatorVariant
from mboreplay.sim.local_plan import LocalPlan

LEGS = ("FL", "BL", "FR", "BR")
DIRS = np.array([1.0, -1.0, 1.0])  # observer q = dirs · log q (abad, hip, knee)
SOURCE_TORQUE_FACTOR = (0.546, 0.546, 1.092)  # Quad-SDK's MO_ktau
TORQUE_FACTOR_REASON = (
    "the bench's effort is the true motor torque, so the estimator applies k = 1; the source's "
    "MO_ktau (0.546, 0.546, 1.092) would halve the estimates and make the simulated robot "
    "unusable (on hardware the driver already scales effort by kt, so the source applies it "
    "twice there)"
)


@dataclass
class OnlineMBO:
    """Per-tick observer state; `update` is called on each 250 Hz tick of the estimator loop."""

    variant: EstimatorVariant = field(default_factory=EstimatorVariant)
    rate_hz: float = 250.0
    torque_factor: np.ndarray = field(default_factory=lambda: np.ones(3))
    p_hat: np.ndarray = field(default_factory=lambda: np.zeros(12))
    r: np.ndarray = field(default_factory=lambda: np.zeros(12))
    t_up_ns: np.ndarray = field(default_factory=lambda: np.zeros(4, dtype=np.int64))
    toe_forces: np.ndarray = field(default_factory=lambda: np.zeros((4, 3)))
    was_contact: np.ndarray = field(default_factory=lambda: np.zeros(4, dtype=bool))

    def __post_init__(self) -> None:
        self._rl = [mirror_sign(leg) for leg in LEGS]
        self._legs = [estimator_leg(rl) for rl in self._rl]
        v = self.variant
        self.gain = v.gain
        self.window_s = v.window_ms * 1e-3
        self._friction_f = np.reshape(v.friction_f, (4, 3))
        self._friction_v = np.reshape(v.friction_v, (4, 3))

    def config(self) -> dict[str, object]:
        """What the log records about this estimator, for a faithful replay."""
        v = self.variant
        return {
            **v.to_dict(),
            "joints": list(JOINT_NAMES),  # the order of friction_f and friction_v
            "rate_hz": self.rate_hz,
            "window_from": ("last planned-contact tick (t_up); t_up starts at 0"
                            if v.reset == "source" else
                            "none: p̂ = p, r = 0 on the first swing tick after a contact tick"),
            "torque_factor": self.torque_factor.tolist(),
            "torque_factor_reason": TORQUE_FACTOR_REASON,
            "sign": DIRS.tolist(),
            "friction_sign_at_zero": -1,
            "contact": "local_plan: t_now = tick − state_timestamp, the interval's earlier state",
            "model": "quadsdk estimator leg (mboreplay.quadsdk_leg), with the source's M[1][2]",
        }

    def update(
        self,
        tick_ns: int,
        q: np.ndarray,
        qd: np.ndarray,
        effort: np.ndarray,
        plan: LocalPlan | None,
    ) -> np.ndarray:
        """One tick on the latest received state (log-convention q, q̇, effort; 12) and plan.

        Returns r in the observer convention, as body_force/joint_torques publishes it; r = 0
        until a plan has arrived. `toe_forces` then holds f with J_MOᵀ·f = r per leg.
        """
        if plan is None:
            return self.r.copy()
        contact = plan.contact_at(tick_ns)
        window_ns = round(self.window_s * 1e9)
        match = self.variant.reset == "match"
        for leg, (rl, model) in enumerate(zip(self._rl, self._legs, strict=True)):
            sl = slice(3 * leg, 3 * leg + 3)
            lift_off = self.was_contact[leg] and not contact[leg]
            self.was_contact[leg] = contact[leg]
            if contact[leg]:
                self.t_up_ns[leg] = tick_ns
            elif not match and tick_ns - self.t_up_ns[leg] < window_ns:
                self.p_hat[sl] = 0.0
                self.r[sl] = 0.0
                self.toe_forces[leg] = 0.0
                continue
            q_o, qd_o = DIRS * q[sl], DIRS * qd[sl]
            tau = self.torque_factor * DIRS * effort[sl]
            tau = (tau + np.where(qd_o > 0, 1.0, -1.0) * self._friction_f[leg]
                   + self._friction_v[leg] * qd_o)
            p = source_momentum(model.mass_matrix(q_o) @ qd_o, qd_o)
            beta = model.beta(q_o, qd_o)
            if match and lift_off:  # p̂ = p: the swing starts from r = 0, with no transient
                self.p_hat[sl] = p
                self.r[sl] = 0.0
            r_old = self.r[sl].copy()
            self.r[sl] = self.gain * (p - self.p_hat[sl])
            self.p_hat[sl] = self.p_hat[sl] + (tau - beta + r_old) / self.rate_hz
            self.toe_forces[leg] = _toe_force(toe_jacobian(q_o, rl), self.r[sl])
        return self.r.copy()


def _toe_force(jac: np.ndarray, r: np.ndarray) -> np.ndarray:
    """The toe force f with J_MOᵀ·f = r (least squares where J_MO is singular)."""
    try:
        return np.linalg.solve(jac.T, r)
    except np.linalg.LinAlgError:
        return np.linalg.lstsq(jac.T, r, rcond=None)[0]

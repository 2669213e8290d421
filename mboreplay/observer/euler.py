"""The fixed-rate (Quad-SDK) preset's runner: the robot's forward-Euler estimator, tick by tick.

Per tick k, in the robot's update order: ρ_{k+1} = r_k = K(p_k − p̂_k) and
p̂_{k+1} = p̂_k + h(u_k + ρ_k), h = 1/rate; every policy starts (and restarts) with p̂ = ρ = 0.
Per chunk, the reset-free response y from the reference policy's state is one second-order
recursion per distinct gain (kernels.second_order); each reset adds the homogeneous response
(kernels.euler_phi_table) that moves y's state (p̂, ρ) onto the reset value, from the latest
reset.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from mboreplay.errors import ObserverError
from mboreplay.observer.kernels import euler_phi_table, second_order
from mboreplay.observer.resets import CARRIED, MOMENTUM, ZERO
from mboreplay.observer.run import Run

if TYPE_CHECKING:
    from mboreplay.log import JointLog
    from mboreplay.observer.config import ObserverConfig
    from mboreplay.phases import Phases
    from mboreplay.robot import RobotModel

State = tuple[np.ndarray, np.ndarray]  # (p̂, ρ) per joint


def _latest(positions: np.ndarray, m: int) -> np.ndarray:
    """For each of m points, the index of the latest of `positions` at or before it.

    `positions` are sorted, unique, below m, and start with 0.
    """
    return np.repeat(np.arange(len(positions)), np.diff(np.append(positions, m)))


class EulerRun(Run):
    """A fixed-rate preset over a whole log (its grid: the ticks)."""

    init_kind = ZERO

    def __init__(self, log: JointLog, robot: RobotModel, config: ObserverConfig,
                 phases: Phases | None, ticks: np.ndarray | None) -> None:
        if config.rate_hz is None:
            raise ObserverError("the fixed-step observer needs a rate (rate_hz)")
        super().__init__(log, robot, config, phases, ticks)
        self.step_s = 1.0 / float(config.rate_hz)
        self.carried: dict[str, State] = {}  # each policy's state entering the next chunk
        self.tables: dict[float, State] = {}  # euler_phi_table per gain

    def chunk(self, ci: int, a: int, p: np.ndarray, u: np.ndarray, t: np.ndarray,
              out: dict[str, np.ndarray]) -> None:
        """One chunk of every policy (`ci` and `t` are not needed: the step is fixed)."""
        cfg = self.cfg
        h = self.step_s
        nj, n = p.shape
        ref = cfg.policies[0]
        y, rho_y = self._free_response(p, u, self.carried.get(ref, (np.zeros(nj), np.zeros(nj))))
        for pol in (*cfg.policies[1:], ref):  # ref last: its corrections may overwrite y
            xp = y if pol == ref else y.copy()
            rho_last = self._apply_resets(pol, a, p, y, rho_y, xp)
            r = cfg.gain[:, None] * (p - xp)
            out[pol][:, a:a + n] = r
            # the state entering the next chunk's first tick
            self.carried[pol] = (xp[:, -1] + h * (u[:, -1] + rho_last), r[:, -1].copy())

    def _free_response(self, p: np.ndarray, u: np.ndarray,
                       start: State) -> tuple[np.ndarray, np.ndarray]:
        """p̂ and ρ of the reset-free response from `start`, J × n each; fills the φ tables."""
        cfg = self.cfg
        h = self.step_s
        nj, n = p.shape
        s_p, s_rho = start
        y = np.empty((nj, n))
        y[:, 0] = s_p
        for gain in np.unique(cfg.gain):
            same_gain = np.flatnonzero(cfg.gain == gain)
            if n > 1:  # z_k = p̂_{k+1}: z_k = z_{k−1} − hK·z_{k−2} + e_k
                e = h * u[same_gain, :-1]
                e[:, 0] += h * s_rho[same_gain]
                e[:, 1:] += (h * gain) * p[same_gain, :-2]
                y[same_gain, 1:] = second_order(e, s_p[same_gain], h * float(gain))
            if gain not in self.tables or len(self.tables[gain][0]) < n + 1:
                self.tables[gain] = euler_phi_table(float(gain), h, max(n, self.chunk_size))
        rho_y = np.empty((nj, n))  # ρ of the reset-free response at each point
        rho_y[:, 0] = s_rho
        rho_y[:, 1:] = cfg.gain[:, None] * (p[:, :-1] - y[:, :-1])
        return y, rho_y

    def _apply_resets(self, pol: str, a: int, p: np.ndarray, y: np.ndarray,
                      rho_y: np.ndarray, xp: np.ndarray) -> np.ndarray:
        """Write the policy's p̂ into `xp` (y, or a copy of it); return its ρ at the last tick."""
        cfg = self.cfg
        nj, n = p.shape
        carried = self.carried.get(pol, (np.zeros(nj), np.zeros(nj)))
        rho_last = rho_y[:, -1].copy()
        for gi, grp in enumerate(self.groups):
            rows = grp.rows
            pos, kinds = self.chunk_resets(pol, gi, a, n)
            if len(pos) == 0 or pos[0] != 0:
                pos = np.concatenate([[0], pos])
                kinds = np.concatenate([[CARRIED], kinds])
            vp = np.where(kinds[None, :] == MOMENTUM, p[np.ix_(rows, pos)], 0.0)
            vr = np.zeros_like(vp)
            if kinds[0] == CARRIED:
                vp[:, 0], vr[:, 0] = carried[0][rows], carried[1][rows]
            dp = vp - y[np.ix_(rows, pos)]
            dr = vr - rho_y[np.ix_(rows, pos)]
            if not (np.any(dp) or np.any(dr)):
                continue
            which = _latest(pos, n)
            dist = np.arange(n) - pos[which]
            for gain in np.unique(cfg.gain[rows]):
                sub = np.flatnonzero(cfg.gain[rows] == gain)
                phi1, phi2 = self.tables[gain]
                d = np.minimum(dist, len(phi1) - 1)
                rr = rows[sub]
                corr = np.take(dp[sub], which, axis=1) * np.take(phi1, d)
                corr += np.take(dr[sub], which, axis=1) * np.take(phi2, d)
                corr += y[rr]
                corr[:, pos] = vp[sub]  # exactly the reset value there
                xp[rr] = corr
            if dist[-1] == 0:  # the chunk's last tick is a reset: ρ is the reset value
                rho_last[rows] = vr[:, -1]
            else:
                rho_last[rows] = cfg.gain[rows] * (p[rows, -2] - xp[rows, -2])
        return rho_last

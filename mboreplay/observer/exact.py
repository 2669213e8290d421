"""The exact preset's runner: the first-order observer solved exactly on every joint sample.

Between resets, x = p̂ follows x_{n+1} = e^{−KΔ}x_n + (b0 − b1)·w_n + b1·w_{n+1} with
w = u + K·p taken linear between samples (kernels.foh_coefficients). Per chunk:
1. `_carried_in`: each policy's state at the chunk's first point, one step on from the
   previous chunk's last point (none across a restart);
2. `_steps`: the decays λ = K·Δt and the input weights of every step;
3. the reset-free response y from the reference policy's state, once for all policies: in the
   fused closed form y = S/g with g = e^{ΣKΔ} (`FusedResponse`) while ΣKΔ stays below e^600,
   else by the blocked scan (`ScannedResponse`); its output K(p − y) is written in place;
4. per policy, each reset r that sets p̂ to v_r adds the decayed deviation:
   p̂_n = y_n + (v_r − y_r)·g_r/g_n from the latest reset, so r_n = K(p_n − y_n) −
   K·(v_r − y_r)·g_r/g_n: all chains at once from the policy's ResetPlan
   (`_flat_corrections`), or chain by chain (`_group_corrections`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from mboreplay.observer.kernels import MAX_EXPONENT, foh_coefficients, foh_weights, scan
from mboreplay.observer.resets import CARRIED, MOMENTUM, ResetPlan, flat_plan
from mboreplay.observer.run import Run
from mboreplay.timegrid import aligned_empty

if TYPE_CHECKING:
    from mboreplay.log import JointLog
    from mboreplay.observer.config import ObserverConfig
    from mboreplay.phases import Phases
    from mboreplay.robot import RobotModel

#: Joint rows per pass of the fused closed form (a 4 × 8192 block stays in cache).
ROWS = 4

Rows = slice | np.ndarray


@dataclass
class FusedResponse:
    """The reset-free p̂ of a chunk as y = S/g, g = e^{ΣKΔ} from the chunk's first point.

    g and 1/g have one row when the gain is uniform, else one per joint.
    """

    g: np.ndarray
    inv_g: np.ndarray
    sums: np.ndarray  # S, J × n
    uniform: bool

    def at(self, rows: Rows, cols: np.ndarray) -> np.ndarray:
        """The response y at the given joint rows and chunk points."""
        ig = self.inv_g if self.uniform else self.inv_g[rows]
        return self.sums[rows][:, cols] * ig[:, cols]

    def decayed(self, dev: np.ndarray, ka: np.ndarray, rows: Rows, pos: np.ndarray,
                counts: np.ndarray, t: np.ndarray) -> np.ndarray:
        """K·dev_r·e^{−K(t − t_r)} of each reset r at `pos`, held up to the next (`counts`)."""
        g_rows = self.g if self.uniform else self.g[rows]
        corr = np.repeat(dev * (ka * g_rows[:, pos]), counts, axis=1)
        corr *= self.inv_g if self.uniform else self.inv_g[rows]
        return corr


@dataclass
class ScannedResponse:
    """The reset-free p̂ of a chunk, y itself (from the blocked scan)."""

    y: np.ndarray  # J × n
    anchor: np.ndarray | None  # e^{−K(t − t_0)}, where it does not underflow
    uniform: bool

    def at(self, rows: Rows, cols: np.ndarray) -> np.ndarray:
        """The response y at the given joint rows and chunk points."""
        return self.y[rows][:, cols]

    def decayed(self, dev: np.ndarray, ka: np.ndarray, rows: Rows, pos: np.ndarray,
                counts: np.ndarray, t: np.ndarray) -> np.ndarray:
        """K·dev_r·e^{−K(t − t_r)} of each reset r at `pos`, held up to the next (`counts`)."""
        if self.anchor is not None:
            a_rows = self.anchor if self.uniform else self.anchor[rows]
            corr = np.repeat(dev * (ka / a_rows[:, pos]), counts, axis=1)
            corr *= a_rows
            return corr
        corr = np.repeat(dev * ka, counts, axis=1)
        corr *= np.exp(-ka * (t - np.repeat(t[pos], counts))[None, :])
        return corr


FreeResponse = FusedResponse | ScannedResponse


class ExactRun(Run):
    """The exact preset over a whole log; policies start (and restart) with p̂ = p."""

    init_kind = MOMENTUM

    def __init__(self, log: JointLog, robot: RobotModel, config: ObserverConfig,
                 phases: Phases | None, ticks: np.ndarray | None) -> None:
        super().__init__(log, robot, config, phases, ticks)
        gain = config.gain
        self.uniform = bool(np.all(gain == gain[0]))
        self.k_rows = gain[:1, None] if self.uniform else gain[:, None]  # K as a column
        self.plans: dict[str, ResetPlan] | None = None  # when every policy has one
        self.carried: dict[str, np.ndarray] = {}  # each policy's p̂ at the last chunk's end
        self.last_t = 0.0  # that point's time, s
        self.last_w = np.zeros(len(gain))  # and w there

    def prepare(self, edges: np.ndarray) -> None:
        """Flatten every policy's resets into a ResetPlan, if all of them allow one."""
        nj = len(self.cfg.joints)
        plans = {pol: flat_plan(self.resets[pol], self.groups, edges, nj)
                 for pol in self.cfg.policies}
        usable = {pol: plan for pol, plan in plans.items() if plan is not None}
        self.plans = usable if len(usable) == len(plans) else None

    def chunk(self, ci: int, a: int, p: np.ndarray, u: np.ndarray, t: np.ndarray,
              out: dict[str, np.ndarray]) -> None:
        """One chunk of every policy; `u` becomes w = u + K·p in place."""
        n = len(t)
        pols = self.cfg.policies
        ref = pols[0]
        starts = self._carried_in(a, p, u, t)
        lam, b01, b1 = self._steps(a, t)
        x0 = starts[ref] if starts else np.zeros(len(self.cfg.gain))
        r_free = out[ref][:, a:a + n]  # K(p − y): the reference policy's output without resets
        w = u
        free: FreeResponse
        if float(np.max(lam, initial=0.0)) * (n - 1) < MAX_EXPONENT:  # one block: fused
            free = self._fused_response(lam, b01, b1, p, w, x0, r_free)
        else:
            free = self._scanned_response(lam, b01, b1, p, w, x0, r_free, t)
        y_last = free.at(slice(None), np.array([n - 1]))[:, 0]
        for pol in (*pols[1:], ref):  # ref last: its corrections overwrite r_free in place
            res = out[pol][:, a:a + n]
            if isinstance(free, FusedResponse) and self.plans is not None:
                self.carried[pol] = self._flat_corrections(
                    self.plans[pol], ci, pol == ref, res, r_free, p, free, starts.get(pol),
                    y_last, t)
            else:
                self.carried[pol] = self._group_corrections(
                    pol, ci, a, res, r_free, p, free, starts.get(pol), y_last, t)
        self.last_t, self.last_w = t[-1], w[:, -1].copy()

    def _carried_in(self, a: int, p: np.ndarray, u: np.ndarray,
                    t: np.ndarray) -> dict[str, np.ndarray]:
        """Each policy's p̂ at the chunk's first point, one step on from the previous chunk.

        Empty for the first chunk. A restart at the chunk's first point overrides the step
        (never integrate across a gap); the restart's reset then sets the value.
        """
        if a == 0:
            return {}
        gain = self.cfg.gain
        restarts = self.grid.restarts
        i = int(np.searchsorted(restarts, a))
        step = 0.0 if i < len(restarts) and restarts[i] == a else float(t[0] - self.last_t)
        lam0 = self.k_rows[:, 0] * step
        c1, c2 = foh_coefficients(np.atleast_1d(lam0))
        f0 = step * (c1 - c2) * self.last_w + step * c2 * (u[:, 0] + gain * p[:, 0])
        return {pol: np.exp(-lam0) * self.carried[pol] + f0 for pol in self.cfg.policies}

    def _steps(self, a: int, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Per step of the chunk: λ = K·Δt, and the weights b0 − b1 of w_n and b1 of w_{n+1}.

        Steps into a restart are given Δt = 0: never integrate across a gap.
        """
        dt = np.diff(t)
        restarts = self.grid.restarts
        into = restarts[(restarts > a) & (restarts < a + len(t))] - a - 1
        dt[into] = 0.0
        return foh_weights(self.k_rows, dt[None, :])

    def _fused_response(self, lam: np.ndarray, b01: np.ndarray, b1: np.ndarray, p: np.ndarray,
                        w: np.ndarray, x0: np.ndarray, r_free: np.ndarray) -> FusedResponse:
        """The response y = S/g from x0, a few rows at a time (in cache); writes r_free = K(p − y).

        `w` holds u on entry and u + K·p on return.
        """
        gain = self.cfg.gain
        k = gain[:, None]
        nj = len(gain)
        n = lam.shape[1] + 1
        g = np.ones((lam.shape[0], n))
        np.exp(np.cumsum(lam, axis=1), out=g[:, 1:])
        sums = aligned_empty(nj, n, shift=1)  # the passes work on [:, 1:]
        sums[:, 0] = x0
        gb01 = np.multiply(g[:, 1:], b01, out=aligned_empty(g.shape[0], n - 1))
        gb1 = np.multiply(g[:, 1:], b1, out=aligned_empty(g.shape[0], n - 1))
        inv_g = 1.0 / g
        kig = self.k_rows * inv_g  # one row when the gain is uniform
        kp_rows = aligned_empty(min(ROWS, nj), n)
        f_rows = aligned_empty(min(ROWS, nj), n)[:, :-1]
        for r0 in range(0, nj, ROWS):
            rows = slice(r0, r0 + ROWS)
            g_rows = slice(None) if self.uniform else rows
            kp = np.multiply(k[rows], p[rows], out=kp_rows[:nj - r0])
            w[rows] += kp
            body = sums[rows, 1:]
            np.multiply(gb01[g_rows], w[rows, :-1], out=body)
            body += np.multiply(gb1[g_rows], w[rows, 1:], out=f_rows[:nj - r0])
            body[:, 0] += x0[rows]
            np.cumsum(body, axis=1, out=body)
            np.multiply(sums[rows], kig[g_rows], out=r_free[rows])
            np.subtract(kp, r_free[rows], out=r_free[rows])
        return FusedResponse(g, inv_g, sums, self.uniform)

    def _scanned_response(self, lam: np.ndarray, b01: np.ndarray, b1: np.ndarray,
                          p: np.ndarray, w: np.ndarray, x0: np.ndarray, r_free: np.ndarray,
                          t: np.ndarray) -> ScannedResponse:
        """The response y from x0 by the blocked scan (ΣKΔ too large for one block); writes r_free.

        `w` holds u on entry and u + K·p on return.
        """
        gain = self.cfg.gain
        k = gain[:, None]
        kp = k * p
        w += kp
        f = b01 * w[:, :-1]
        f += b1 * w[:, 1:]
        y = scan(lam, f, x0)
        np.multiply(k, y, out=r_free)
        np.subtract(kp, r_free, out=r_free)
        span = float(np.max(gain)) * float(t[-1] - t[0])
        anchor = np.exp(-self.k_rows * (t - t[0])[None, :]) if span < MAX_EXPONENT else None
        return ScannedResponse(y, anchor, self.uniform)

    def _group_corrections(self, pol: str, ci: int, a: int, res: np.ndarray,
                           r_free: np.ndarray, p: np.ndarray, free: FreeResponse,
                           start: np.ndarray | None, y_last: np.ndarray,
                           t: np.ndarray) -> np.ndarray:
        """One policy's output for a chunk, chain by chain; returns its p̂ at the chunk's end.

        `start` is the policy's state carried in (None in the first chunk). For the reference
        policy `res` is `r_free` itself.
        """
        k = self.cfg.gain[:, None]
        n = len(t)
        is_ref = pol == self.cfg.policies[0]
        done = np.zeros(len(self.cfg.gain), dtype=bool)
        x_last = y_last.copy()
        for gi, grp in enumerate(self.groups):
            sel = grp.sel
            lo, hi = self.cuts[pol][gi][ci], self.cuts[pol][gi][ci + 1]
            resets = self.resets[pol][gi]
            pos, kinds = resets.pos[lo:hi] - a, resets.kind[lo:hi]
            lead = start is not None and (hi == lo or pos[0] != 0)
            if lead and hi == lo and is_ref:
                continue  # carried in from the reference state itself: no deviation
            if lead:
                pos = np.concatenate(([0], pos))
                kinds = np.concatenate(([CARRIED], kinds))
            p_sel = p[sel]
            vals = np.where(kinds == MOMENTUM, p_sel[:, pos], 0.0)
            if lead and start is not None:
                vals[:, 0] = start[sel]
            dev = vals - free.at(sel, pos)
            if not dev.any():
                continue
            ends = np.empty(len(pos) + 1, dtype=pos.dtype)
            ends[:-1] = pos
            ends[-1] = n
            counts = ends[1:] - pos  # points held by each reset, up to the next
            ka = self.k_rows if self.uniform else self.k_rows[sel]
            corr = free.decayed(dev, ka, sel, pos, counts, t)
            block = res[sel] if isinstance(sel, slice) else corr
            np.subtract(r_free[sel], corr, out=block)
            block[:, pos] = k[sel] * (p_sel[:, pos] - vals)  # exact at the resets
            if not isinstance(sel, slice):
                res[sel] = block
            last_pos = pos[-1]
            x_last[sel] = y_last[sel] + dev[:, -1] * np.exp(
                -ka[:, 0] * (t[-1] - t[last_pos]))
            done[grp.rows] = True
        if not is_ref:
            for grp in self.groups:
                if not done[grp.rows].any():
                    res[grp.sel] = r_free[grp.sel]
        return x_last

    def _flat_corrections(self, plan: ResetPlan, ci: int, is_ref: bool, res: np.ndarray,
                          r_free: np.ndarray, p: np.ndarray, free: FusedResponse,
                          start: np.ndarray | None, y_last: np.ndarray,
                          t: np.ndarray) -> np.ndarray:
        """One policy's output for a fused chunk, all chains at once; returns its end state.

        The same arithmetic as `_group_corrections`, on the plan's entries: the deviation
        v_r − y_r at every reset, its decayed effect held by one `np.repeat`, and the exact
        value written at the resets of every chain with a nonzero deviation.
        """
        gain = self.cfg.gain
        nj, n = r_free.shape
        uniform = free.uniform
        lo, hi = plan.bounds[ci], plan.bounds[ci + 1]
        flat, cols, rows = plan.flat[lo:hi], plan.col[lo:hi], plan.row[lo:hi]
        p_at = p.ravel().take(flat)
        vals = np.where(plan.momentum[lo:hi], p_at, 0.0)
        if start is not None:
            lead = np.flatnonzero(plan.lead[lo:hi])
            vals[lead] = start[rows[lead]]
        ig_at = free.inv_g[0].take(cols) if uniform else free.inv_g.ravel().take(flat)
        dev = vals - free.sums.ravel().take(flat) * ig_at
        active = np.logical_or.reduceat(dev != 0, plan.group_first[ci])
        if not active.any():
            if not is_ref:
                np.copyto(res, r_free)
            return y_last.copy()
        ka = gain[:1] if uniform else gain.take(rows)
        g_at = free.g[0].take(cols) if uniform else free.g.ravel().take(flat)
        hold = np.repeat(dev * (ka * g_at), plan.count[lo:hi]).reshape(nj, n)
        hold *= free.inv_g
        np.subtract(r_free, hold, out=res)  # res is r_free itself for the reference policy
        exact = gain.take(rows) * (p_at - vals)  # exact at the resets
        if active.all():
            res[rows, cols] = exact
        else:
            on = np.repeat(active, plan.group_len[ci])
            res[rows[on], cols[on]] = exact[on]
        last = plan.row_last[ci]
        row_gain = gain[:1] if uniform else gain
        moved = y_last + dev[last] * np.exp(-row_gain * (t[-1] - t[cols[last]]))
        row_on = np.repeat(active, plan.group_rows)
        return np.where(row_on, moved, y_last)

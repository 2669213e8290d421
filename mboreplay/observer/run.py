"""What both runners share: one replay's inputs per chunk, its chains and their resets.

A `Run` finds the gaps and the grid, groups the joints by chain (a leg resets as one), lists
each policy's resets per chain, and walks the grid in chunks of CHUNK points: for each it
computes p and u = τ + τ_f − β with the batch dynamics (mboreplay.dynamics), and hands them to
the preset's runner (`chunk`: mboreplay.observer.exact or .euler), which writes every policy's
output and carries its state into the next chunk. Last, the `swing` windows are zeroed and the
stale points set to NaN.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import TYPE_CHECKING

import numpy as np

from mboreplay.errors import ObserverError
from mboreplay.observer.grid import observer_grid
from mboreplay.observer.resets import JointGroup, Resets, reset_points, waiting_until
from mboreplay.timegrid import aligned_empty, first_at_or_after, segment_starts

if TYPE_CHECKING:
    from mboreplay.log import JointLog
    from mboreplay.observer.config import ObserverConfig
    from mboreplay.phases import Phases
    from mboreplay.robot import RobotModel

#: Grid points per chunk (read when a run is created, so a test may change it).
CHUNK = 8192


class Run(ABC):
    """One replay: inputs prepared per chunk, and the per-policy states carried between chunks."""

    #: The kind of the reset at each restart (resets.MOMENTUM or resets.ZERO).
    init_kind: int

    def __init__(self, log: JointLog, robot: RobotModel, config: ObserverConfig,
                 phases: Phases | None, ticks: np.ndarray | None) -> None:
        from mboreplay.dynamics import BatchDynamics
        from mboreplay.quadsdk_leg import EstimatorDynamics

        self.log = log
        self.cfg = config
        self.chunk_size = CHUNK
        joints = config.joints
        if tuple(log.joints) != joints:
            raise ObserverError(f"the configuration names joints {list(joints)}, the log "
                                f"{list(log.joints)}")
        # the compiled pass reads the log's columns and writes σ·p and −σ·β in the log's order
        self.dyn: BatchDynamics | EstimatorDynamics
        if config.dynamics == "quad-sdk-estimator":
            self.dyn = EstimatorDynamics(joints, robot.legs, config.signs)
        else:
            self.dyn = BatchDynamics(robot, [robot.v_index[n] for n in joints], config.signs,
                                     -config.signs)
        seg_starts, self.gaps = segment_starts(log.t, log.meta.gaps)
        self.grid = observer_grid(log, config.rate_hz, ticks, seg_starts)
        needs_phases = [p for p in config.policies if p != "none"]
        if needs_phases and phases is None:
            raise ObserverError(f"reset policies {needs_phases} need gait phases, and this "
                                "robot has none (no legs): run it with --reset none")
        self.groups: list[JointGroup] = []
        covered: set[int] = set()
        for chain in robot.chains:
            rows = np.array([log.joint_index(n) for n in chain.joints])
            leg = chain.name if phases is not None and chain.name in phases.legs else None
            self.groups.append(JointGroup(rows, leg))
            covered.update(rows.tolist())
        rest = [i for i in range(len(joints)) if i not in covered]
        if rest:
            self.groups.append(JointGroup(np.array(rest), None))
        self.resets: dict[str, list[Resets]] = {}
        for pol in config.policies:
            self.resets[pol] = []
            for grp in self.groups:
                lo = td = None
                if grp.leg is not None and phases is not None:
                    lo, td = phases.legs[grp.leg].lift_off_s, phases.legs[grp.leg].touchdown_s
                self.resets[pol].append(reset_points(pol, self.grid.t, self.grid.restarts,
                                                     self.init_kind, lo, td, config.window_s,
                                                     config.window_from))
        if config.wait_for_plan:
            plan = log.stream("local_plan") or log.stream("contact_plan")
            # a log with no plan at all: nothing to wait for (and no phases to re-zero by)
            start = 0 if plan is None or not len(plan) else int(
                min(first_at_or_after(self.grid.t, plan.t[:1])[0], len(self.grid.t) - 1))
            self.resets = {pol: [waiting_until(rs, start) for rs in per_group]
                           for pol, per_group in self.resets.items()}
        self.cuts: dict[str, list[list[int]]] = {}  # set by run()

    def inputs(self, a: int, b: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """p, u = τ + τ_f − β (observer convention, J × n) and t for grid points [a, b)."""
        log, cfg = self.log, self.cfg
        if self.grid.kind == "samples":
            q, qd, tau = log.q[a:b].T, log.qd[a:b].T, log.tau[a:b].T
        else:
            rows = self.grid.sample[a:b]
            q, qd, tau = (np.take(x, rows, axis=0).T for x in (log.q, log.qd, log.tau))
        p, u = self.dyn.momentum_beta_rows(q, qd)  # σ·p and −σ·β
        u += tau * (cfg.torque_factor * cfg.signs)[:, None]
        fr = cfg.friction
        if np.any(fr.coulomb) or np.any(fr.viscous):
            qd_o = qd * cfg.signs[:, None]
            if np.any(fr.coulomb):
                u += fr.coulomb[:, None] * fr.coulomb_sign(qd_o)
            if np.any(fr.viscous):
                u += fr.viscous[:, None] * qd_o
        return p, u, self.grid.t[a:b]

    def run(self) -> dict[str, np.ndarray]:
        """τ̂_ext per policy, J × M."""
        m = len(self.grid.t)
        nj = len(self.cfg.joints)
        out = {pol: aligned_empty(nj, m) for pol in self.cfg.policies}
        # each (policy, group)'s reset slice for every chunk, found once rather than per chunk
        edges = np.append(np.arange(0, m, self.chunk_size), m)
        self.cuts = {pol: [np.searchsorted(rs.pos, edges).tolist() for rs in self.resets[pol]]
                     for pol in self.cfg.policies}
        self.prepare(edges)
        for ci, a in enumerate(range(0, m, self.chunk_size)):
            b = min(m, a + self.chunk_size)
            p, u, t = self.inputs(a, b)
            self.chunk(ci, a, p, u, t, out)
        for pol in self.cfg.policies:
            res = out[pol]
            for grp, rs in zip(self.groups, self.resets[pol], strict=True):
                if rs.zeroed:  # every index of the windows (overlaps repeat: harmless)
                    starts, ends = np.array(rs.zeroed, dtype=np.int64).T
                    length = ends - starts
                    into = np.repeat(starts - np.cumsum(length) + length, length)
                    into += np.arange(len(into))
                    res[np.ix_(grp.rows, into)] = 0.0
            if not self.grid.valid.all():
                res[:, ~self.grid.valid] = np.nan
        return out

    def prepare(self, edges: np.ndarray) -> None:  # noqa: B027 (optional hook)
        """Work done once before the first chunk; chunks are [edges[c], edges[c + 1])."""

    @abstractmethod
    def chunk(self, ci: int, a: int, p: np.ndarray, u: np.ndarray, t: np.ndarray,
              out: dict[str, np.ndarray]) -> None:
        """Chunk `ci` (grid points [a, a + n)) for every policy, written into `out` (J × M).

        `u` is the runner's to overwrite.
        """

    def chunk_resets(self, pol: str, gi: int, a: int, n: int) -> tuple[np.ndarray, np.ndarray]:
        """Reset positions (chunk-relative) and kinds of group `gi` inside [a, a + n)."""
        rs = self.resets[pol][gi]
        size = self.chunk_size
        if pol in self.cuts and a % size == 0 and n == min(size, len(self.grid.t) - a):
            cut = self.cuts[pol][gi]
            lo, hi = cut[a // size], cut[a // size + 1]
        else:
            lo, hi = np.searchsorted(rs.pos, [a, a + n])
        return rs.pos[lo:hi] - a, rs.kind[lo:hi]

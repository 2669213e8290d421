"""The observer's entry point: `observe` runs a configuration over a log, into an Estimate.

It picks the runner of the configuration's preset (mboreplay.observer.exact for every sample,
mboreplay.observer.euler for a fixed rate), runs every reset policy in one pass, and returns
τ̂_ext per policy on the runner's grid with what a reader of it needs: the grid's validity and
restarts, the gaps, and the planned stance per leg on the same grid.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from mboreplay.errors import ConfigError, ObserverError
from mboreplay.observer.config import ObserverConfig
from mboreplay.observer.euler import EulerRun
from mboreplay.observer.exact import ExactRun
from mboreplay.observer.run import Run

if TYPE_CHECKING:
    from mboreplay.log import JointLog
    from mboreplay.phases import Phases
    from mboreplay.robot import RobotModel


@dataclass
class Estimate:
    """τ̂_ext per policy on the observer's time grid (every sample, or its ticks)."""

    t: np.ndarray  # (M,) s from the log start
    joints: tuple[str, ...]
    tau_ext: dict[str, np.ndarray]  # policy → (M, J) Nm, observer convention (config.signs)
    sample: np.ndarray  # (M,) the joint sample each point used
    valid: np.ndarray  # (M,) False where the state was stale (inside a gap): NaN there
    restarts: np.ndarray  # grid indices where every policy restarted (start, after gaps)
    gaps: list[tuple[float, float]]  # (last sample before, first after), s
    grid: str  # "samples", "ticks:logged" or "ticks:uniform"
    config: ObserverConfig
    stance: dict[str, np.ndarray] = field(default_factory=dict)  # leg → (M,) planned stance
    legs: dict[str, tuple[str, ...]] = field(default_factory=dict)  # leg → its joints

    @property
    def rate_hz(self) -> float:
        """Mean rate of the output grid."""
        return float((len(self.t) - 1) / (self.t[-1] - self.t[0])) if len(self.t) > 1 else 0.0


def observe(
    log: JointLog,
    robot: RobotModel,
    config: ObserverConfig,
    phases: Phases | None = None,
    *,
    ticks: str = "auto",
) -> Estimate:
    """Run the observer over a log for every policy of `config` (see mboreplay.observer).

    `ticks` (fixed-rate presets only): "logged" uses the stamps of the log's logged observer
    (the robot's own ticks), "uniform" a grid at the rate from the first sample, "auto" the
    first when the log has them.
    """
    tick_t = None
    if config.rate_hz is not None and ticks in ("auto", "logged"):
        logged = log.stream("observer_logged")
        if logged is not None and len(logged):
            tick_t = logged.t
        elif ticks == "logged":
            raise ObserverError("ticks=logged needs the observer_logged stream")
    elif ticks not in ("auto", "logged", "uniform"):
        raise ConfigError(f"ticks: {ticks!r}; choose auto, logged or uniform")
    if len(log) < 2:
        raise ObserverError(f"{(log.meta.path or 'the log')}: {len(log)} joint samples; "
                            "the observer needs at least 2")
    runner: type[Run] = EulerRun if config.rate_hz is not None else ExactRun
    run = runner(log, robot, config, phases, tick_t)
    res = run.run()
    grid = run.grid
    stance = phases.stance(grid.t) if phases is not None else {}
    return Estimate(
        t=grid.t,
        joints=config.joints,
        tau_ext={pol: r.T for pol, r in res.items()},
        sample=grid.sample,
        valid=grid.valid,
        restarts=grid.restarts,
        gaps=run.gaps,
        grid=grid.kind,
        config=config,
        stance=stance,
        legs={g.leg: tuple(config.joints[i] for i in g.rows) for g in run.groups if g.leg},
    )

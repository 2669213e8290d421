"""One log, analysed once for everything the report shows.

Each log is replayed once (`mboreplay.events.prepare`: the `none`, `swing` and `match`
policies together), its events found at the reaction's threshold for each, the reaction
checked against the controller's logged decisions (`mboreplay.check`, on the robot's logged
estimates), and its power, speed, split and outcome measured (`mboreplay.performance`,
`mboreplay.outcome`). The figures and tables read these; nothing is replayed twice.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from mboreplay.errors import MboreplayError
from mboreplay.outcome import hip_offsets, outcome
from mboreplay.performance import is_walking, performance, truth_intervals
from mboreplay.tables import Run

if TYPE_CHECKING:
    from collections.abc import Mapping
    from pathlib import Path

    from mboreplay.events import Events, Prepared
    from mboreplay.log import JointLog
    from mboreplay.outcome import Outcome
    from mboreplay.performance import Interval, Margins, Performance
    from mboreplay.reaction import ReactionParams

POLICIES = ("none", "swing", "match")
KINDS = ("hip", "knee")


@dataclass
class LogAnalysis:
    """A log and everything the report computed from it (None where it does not apply)."""

    path: Path
    name: str  # as the page shows it: relative to the argument that named it
    log: JointLog
    walking: bool
    prepared: Prepared | None = None
    events: dict[str, Events] = field(default_factory=dict)  # policy → events
    check: dict[str, Any] | None = None
    check_note: str | None = None
    performance: Performance | None = None
    outcome: Outcome | None = None
    hips: dict[str, np.ndarray] = field(default_factory=dict)
    retractions: dict[str, list[tuple[float, float]]] = field(default_factory=dict)
    fit: dict[str, Any] | None = None  # free-swing residual per joint (with --params)

    @property
    def truth(self) -> dict[str, Any] | None:
        """The bench's recorded truth (scenario, controller, obstacles), or None."""
        tp = self.log.meta.truth_params
        return tp if isinstance(tp, dict) and "scenario" in tp else None

    def run(self) -> Run:
        """What the tables need of this log."""
        truth = self.truth
        swing = self.events.get("swing")
        classes: Counter[str] = Counter(
            e.cls for e in (swing.events if swing else []) if e.obstructed and e.cls)
        return Run(self.name, self.path.name.split(".")[0],
                   None if truth is None else str(truth["scenario"]),
                   None if truth is None else str(truth.get("controller")),
                   self.performance, self.outcome, classes,
                   None if truth is None else _variant(truth))


def _variant(truth: dict[str, Any]) -> str:
    """The robot estimator's variant a bench log records (older logs: as coded)."""
    obs = truth.get("observer")
    return str(obs.get("variant", "as-coded")) if isinstance(obs, dict) else "as-coded"


def event_intervals(events: Events, end_s: float) -> list[Interval]:
    """Each obstructed swing's [onset, touchdown] (the log's end if it has none)."""
    return [(float(e.t_onset), float(e.t_touchdown if e.t_touchdown is not None else end_s))
            for e in events.events if e.obstructed and e.t_onset is not None]


def analyse(path: Path, name: str, log: JointLog, *, threshold_nm: float,
            reaction: ReactionParams, margins: Margins, replay_options: Mapping[str, Any],
            fit_against: Mapping[str, Any] | None = None,
            truth_nm: float | None = None) -> LogAnalysis:
    """Analyse one log (see the module docstring).

    `replay_options` go to the replay (model, params, preset, lock); `fit_against`, when
    given, are the options of a second replay (the model's own parameters) that the
    free-swing residual of `replay_options`' parameters is compared with.
    """
    from mboreplay.events import TRUTH_NM, prepare
    from mboreplay.robot import model_for_log

    prepared = prepare(log, policies=POLICIES, truth_nm=TRUTH_NM if truth_nm is None
                       else truth_nm, **replay_options)
    walking = is_walking(prepared.phases)
    out = LogAnalysis(path, name, log, walking, prepared)
    if not walking:
        return out
    out.events = {pol: prepared.events(pol, threshold_nm, KINDS) for pol in POLICIES}
    robot = model_for_log(replay_options.get("model"), log, lock=replay_options.get("lock"))
    out.hips = hip_offsets(robot)
    out.check, out.check_note = _check(log, prepared, reaction)
    out.retractions = _logged_retractions(log, prepared)
    truth = truth_intervals(log)
    end_s = float(log.t[-1]) if len(log.t) else 0.0
    intervals = truth if truth is not None else event_intervals(out.events["swing"], end_s)
    out.performance = performance(log, prepared.phases, intervals,
                                  "truth" if truth is not None else "events", margins)
    out.outcome = outcome(log, out.hips, out.performance.walking_from_s, margins)
    if fit_against is not None:
        reference = prepare(log, policies=("swing",), **fit_against)
        out.fit = {"params": free_swing_rms(prepared, out.events["swing"]),
                   "model": free_swing_rms(reference, out.events["swing"])}
    return out


def _check(log: JointLog, prepared: Prepared,
           reaction: ReactionParams) -> tuple[dict[str, Any] | None, str | None]:
    """The reaction on the robot's logged estimates against its logged decisions."""
    from mboreplay.check import check, logged_estimates

    try:
        est = logged_estimates(log, prepared.legs)
        return check(log, prepared.legs, est, reaction), None
    except MboreplayError as err:
        return None, " ".join(str(err).split())


def _logged_retractions(log: JointLog,
                        prepared: Prepared) -> dict[str, list[tuple[float, float]]]:
    """Leg → the retraction intervals (s) read back from control/joint_command."""
    from mboreplay.decisions import retracting
    from mboreplay.plan import to_ns
    from mboreplay.reaction import flag_intervals

    flags = retracting(log, prepared.legs)
    cmd = log.stream("command")
    if not flags or cmd is None:
        return {}
    ticks = to_ns(cmd.t)
    return {leg: flag_intervals(ticks, f) for leg, f in flags.items()}


def free_swing_rms(prepared: Prepared, events: Events) -> dict[str, float | None]:
    """Per leg joint, the RMS τ̂ (swing policy, Nm) over that leg's contact-free swings.

    After the reset window, where nothing touches the leg, τ̂ is the model's torque error and
    the noise (contact-free: no truth contact, or without truth no detected event).
    """
    t, tau = prepared.t, prepared.tau["swing"]
    keep = {leg: np.zeros(len(t), dtype=bool) for leg in prepared.legs}
    for e in events.events:
        free = (e.truth_contact is False) if e.truth_contact is not None else not e.obstructed
        if free and e.t_touchdown is not None and e.leg in keep:
            a, b = np.searchsorted(t, [e.t_liftoff + prepared.window_s, e.t_touchdown])
            keep[e.leg][int(a):int(b)] = True
    out: dict[str, float | None] = {}
    for leg, joints in prepared.legs.items():
        for name in joints:
            col = tau[keep[leg], prepared.joints.index(name)]
            col = col[np.isfinite(col)]
            out[name] = round(float(np.sqrt(np.mean(col * col))), 6) if len(col) else None
    return out

"""What `regress` computes on one log: the stages' results summed up per leg, as plain data.

One replay per log (the configured preset, with the `swing` policy the reaction reads), and
from it, per leg: the events of each policy (count, trigger times, peaks, joints, classes), the
offline decisions (the reaction's retraction intervals), the check against the logged
decisions (agreement and mismatching swings) and robust summaries of τ̂ (quantiles per joint
and phase, stance or swing). `Stages` holds every choice, and is plain picklable data: the same
task runs in this process, in a process pool or on a Dask worker (`summarise_path`).

Floats are kept to `DIGITS` significant digits, the baseline's fixed formatting, so a summary
compares with the baseline it is written to exactly as it will read back.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from mboreplay.errors import MboreplayError, ReplayError
from mboreplay.reaction import ReactionParams

if TYPE_CHECKING:
    from collections.abc import Mapping, Sequence

    from mboreplay.events import Events
    from mboreplay.log import JointLog
    from mboreplay.replay import ReplayResult

#: Significant digits of every float in a summary (and so in a baseline).
DIGITS = 10
#: Leg joints by position (Spirit, Quad-SDK: abad, hip, knee).
LEG_JOINT_KINDS = ("abad", "hip", "knee")
#: The policy the reaction reads (the robot re-zeroes at swing start).
REACTION_POLICY = "swing"
DEFAULT_POLICIES = ("none", "swing")


def rounded(x: float | None) -> float | None:
    """`x` to DIGITS significant digits; None for None and non-finite values."""
    if x is None or not math.isfinite(x):
        return None
    return float(f"{x:.{DIGITS}g}")


@dataclass(frozen=True)
class Reading:
    """How logs are read (mboreplay.ingest options); paths absolute, for other processes."""

    profile: str | None = None
    msg_dirs: tuple[str, ...] = ()
    distro: str | None = None
    allow_partial: bool = False
    use_cache: bool = True
    strict: bool = False

    def read(self, path: str | Path) -> JointLog:
        """Ingest one log with these options (the cache where `use_cache`)."""
        from mboreplay.ingest import ingest

        return ingest(path, self.profile, allow_partial=self.allow_partial,
                      msg_dirs=self.msg_dirs, distro=self.distro, use_cache=self.use_cache,
                      strict=self.strict)


@dataclass(frozen=True)
class Stages:
    """Every choice behind a log's summary (see the module docstring); SI units."""

    reading: Reading = field(default_factory=Reading)
    model: str | None = None
    lock: tuple[tuple[str, float], ...] = ()
    preset: str = "exact"
    policies: tuple[str, ...] = DEFAULT_POLICIES
    gain: Any = None  # K_O, 1/s, as [replay] gain takes it
    window_ms: float | None = None
    phases: str | None = None
    params: str | None = None
    reaction: ReactionParams = field(default_factory=ReactionParams)
    threshold_nm: float = 2.0
    kinds: tuple[str, ...] = ("hip", "knee")
    quantiles: tuple[float, ...] = (0.05, 0.5, 0.95)
    check_tolerance_ms: float = 2.0  # the check's entry/exit tolerance (one control tick)

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any], reading: Reading, model: str | None = None,
                    lock: Mapping[str, float] | None = None) -> Stages:
        """The stages a configuration (mboreplay.config) asks for; relative paths resolved."""
        rp = cfg["replay"]
        thr = cfg["events"]["threshold_nm"]
        params = rp["params"]
        return cls(
            reading=reading, model=absolute_path(model), lock=tuple(sorted((lock or {}).items())),
            preset=rp["preset"], policies=tuple(rp["reset"] or DEFAULT_POLICIES),
            gain=rp["gain"], window_ms=rp["window_ms"], phases=rp["phases"],
            params=params if params in (None, "truth") else absolute_path(params),
            reaction=ReactionParams.from_config(cfg["reaction"]),
            threshold_nm=float(cfg["reaction"]["tau_contact_start"] if thr is None else thr),
            quantiles=tuple(cfg["regress"]["quantiles"]),
        )


def absolute_path(spec: str | None) -> str | None:
    """A path that exists, made absolute: a worker may run in another directory.

    A name (a shipped profile or model) stays as it is.
    """
    if spec is None or not Path(spec).exists():
        return spec
    return str(Path(spec).resolve())


def summarise_path(path: str, stages: Stages) -> tuple[dict[str, Any] | None, str | None]:
    """The task of one log: (summary, None), or (None, the error).

    The error of a log that cannot be read or replayed (a project error: bad input); anything
    else is a bug, and raises.
    """
    try:
        return summarise(stages.reading.read(path), stages), None
    except MboreplayError as err:
        return None, " ".join(str(err).split())


def summarise(log: JointLog, stages: Stages) -> dict[str, Any]:
    """One log's summary per leg (see the module docstring)."""
    from mboreplay.check import check_result, estimates_of
    from mboreplay.events import prepared_from
    from mboreplay.replay import replay
    from mboreplay.robot import model_for_log

    robot = model_for_log(stages.model, log, lock=dict(stages.lock))
    policies = (tuple(dict.fromkeys((*stages.policies, REACTION_POLICY))) if robot.is_legged
                else ("none",))
    res = replay(log, stages.model, params=stages.params, preset=stages.preset,
                 policies=policies, gain=stages.gain, window_ms=stages.window_ms,
                 phases=stages.phases, lock=dict(stages.lock))
    legs = {leg: tuple(joints) for leg, joints in res.legs.items()}
    notes: list[str] = []
    events: dict[str, Events] = {}
    if res.phases is not None:
        prepared = prepared_from(log, res, policies=policies)
        events = {pol: prepared.events(pol, stages.threshold_nm, stages.kinds)
                  for pol in policies}
    else:
        notes.append("events: no gait phases")
    check = None
    if legs and REACTION_POLICY in res.estimate.tau_ext:
        try:
            check = check_result(log, legs, estimates_of(res.estimate, legs, "replayed"),
                                 stages.reaction, stages.check_tolerance_ms)
        except ReplayError as err:
            notes.append(f"decisions and check: {' '.join(str(err).split())}")
    out_legs = {}
    for leg, joints in (legs or {"-": tuple(res.estimate.joints)}).items():
        rec: dict[str, Any] = {"tau_ext": _tau_summary(res, leg, joints, stages.quantiles)}
        if events:
            rec["events"] = {pol: _events_summary(ev, leg) for pol, ev in events.items()}
        if check is not None:
            rec["decisions"] = {"retractions": [[rounded(a), rounded(b)]
                                                for a, b in check.retractions.get(leg, [])]}
            mine = [s for s in check.swings if s.leg == leg]
            rec["check"] = {
                "swings": len(mine), "agree": sum(s.agree for s in mine),
                "mismatches": [{"swing": s.swing, "kind": s.kind,
                                "tick_s": rounded(s.why.tick_s if s.why else None)}
                               for s in mine if not s.agree]}
        out_legs[leg] = rec
    return {
        "content_hash": log.meta.content_hash or None,
        "duration_s": rounded(float(log.t[-1] - log.t[0])) if len(log.t) else 0.0,
        "preset": res.estimate.config.preset,
        "agreement": None if check is None else rounded(check.agreement),
        "notes": notes,
        "legs": out_legs,
    }


def quantile_name(q: float) -> str:
    """0.05 → "p5", 0.5 → "p50", 0.999 → "p99.9"."""
    return f"p{round(q * 100, 6):g}"


def _tau_summary(res: ReplayResult, leg: str, joints: Sequence[str],
                 quantiles: Sequence[float]) -> dict[str, Any]:
    """Policy → joint kind → phase → quantile of τ̂ (Nm; None where no point is valid)."""
    est = res.estimate
    stance = est.stance.get(leg)
    masks = ({"stance": stance, "swing": ~stance} if stance is not None
             else {"all": np.ones(len(est.t), dtype=bool)})
    kinds = LEG_JOINT_KINDS if len(joints) == len(LEG_JOINT_KINDS) else tuple(joints)
    out: dict[str, Any] = {}
    for pol, tau in est.tau_ext.items():
        per: dict[str, Any] = {}
        for kind, joint in zip(kinds, joints, strict=True):
            col = tau[:, est.joints.index(joint)]
            ok = est.valid & np.isfinite(col)
            per[kind] = {}
            for phase, mask in masks.items():
                vals = col[ok & mask]
                qs = np.quantile(vals, quantiles) if len(vals) else [None] * len(quantiles)
                per[kind][phase] = {quantile_name(q): rounded(None if v is None else float(v))
                                    for q, v in zip(quantiles, qs, strict=True)}
        out[pol] = per
    return out


def _events_summary(events: Events, leg: str) -> dict[str, Any]:
    """A leg's swings and obstructed ones: trigger time (s), peak (Nm), joint, class."""
    mine = [e for e in events.events if e.leg == leg]
    hits = [e for e in mine if e.obstructed]
    return {"swings": len(mine), "count": len(hits),
            "triggers": [{"t_s": rounded(e.t_trigger), "peak_nm": rounded(e.peak_nm),
                          "joint": e.joint, "class": e.cls, "swing": e.swing} for e in hits]}

"""Observer replay of a log: the library function behind `mboreplay replay`, its metrics, exports.

`replay(log, ...)` resolves the model (Spirit for Quad-SDK logs), applies parameters (a file, or
the true ones a bench log records), finds the gait phases, runs the observer for every reset
policy (mboreplay.observer) and scores the result:

- `vs_logged`: against the robot's own observer (stream `observer_logged`), in the robot's sign
  convention (Quad-SDK's for 3-joint legs);
- `vs_truth`: against the simulator's external torque (stream `truth_tau_ext`, log convention,
  plus the floor's share `truth_tau_ground` when the log has it: the observer estimates every
  external torque, and a foot that scuffs the floor in planned swing is one), converted to the
  replay's output convention, split into swing and stance;
- `early_swing_bias`: the mean |τ̂| 30–130 ms after lift-off, on swings the truth says are
  contact-free, with the floor too when the log says (all swings when the log has no truth): how
  much stance torque leaks into swing.

Comparisons skip a warm-up of 10/K_O after the start and after every restart, where a replay
that cannot know the robot's initial state may still differ from it.

`write_output(result, path)` writes the table (`.parquet`, `.csv`, `.npz`) or an MCAP file
(`.mcap`) with the estimates and phases as ROS 2 topics on the input's time base.
"""

from __future__ import annotations

import itertools
import json
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from mboreplay.atomic import write_atomically
from mboreplay.errors import ModelMismatchError, ReplayError
from mboreplay.observer import (
    QUAD_SDK_SIGNS,
    Estimate,
    Friction,
    make_config,
    observe,
    per_joint,
)
from mboreplay.phases import TOL_S, Phases, detect_phases, latest_at_or_before

if TYPE_CHECKING:
    from collections.abc import Mapping, Sequence

    from mboreplay.log import JointLog
    from mboreplay.params import Params
    from mboreplay.robot import RobotModel

__all__ = [
    "ReplayError",
    "ReplayResult",
    "compare_logged",
    "compare_truth",
    "early_swing_bias",
    "replay",
    "resolve_params",
    "write_output",
]

#: early_swing_bias window after lift-off, s.
BIAS_WINDOW_S = (0.030, 0.130)
WARMUP_TIME_CONSTANTS = 10.0
TABLE_SUFFIXES = (".parquet", ".csv", ".npz")
OUTPUT_SUFFIXES = (*TABLE_SUFFIXES, ".mcap")
TOPIC_PREFIX = "/mboreplay/tau_ext/"
PHASES_TOPIC = "/mboreplay/phases"


@dataclass
class ReplayResult:
    """An observer replay and its scores."""

    log_path: str | None
    model: str
    params: str | None
    estimate: Estimate
    phases: Phases | None
    legs: dict[str, list[str]]
    vs_logged: dict[str, Any] | None
    vs_truth: dict[str, Any] | None
    early_swing_bias: dict[str, Any] | None
    start_ns: int
    torque_factor_source: str
    warnings: list[str]

    def table(self) -> dict[str, np.ndarray]:
        """Columns: `time` (s from the log start), then `tau_ext.<policy>.<joint>` (Nm)."""
        est = self.estimate
        cols: dict[str, np.ndarray] = {"time": est.t}
        for pol, values in est.tau_ext.items():
            for j, name in enumerate(est.joints):
                cols[f"tau_ext.{pol}.{name}"] = values[:, j]
        return cols

    def to_dict(self, out: str | Path | None = None) -> dict[str, Any]:
        """The stable JSON record of `mboreplay replay`."""
        est = self.estimate
        cfg = est.config
        end = float(est.t[-1]) if len(est.t) else 0.0
        return {
            "path": self.log_path,
            "model": self.model,
            "params": self.params,
            "joints": list(est.joints),
            "legs": self.legs,
            "preset": cfg.preset,
            "policies": list(cfg.policies),
            "samples": len(est.t),
            "rate_hz": round(est.rate_hz, 3),
            "grid": est.grid,
            "phase_source": self.phases.source if self.phases else None,
            "phases": self.phases.summary(end) if self.phases else None,
            "gaps": [[round(a, 9), round(b, 9)] for a, b in est.gaps],
            "restarts": len(est.restarts),
            "observer": {**cfg.to_dict(), "torque_factor_source": self.torque_factor_source},
            "out": None if out is None else str(out),
            "vs_logged": self.vs_logged,
            "vs_truth": self.vs_truth,
            "early_swing_bias": self.early_swing_bias,
            "warnings": list(self.warnings),
        }


# ------------------------------------------------------------------------------ inputs
def resolve_params(
    spec: str | Path | Params | None, log: JointLog
) -> tuple[Params | None, str | None]:
    """Parameters from a YAML file, or "truth": those a bench log records; with a label."""
    from mboreplay.params import Params

    if spec is None:
        return None, None
    if isinstance(spec, Params):
        return spec, str(spec.provenance.get("source", "given"))
    if str(spec) == "truth":
        where = log.meta.get("path", "the log")
        truth = log.meta.get("truth_params")
        if not isinstance(truth, dict) or not isinstance(truth.get("params"), dict):
            found = (
                "none"
                if truth is None
                else (
                    f"keys {sorted(truth)}" if isinstance(truth, dict) else "text that is not JSON"
                )
            )
            raise ReplayError(
                f"{where}: --params truth needs the true parameters a bench log "
                f"records (ground_truth/params JSON with a 'params' entry); "
                f"found {found}"
            )
        return Params.from_dict(truth["params"], f"{where}: truth_params"), "truth"
    return Params.load(spec), str(spec)


def _model(
    spec: str | Path | RobotModel | None, log: JointLog, lock: Mapping[str, float] | None
) -> RobotModel:
    from mboreplay.robot import RobotModel, model_for_log

    if isinstance(spec, RobotModel):
        if set(spec.joint_names) != set(log.joints):
            raise ModelMismatchError(
                f"{log.meta.get('path', 'the log')}: model {spec.name!r} moves joints "
                f"{sorted(spec.joint_names)}, the log has {sorted(log.joints)}"
            )
        return spec
    return model_for_log(spec, log, lock=lock)


def _logged_torque_factor(log: JointLog) -> Any:
    truth = log.meta.get("truth_params")
    if isinstance(truth, dict) and isinstance(truth.get("observer"), dict):
        return truth["observer"].get("torque_factor")
    return None


def replay(
    log: JointLog,
    model: str | Path | RobotModel | None = None,
    *,
    params: str | Path | Params | None = None,
    preset: str = "exact",
    policies: Sequence[str] | None = None,
    gain: Any = None,
    window_ms: float | None = None,
    phases: str | None = None,
    signs: Any = None,
    torque_factor: Any = None,
    lock: Mapping[str, float] | None = None,
    ticks: str = "auto",
) -> ReplayResult:
    """Replay the observer on a log for a set of reset policies, and score it.

    `gain` (K_O, 1/s), `signs` and `torque_factor` take a scalar, one value per leg joint
    (abad, hip, knee), one per joint (the log's order) or a joint → value mapping. `phases` is
    plan, measured or inferred (default: the best the log has). `params` is a YAML file,
    "truth" or a Params; its inertias and armature change the model, and with the exact preset
    its friction is compensated.
    """
    warnings: list[str] = []
    robot = _model(model, log, lock)
    warnings.extend(robot.warnings)
    prm, prm_label = resolve_params(params, log)
    friction = None
    if prm is not None:
        robot = prm.apply(robot)
        if preset == "exact":
            c, d = prm.friction(tuple(log.joints))
            friction = Friction(-c, -d, "params")
        else:
            warnings.append(
                "--params changes the model only; preset quad-sdk keeps the "
                "robot's friction compensation"
            )
    legs = {k: list(v) for k, v in robot.legs.items()}
    factor_source = "option" if torque_factor is not None else "preset default"
    if preset == "quad-sdk" and torque_factor is None:
        logged = _logged_torque_factor(log)
        if logged is not None:
            torque_factor, factor_source = logged, "log (truth_params.observer)"
        else:
            factor_source = "Quad-SDK default"
    wanted = None if policies is None else list(policies)
    ph = None
    if robot.is_legged or phases is not None:
        ph = detect_phases(log, robot, phases)
    if wanted is None:
        wanted = ["none", "swing", "match"] if ph is not None else ["none"]
    cfg = make_config(
        preset,
        log.joints,
        robot.legs,
        gain=gain,
        signs=signs,
        torque_factor=torque_factor,
        friction=friction,
        policies=wanted,
        window_s=None if window_ms is None else window_ms * 1e-3,
        quad_sdk_signs=log.meta.get("profile") == "quad-sdk",
    )
    est = observe(log, robot, cfg, ph, ticks=ticks)
    if est.restarts.size > 1:
        warnings.append(
            f"{len(est.gaps)} gaps in the joint samples: the observer restarted "
            f"after each (longest {max(b - a for a, b in est.gaps):.3f} s)"
        )
    return ReplayResult(
        log_path=log.meta.get("path"),
        model=robot.name,
        params=prm_label,
        estimate=est,
        phases=ph,
        legs=legs,
        vs_logged=compare_logged(est, log, robot.legs),
        vs_truth=compare_truth(est, log, ph),
        early_swing_bias=early_swing_bias(est, ph, log),
        start_ns=int(log.start_ns),
        torque_factor_source=factor_source,
        warnings=warnings,
    )


# ------------------------------------------------------------------------------ metrics
def _warm(est: Estimate, times: np.ndarray) -> np.ndarray:
    """True where `times` are at least 10/K_O after the latest restart."""
    if len(est.t) == 0:
        return np.zeros(len(times), dtype=bool)
    warm = WARMUP_TIME_CONSTANTS / float(np.min(est.config.gain))
    starts = est.t[est.restarts]
    idx = latest_at_or_before(starts, times)
    ok = idx >= 0
    ok[ok] = times[ok] >= starts[idx[ok]] + warm - TOL_S
    return ok


def _columns(stream_cols: Sequence[str], joints: Sequence[str], what: str) -> list[int]:
    missing = [j for j in joints if j not in stream_cols]
    if missing:
        raise ReplayError(f"stream {what} lacks joints {missing}; it has {list(stream_cols)}")
    return [list(stream_cols).index(j) for j in joints]


def _rms(x: np.ndarray) -> float | None:
    x = x[np.isfinite(x)]
    return round(float(np.sqrt(np.mean(x * x))), 9) if x.size else None


def compare_logged(
    est: Estimate, log: JointLog, legs: Mapping[str, Sequence[str]]
) -> dict[str, Any] | None:
    """Per policy and joint, RMS and max |Δ| against `observer_logged` (robot's convention)."""
    stream = log.stream("observer_logged")
    if stream is None or len(stream) == 0 or len(est.t) == 0:
        return None
    cols = _columns(stream.columns, est.joints, "observer_logged")
    logged = np.asarray(stream.fields["tau"], dtype=float)[:, cols]
    three = bool(legs) and {len(v) for v in legs.values()} == {3}
    robot_signs = per_joint(QUAD_SDK_SIGNS if three else 1.0, est.joints, legs, "signs")
    flip = robot_signs * est.config.signs  # ours (est.config.signs) → the robot's convention
    idx = latest_at_or_before(est.t, stream.t)
    same = bool(np.all(idx >= 0)) and bool(
        np.all(np.abs(est.t[np.maximum(idx, 0)] - stream.t) <= TOL_S)
    )
    keep = (idx >= 0) & _warm(est, stream.t)
    keep[keep] &= est.valid[idx[keep]]
    out: dict[str, Any] = {
        "convention": "the robot's observer: Quad-SDK signs (+1, -1, +1)"
        if three
        else "the robot's observer: log signs",
        "aligned": "same ticks" if same else "latest replay point at or before each logged one",
        "warmup_s": WARMUP_TIME_CONSTANTS / float(np.min(est.config.gain)),
        "samples": int(keep.sum()),
        "policies": {},
    }
    for pol, values in est.tau_ext.items():
        diff = values[idx[keep]] * flip - logged[keep]
        out["policies"][pol] = {
            name: {
                "rms": _rms(diff[:, j]),
                "max_abs": round(float(np.max(np.abs(diff[:, j]))), 9) if len(diff) else None,
            }
            for j, name in enumerate(est.joints)
        }
    return out


def _filtered(est: Estimate, truth: np.ndarray, phases: Phases | None,
              policy: str, zeroed: np.ndarray | None = None) -> np.ndarray:
    """The truth through the observer's ideal filter r' = K(τ − r), with the policy's resets.

    It restarts from 0 wherever the policy resets (exact for a piecewise-linear τ), and is 0
    where the policy forces its output to 0; `zeroed` (M × J bool), if given, is set there.
    With `none` it runs from 0 at the start and after every restart. This is the reference
    for the estimation error, not the policy's ideal output: `swing` restarts with p̂ = 0 at
    its window's end, so its output starts at K·p there (DOMAIN.md §3), a designed transient
    that this reference does not hold and that therefore counts as error.
    """
    return _TruthFilter(est, truth)(phases, policy, zeroed)


class _TruthFilter:
    """The policy-independent part of `_filtered` (decays and inputs), computed once."""

    def __init__(self, est: Estimate, truth: np.ndarray) -> None:
        from mboreplay.observer import _foh_coefficients

        self.est = est
        k = est.config.gain[:, None]
        dt = np.diff(est.t)[None, :]
        self.x = k * dt
        phi1, phi2 = _foh_coefficients(self.x)
        b1 = dt * phi2
        tau = truth.T
        self.f = k * ((dt * phi1 - b1) * tau[:, :-1] + b1 * tau[:, 1:])
        groups = [(leg, [est.joints.index(n) for n in joints])
                  for leg, joints in est.legs.items()]
        rest = sorted(set(range(len(est.joints))) - {j for _, cols in groups for j in cols})
        self.groups = [*groups, ("", rest)] if rest else groups

    def __call__(self, phases: Phases | None, policy: str,
                 zeroed: np.ndarray | None = None) -> np.ndarray:
        """`_filtered` for one policy (M × J)."""
        from mboreplay.observer import MOMENTUM, _resets, _scan

        est, x, f = self.est, self.x, self.f
        out = np.zeros((len(est.joints), len(est.t)))
        for leg, cols in self.groups:
            lo = td = None
            if phases is not None and leg in phases.legs:
                lo, td = phases.legs[leg].lift_off_s, phases.legs[leg].touchdown_s
            rs = _resets(policy if lo is not None else "none", est.t, est.restarts, MOMENTUM,
                         lo, td, est.config.window_s)
            edges = np.append(rs.pos, len(est.t))
            for a, b in itertools.pairwise(edges):
                if b > a:
                    out[cols, a:b] = _scan(x[cols, a:b - 1], f[cols, a:b - 1],
                                           np.zeros(len(cols)))
            for a, b in rs.zeroed:
                out[cols, a:b] = 0.0
                if zeroed is not None:
                    zeroed[a:b, cols] = True
        return out.T


def _held_truth(est: Estimate, stream: Any, what: str) -> tuple[np.ndarray, np.ndarray]:
    """A truth stream's torque on the replay's points, in its convention, and the indices.

    Each point holds the stream's latest sample at or before it (0 and index −1 before the
    first).
    """
    cols = _columns(stream.columns, est.joints, what)
    truth = np.asarray(stream.fields["tau"], dtype=float)[:, cols] * est.config.signs
    idx = latest_at_or_before(stream.t, est.t)
    return truth[np.maximum(idx, 0)] * (idx >= 0)[:, None], idx


def compare_truth(est: Estimate, log: JointLog, phases: Phases | None) -> dict[str, Any] | None:
    """Per policy and joint, RMS error against the truth in swing, in stance and overall.

    The truth is `truth_tau_ext`, plus `truth_tau_ground` when the log has it (the
    observer's estimand is every external torque). It (log convention) is converted to the
    replay's output convention (× signs) and held from its latest sample at or before each
    replay point. `swing_rms_filtered` (and `stance_rms_filtered`) compare with the truth
    passed through the observer's own first-order filter (1/K_O) with the policy's resets
    (`_filtered`): the error beyond the filter's designed lag and the policy's designed
    forgetting. In stance that truth is mostly the floor's. `swing_rms_filtered` leaves out
    the points where the policy forces its output to 0 (the reference is 0 there too).
    """
    stream = log.stream("truth_tau_ext")
    if stream is None or len(stream) == 0 or len(est.t) == 0:
        return None
    held, idx = _held_truth(est, stream, "truth_tau_ext")
    reference = "ground_truth/obstacle_joint_torques"
    ground = log.stream("truth_tau_ground")
    if ground is not None and len(ground):
        held_ground, idx_ground = _held_truth(est, ground, "truth_tau_ground")
        held = held + held_ground
        idx = np.minimum(idx, idx_ground)
        reference += " + ground_truth/ground_joint_torques"
    keep = (idx >= 0) & est.valid & _warm(est, est.t)
    rows = np.flatnonzero(keep)
    ref = held[rows]
    stance_of: dict[int, np.ndarray] = {}  # joint column → stance at the compared points
    for leg, joints in est.legs.items():
        for name in joints:
            stance_of[est.joints.index(name)] = est.stance[leg][rows]
    out: dict[str, Any] = {
        "reference": reference,
        "convention": "observer: log × signs",
        "warmup_s": WARMUP_TIME_CONSTANTS / float(np.min(est.config.gain)),
        "samples": len(rows),
        "policies": {},
    }
    truth_filter = _TruthFilter(est, held)
    for pol, values in est.tau_ext.items():
        err = values[rows] - ref
        if phases is None and pol != "none":
            raise ReplayError(f"the {pol!r} policy's truth reference needs the gait phases")
        zeroed = np.zeros((len(est.t), len(est.joints)), dtype=bool)
        err_f = values[rows] - truth_filter(phases, pol, zeroed)[rows]
        forced = zeroed[rows]  # both sides 0 by construction there: not a measurement
        rec = {}
        for j, name in enumerate(est.joints):
            stance = stance_of.get(j)
            rec[name] = {
                "swing_rms": _rms(err[~stance, j]) if stance is not None else None,
                "stance_rms": _rms(err[stance, j]) if stance is not None else None,
                "all_rms": _rms(err[:, j]),
                "swing_rms_filtered": (_rms(err_f[~stance & ~forced[:, j], j])
                                       if stance is not None else None),
                "stance_rms_filtered": _rms(err_f[stance, j]) if stance is not None else None,
            }
        out["policies"][pol] = rec
    return out


def _touches(stream: Any, joints: Sequence[str], start_s: float, stop_s: float) -> bool:
    """Whether a truth torque stream is nonzero on these joints in [start_s, stop_s)."""
    cols = _columns(stream.columns, joints, "truth torque")
    a, b = np.searchsorted(stream.t, [start_s - TOL_S, stop_s - TOL_S])
    return bool(np.any(np.abs(np.asarray(stream.fields["tau"])[a:b][:, cols]) > 1e-9))


def early_swing_bias(est: Estimate, phases: Phases | None, log: JointLog) -> dict[str, Any] | None:
    """Per policy, the mean |τ̂| (Nm) 30–130 ms after lift-off, over the leg's joints.

    Swings are those the truth says are contact-free (no `truth_contact` in [lift-off,
    lift-off + 130 ms), or a zero `truth_tau_ext` there; and, when the log has it, a zero
    `truth_tau_ground` in the measured window itself, since a foot still leaves the floor in
    the first milliseconds after planned lift-off); all swings when there is no truth.
    The window stops at the next touchdown.

    When the log records joint commands, `by_start` splits the swings by whether the leg was
    commanded to retract in the re-zeroing window (mboreplay.decisions): a leg that starts
    its swing retracting (the underbrush controller's carry-over after a stuck touchdown) is
    fast when the window ends, so `swing`'s restart at r = K·p leaves a large transient there.
    """
    from mboreplay.decisions import retracting

    legs = est.legs
    if phases is None or not legs or len(est.t) == 0:
        return None
    lo_s, hi_s = BIAS_WINDOW_S
    contact = log.stream("truth_contact")
    truth_tau = log.stream("truth_tau_ext")
    ground = log.stream("truth_tau_ground")
    ground = ground if ground is not None and len(ground) else None
    by_contact = contact is not None and len(contact) > 0
    by_torque = not by_contact and truth_tau is not None and len(truth_tau) > 0
    basis = "all swings (the log has no truth)"
    if by_contact:
        basis = "swings that truth_contact says are contact-free"
    elif by_torque:
        basis = "swings where truth_tau_ext is zero"
    if ground is not None:
        basis += ", and truth_tau_ground is zero in the window"
    picks: dict[str, list[np.ndarray]] = {leg: [] for leg in legs}
    starts: dict[str, list[bool]] = {leg: [] for leg in legs}  # retracting at swing start
    commands = log.stream("command")
    retract = retracting(log, legs)
    used = total = 0
    for leg, joints in legs.items():
        touched = None  # this leg's truth_contact flags
        if by_contact and leg in contact.columns:
            touched = np.asarray(contact.fields["contact"], dtype=bool)[
                :, contact.columns.index(leg)]
        for lo, td in phases.legs[leg].swings():
            total += 1
            end = lo + hi_s if np.isnan(td) else min(lo + hi_s, td)
            if by_contact:
                if touched is None:
                    continue
                a, b = np.searchsorted(contact.t, [lo - TOL_S, lo + hi_s - TOL_S])
                held = latest_at_or_before(contact.t, np.array([lo]))[0]
                if touched[a:b].any() or (held >= 0 and touched[held]):
                    continue
            elif by_torque and _touches(truth_tau, joints, lo, lo + hi_s):
                continue
            if ground is not None and _touches(ground, joints, lo + lo_s, end):
                continue
            a, b = np.searchsorted(est.t, [lo + lo_s - TOL_S, end - TOL_S])
            pts = np.arange(a, b)
            pts = pts[est.valid[pts]]
            if len(pts) == 0:
                continue
            used += 1
            picks[leg].append(pts)
            if retract is not None and leg in retract:
                a, b = np.searchsorted(commands.t, [lo - TOL_S, lo + est.config.window_s - TOL_S])
                starts[leg].append(bool(retract[leg][a:b].any()))
    out: dict[str, Any] = {
        "window_ms": [lo_s * 1e3, hi_s * 1e3],
        "basis": basis,
        "swings": used,
        "swings_total": total,
        "policies": {},
        "per_joint": {},
    }
    for pol, values in est.tau_ext.items():
        out["policies"][pol], out["per_joint"][pol] = _mean_abs(values, picks, est)
    if retract is not None and any(starts.values()):
        out["by_start"] = {}
        for kind, flag in (("retracting", True), ("normal", False)):
            sel = {leg: [p for p, r in zip(picks[leg], starts[leg], strict=True) if r == flag]
                   for leg in legs if len(starts[leg]) == len(picks[leg])}
            out["by_start"][kind] = {
                "swings": sum(len(v) for v in sel.values()),
                "policies": {pol: _mean_abs(values, sel, est)[0]
                             for pol, values in est.tau_ext.items()},
            }
    return out


def _mean_abs(values: np.ndarray, picks: Mapping[str, list[np.ndarray]],
              est: Estimate) -> tuple[float | None, dict[str, float]]:
    """Mean |τ̂| over the picked points of each leg's joints: overall, and per joint."""
    sums: dict[str, float] = {}
    counts: dict[str, int] = {}
    for leg, joints in est.legs.items():
        if not picks.get(leg):
            continue
        pts = np.concatenate(picks[leg])
        for name in joints:
            j = est.joints.index(name)
            sums[name] = float(np.sum(np.abs(values[pts, j])))
            counts[name] = len(pts)
    n = sum(counts.values())
    overall = round(sum(sums.values()) / n, 9) if n else None
    return overall, {k: round(sums[k] / counts[k], 9) for k in sums}


# ------------------------------------------------------------------------------ exports
def write_output(result: ReplayResult, path: str | Path) -> Path:
    """Write the table (.parquet, .csv, .npz) or an MCAP log (.mcap), atomically."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in OUTPUT_SUFFIXES:
        raise ReplayError(
            f"{path}: unknown output type {suffix or '(none)'}; use one of "
            f"{', '.join(OUTPUT_SUFFIXES)}"
        )
    if suffix == ".mcap":
        return _write_mcap(result, path)
    table = result.table()
    if suffix == ".parquet":
        try:
            import pyarrow as pa
            import pyarrow.parquet as pq
        except ImportError:
            raise ReplayError(
                f"{path}: writing Parquet needs pyarrow, which is not installed; "
                "pip install pyarrow, or write .csv or .npz"
            ) from None

        def parquet(tmp: Path) -> None:
            meta = {b"mboreplay": json.dumps(result.to_dict(path), default=str).encode()}
            tab = pa.table(table).replace_schema_metadata(meta)
            pq.write_table(tab, tmp)

        return write_atomically(path, parquet)
    if suffix == ".csv":
        names = list(table)
        data = np.column_stack([table[n] for n in names])

        def csv(tmp: Path) -> None:
            np.savetxt(tmp, data, delimiter=",", header=",".join(names), comments="", fmt="%.17g")

        return write_atomically(path, csv)

    def npz(tmp: Path) -> None:
        with tmp.open("wb") as f:
            np.savez(f, allow_pickle=False, **table)

    return write_atomically(path, npz)


class _Template:
    """One serialised message whose stamp and a few byte ranges are rewritten per message."""

    def __init__(self, raw: bytes) -> None:
        self.raw = np.frombuffer(raw, dtype=np.uint8)

    def fill(self, n: int) -> np.ndarray:
        """N copies, one row each."""
        return np.tile(self.raw, (n, 1))


def _stamp_bytes(stamps_ns: np.ndarray) -> np.ndarray:
    """CDR little-endian builtin_interfaces/Time (int32 sec, uint32 nanosec) as n × 8 bytes."""
    out = np.empty((len(stamps_ns), 2), dtype="<u4")
    out[:, 0] = (stamps_ns // 1_000_000_000).astype("<i4").view("<u4")
    out[:, 1] = stamps_ns % 1_000_000_000
    return out.view(np.uint8).reshape(len(stamps_ns), 8)


def _write_mcap(result: ReplayResult, path: Path) -> Path:
    """Estimates as sensor_msgs/JointState per policy, phases as quad_msgs/GRFArray.

    Messages are serialised once by rosbags as templates; per message only the header stamp
    and the values change, so their bytes are patched in place (checked against rosbags in the
    tests). Stamps and log times are start_ns + t, the input's time base.
    """
    from mboreplay.quadsdk import Builders
    from mboreplay.record import LogWriter

    est = result.estimate
    keep = np.flatnonzero(est.valid)
    stamps = result.start_ns + np.round(est.t[keep] * 1e9).astype(np.int64)
    nj = len(est.joints)
    with LogWriter(path, "mcap-ros2") as w:
        b = Builders(w.store)
        for pol, values in est.tau_ext.items():
            topic = w.topic(f"{TOPIC_PREFIX}{pol}", "sensor_msgs/msg/JointState")
            msg = b.joint_state(0, est.joints, np.zeros(0), np.zeros(0), np.zeros(nj))
            raw = w.serialize(msg, topic.msgtype)
            rows = _Template(raw).fill(len(keep))
            rows[:, 4:12] = _stamp_bytes(stamps)
            rows[:, len(raw) - 8 * nj :] = (
                np.ascontiguousarray(values[keep], dtype="<f8")
                .view(np.uint8)
                .reshape(len(keep), 8 * nj)
            )
            for i, ns in enumerate(stamps.tolist()):
                w.write_raw(topic, ns, rows[i].tobytes())
        if result.phases is not None and est.stance:
            legs = list(est.stance)
            topic = w.topic(PHASES_TOPIC, "quad_msgs/msg/GRFArray")
            off = w.serialize(b.grf_array(0, [False] * len(legs)), topic.msgtype)
            on = w.serialize(b.grf_array(0, [True] * len(legs)), topic.msgtype)
            where = np.flatnonzero(np.frombuffer(off, np.uint8) != np.frombuffer(on, np.uint8))
            if len(where) != len(legs):
                raise ReplayError("cannot locate contact_states in a GRFArray message")
            rows = _Template(off).fill(len(keep))
            rows[:, 4:12] = _stamp_bytes(stamps)
            stance = np.column_stack([est.stance[leg][keep] for leg in legs])
            rows[:, where] = stance.astype(np.uint8)
            for i, ns in enumerate(stamps.tolist()):
                w.write_raw(topic, ns, rows[i].tobytes())
    return path

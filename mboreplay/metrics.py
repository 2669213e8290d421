"""The replay's scores: agreement with the robot's own observer, error against the truth, bias.

- `compare_logged`: against the robot's own observer (stream `observer_logged`), in the robot's
  sign convention (Quad-SDK's for 3-joint legs);
- `compare_truth`: against the simulator's external torque (stream `truth_tau_ext`, log
  convention, plus the floor's share `truth_tau_ground` when the log has it: the observer
  estimates every external torque, and a foot that scuffs the floor in planned swing is one),
  converted to the replay's output convention, split into swing and stance; also against that
  truth passed through the observer's own filter with the policy's resets (`filtered_truth`);
- `early_swing_bias`: the mean |τ̂| 30–130 ms after lift-off, on swings the truth says are
  contact-free, with the floor too when the log says (all swings when the log has no truth): how
  much stance torque leaks into swing.

Comparisons skip a warm-up of 10/K_O after the start and after every restart, where a replay
that cannot know the robot's initial state may still differ from it. Pure functions of the
Estimate, the log's streams and the phases (mboreplay.replay calls them).
"""

from __future__ import annotations

import itertools
from typing import TYPE_CHECKING, Any

import numpy as np

from mboreplay.errors import ReplayError
from mboreplay.observer import QUAD_SDK_SIGNS, per_joint
from mboreplay.observer.kernels import foh_weights, scan
from mboreplay.observer.resets import MOMENTUM, reset_points
from mboreplay.timegrid import TOL_S, first_at_or_after, latest_at_or_before

if TYPE_CHECKING:
    from collections.abc import Mapping, Sequence

    from mboreplay.log import JointLog, Stream
    from mboreplay.observer import Estimate
    from mboreplay.phases import Phases

#: early_swing_bias window after lift-off, s.
BIAS_WINDOW_S = (0.030, 0.130)
WARMUP_TIME_CONSTANTS = 10.0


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


def stream_columns(stream_cols: Sequence[str], joints: Sequence[str], what: str) -> list[int]:
    """The columns of a per-joint stream in `joints` order; a ReplayError if some are missing."""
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
    cols = stream_columns(stream.columns, est.joints, "observer_logged")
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


def compare_toe_forces(est: Estimate, forces: dict[str, np.ndarray],
                       log: JointLog) -> dict[str, Any] | None:
    """Per policy, leg and axis, RMS and max |Δ| (N) against the logged `toe_forces_logged`."""
    stream = log.stream("toe_forces_logged")
    if stream is None or len(stream) == 0 or len(est.t) == 0:
        return None
    idx = latest_at_or_before(est.t, stream.t)
    keep = idx >= 0
    keep[keep] &= est.valid[idx[keep]]
    logged = np.asarray(stream.fields["force"], dtype=float)[keep]
    out: dict[str, Any] = {"samples": int(keep.sum()), "policies": {}}
    for pol, values in forces.items():
        diff = values[idx[keep]].reshape(int(keep.sum()), -1) - logged
        out["policies"][pol] = {
            name: {"rms": _rms(diff[:, k]),
                   "max_abs": round(float(np.nanmax(np.abs(diff[:, k]))), 9) if len(diff) else None}
            for k, name in enumerate(stream.columns)
        }
    return out


def filtered_truth(est: Estimate, truth: np.ndarray, phases: Phases | None,
                   policy: str, zeroed: np.ndarray | None = None) -> np.ndarray:
    """The truth through the observer's ideal filter r' = K(τ − r), with the policy's resets.

    It restarts from 0 wherever the policy resets (exact for a piecewise-linear τ), and is 0
    where the policy forces its output to 0; `zeroed` (M × J bool), if given, is set there.
    With `none` it runs from 0 at the start and after every restart. This is the reference
    for the estimation error, not the policy's ideal output: `swing` restarts with p̂ = 0 at
    its window's end, so its output starts at K·p there (DOMAIN.md §3), a designed transient
    that this reference does not hold and that therefore counts as error.
    """
    return TruthFilter(est, truth)(phases, policy, zeroed)


class TruthFilter:
    """`filtered_truth` of one truth for any policy, its policy-independent part computed once.

    That part is the filter's decays and inputs; a call adds the policy's resets.
    """

    def __init__(self, est: Estimate, truth: np.ndarray) -> None:
        self.est = est
        k = est.config.gain[:, None]
        dt = np.diff(est.t)[None, :]
        self.x, b01, b1 = foh_weights(k, dt)
        tau = truth.T
        self.f = k * (b01 * tau[:, :-1] + b1 * tau[:, 1:])
        groups = [(leg, [est.joints.index(n) for n in joints])
                  for leg, joints in est.legs.items()]
        rest = sorted(set(range(len(est.joints))) - {j for _, cols in groups for j in cols})
        self.groups = [*groups, ("", rest)] if rest else groups

    def __call__(self, phases: Phases | None, policy: str,
                 zeroed: np.ndarray | None = None) -> np.ndarray:
        """`filtered_truth` for one policy (M × J)."""
        est, x, f = self.est, self.x, self.f
        out = np.zeros((len(est.joints), len(est.t)))
        for leg, cols in self.groups:
            lo = td = None
            if phases is not None and leg in phases.legs:
                lo, td = phases.legs[leg].lift_off_s, phases.legs[leg].touchdown_s
            rs = reset_points(policy if lo is not None else "none", est.t, est.restarts, MOMENTUM,
                              lo, td, est.config.window_s)
            edges = np.append(rs.pos, len(est.t))
            for a, b in itertools.pairwise(edges):
                if b > a:
                    out[cols, a:b] = scan(x[cols, a:b - 1], f[cols, a:b - 1], np.zeros(len(cols)))
            for a, b in rs.zeroed:
                out[cols, a:b] = 0.0
                if zeroed is not None:
                    zeroed[a:b, cols] = True
        return out.T


def held_truth(est: Estimate, stream: Stream, what: str) -> tuple[np.ndarray, np.ndarray]:
    """A truth stream's torque on the replay's points, in its convention, and the indices.

    Each point holds the stream's latest sample at or before it (0 and index −1 before the
    first).
    """
    cols = stream_columns(stream.columns, est.joints, what)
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
    (`filtered_truth`): the error beyond the filter's designed lag and the policy's designed
    forgetting. In stance that truth is mostly the floor's. `swing_rms_filtered` leaves out
    the points where the policy forces its output to 0 (the reference is 0 there too).
    """
    stream = log.stream("truth_tau_ext")
    if stream is None or len(stream) == 0 or len(est.t) == 0:
        return None
    held, idx = held_truth(est, stream, "truth_tau_ext")
    reference = "ground_truth/obstacle_joint_torques"
    ground = log.stream("truth_tau_ground")
    if ground is not None and len(ground):
        held_ground, idx_ground = held_truth(est, ground, "truth_tau_ground")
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
    truth_filter = TruthFilter(est, held)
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


def _nonempty(stream: Stream | None) -> Stream | None:
    """The stream, or None when the log lacks it or it has no samples."""
    return stream if stream is not None and len(stream) else None


def _touches(stream: Stream, joints: Sequence[str], start_s: float, stop_s: float) -> bool:
    """Whether a truth torque stream is nonzero on these joints in [start_s, stop_s)."""
    cols = stream_columns(stream.columns, joints, "truth torque")
    a, b = first_at_or_after(stream.t, [start_s, stop_s])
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
    contact = _nonempty(log.stream("truth_contact"))  # the first basis, else truth_tau
    truth_tau = _nonempty(log.stream("truth_tau_ext")) if contact is None else None
    ground = _nonempty(log.stream("truth_tau_ground"))
    basis = "all swings (the log has no truth)"
    if contact is not None:
        basis = "swings that truth_contact says are contact-free"
    elif truth_tau is not None:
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
        if contact is not None and leg in contact.columns:
            touched = np.asarray(contact.fields["contact"], dtype=bool)[
                :, contact.columns.index(leg)]
        for lo, td in phases.legs[leg].swings():
            total += 1
            end = lo + hi_s if np.isnan(td) else min(lo + hi_s, td)
            if contact is not None:
                if touched is None:
                    continue
                a, b = first_at_or_after(contact.t, [lo, lo + hi_s])
                held = latest_at_or_before(contact.t, np.array([lo]))[0]
                if touched[a:b].any() or (held >= 0 and touched[held]):
                    continue
            elif truth_tau is not None and _touches(truth_tau, joints, lo, lo + hi_s):
                continue
            if ground is not None and _touches(ground, joints, lo + lo_s, end):
                continue
            a, b = first_at_or_after(est.t, [lo + lo_s, end])
            pts = np.arange(a, b)
            pts = pts[est.valid[pts]]
            if len(pts) == 0:
                continue
            used += 1
            picks[leg].append(pts)
            if retract is not None and commands is not None and leg in retract:
                a, b = first_at_or_after(commands.t, [lo, lo + est.config.window_s])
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

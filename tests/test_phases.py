"""Gait phases: transitions exact to the sample, source selection, and inference from the feet.

The rule under test (mboreplay.phases): a contact stream holds each value until its next
sample, so lift-off is the first stream sample that says swing after stance (touchdown the
reverse); on the joint samples an event falls on the first joint sample at or after it, and the
phase at a joint sample is the latest stream value at or before it.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from mboreplay.log import JointLog, LogMeta, Stream
from mboreplay.phases import (
    HEIGHT_TOL_M,
    SPEED_TOL_MPS,
    LegPhases,
    PhaseError,
    _debounce,
    detect_phases,
    infer_phases,
)
from mboreplay.quadsdk import JOINT_NAMES, LEGS
from mboreplay.robot import RobotModel
from mboreplay.sim.synthetic import NOMINAL, planned_contact

START_NS = 1_700_000_000_000_000_000


def _log(n: int, streams: dict[str, Stream], q: np.ndarray | None = None) -> JointLog:
    ns = np.arange(n, dtype=np.int64) * 2_000_000  # 500 Hz
    t = ns * 1e-9
    q = np.tile(NOMINAL, (n, 4)) if q is None else q
    return JointLog(t, START_NS, JOINT_NAMES, q, np.zeros((n, 12)), np.zeros((n, 12)), streams,
                    LogMeta())


def _contact_stream(duration_s: float) -> Stream:
    """333 Hz planned contact whose stamps fall between, and sometimes on, joint samples."""
    ns = np.arange(0, int(duration_s * 1e9), 3_003_000, dtype=np.int64) + 700_000
    ns[::7] = (ns[::7] // 2_000_000) * 2_000_000  # some exactly on a joint stamp
    ns = np.unique(ns)
    t = ns * 1e-9
    return Stream(t, {"contact": planned_contact(t)}, LEGS)


def test_transitions_are_exact_to_the_sample() -> None:
    robot = RobotModel.load("spirit")
    stream = _contact_stream(2.0)
    log = _log(1000, {"contact_plan": stream})
    ph = detect_phases(log, robot)
    assert ph.source == "plan" and ph.detail["stream"] == "contact_plan"
    ns_joint = np.round(log.t * 1e9).astype(np.int64)
    ns_stream = np.round(stream.t * 1e9).astype(np.int64)
    on_a_joint_stamp = 0
    for i, leg in enumerate(LEGS):
        c = stream.fields["contact"][:, i]
        # brute force, in integer nanoseconds
        lifts = [k for k in range(1, len(c)) if c[k - 1] and not c[k]]
        downs = [k for k in range(1, len(c)) if not c[k - 1] and c[k]]
        np.testing.assert_array_equal(ph.legs[leg].lift_off_s, stream.t[lifts])
        np.testing.assert_array_equal(ph.legs[leg].touchdown_s, stream.t[downs])
        want = [next(j for j in range(len(ns_joint)) if ns_joint[j] >= ns_stream[k])
                for k in lifts if ns_stream[k] <= ns_joint[-1]]
        np.testing.assert_array_equal(ph.lift_off_index(leg, log.t), want)
        on_a_joint_stamp += sum(ns_stream[k] in set(ns_joint) for k in lifts + downs)
        stance = ph.stance(log.t)[leg]
        for j in range(len(ns_joint)):
            before = np.flatnonzero(ns_stream <= ns_joint[j])
            assert stance[j] == c[before[-1] if len(before) else 0]
    assert on_a_joint_stamp > 0  # the tie case (event exactly on a joint sample) was exercised


def test_intervals_and_swings_tile_the_log() -> None:
    robot = RobotModel.load("spirit")
    log = _log(1000, {"contact_plan": _contact_stream(2.0)})
    leg = detect_phases(log, robot).legs["BL"]
    end = float(log.t[-1])
    spans = np.concatenate([leg.intervals("stance", end), leg.intervals("swing", end)])
    spans = spans[np.argsort(spans[:, 0])]
    assert spans[0, 0] == leg.t[0] and spans[-1, 1] == end
    np.testing.assert_array_equal(spans[1:, 0], spans[:-1, 1])  # no gap, no overlap
    swings = leg.swings()
    np.testing.assert_array_equal(swings[:, 0], leg.lift_off_s)
    assert np.all(swings[:-1, 1] > swings[:-1, 0])
    # the trot: 0.27 s of swing, to the stream's 3 ms resolution
    assert np.abs(np.diff(swings[:-1], axis=1) - 0.27).max() < 0.0031


def test_source_selection_and_errors() -> None:
    robot = RobotModel.load("spirit")
    plan = _contact_stream(1.0)
    measured = Stream(plan.t, {"contact": ~plan.fields["contact"]}, LEGS)
    both = _log(500, {"contact_plan": plan, "contact_measured": measured})
    assert detect_phases(both, robot).source == "plan"
    m = detect_phases(both, robot, "measured")
    assert m.source == "measured"
    assert m.legs["FL"].contact[0] == (not plan.fields["contact"][0, 0])
    assert detect_phases(_log(500, {"contact_measured": measured}), robot).source == "measured"
    assert detect_phases(_log(500, {}), robot).source == "inferred"
    with pytest.raises(PhaseError, match=r"contact_plan.*contact_measured"):
        detect_phases(_log(500, {"contact_measured": measured}), robot, "plan")
    with pytest.raises(PhaseError, match="unknown phase source"):
        detect_phases(both, robot, "guessed")
    renamed = Stream(plan.t, plan.fields, ("A", "B", "C", "D"))
    with pytest.raises(PhaseError, match="not the model's"):
        detect_phases(_log(500, {"contact_plan": renamed}), robot, "plan")
    arm = RobotModel.load("panda", joints=[f"panda_joint{i}" for i in range(1, 8)])
    arm_log = JointLog(np.arange(10) * 0.001, 0, tuple(arm.joint_names), np.zeros((10, 7)),
                       np.zeros((10, 7)), np.zeros((10, 7)))
    assert detect_phases(arm_log, arm) is None
    with pytest.raises(PhaseError, match="no legs"):
        detect_phases(arm_log, arm, "inferred")


def _ik(robot: RobotModel, leg: str, targets: np.ndarray, q0: np.ndarray) -> np.ndarray:
    """Damped Newton on pinocchio's frame position and Jacobian, one sample after the other."""
    model, data = robot.model, robot.model.createData()
    chain = robot.chain(leg)
    fid = model.getFrameId(chain.foot_frame)
    q = q0.copy()
    out = np.empty((len(targets), 3))
    for k, target in enumerate(targets):
        for _ in range(50):
            pin.framesForwardKinematics(model, data, q)
            err = target - data.oMf[fid].translation
            if np.linalg.norm(err) < 1e-12:
                break
            pin.computeJointJacobians(model, data, q)
            jac = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)[:3, chain.v_idx]
            q[chain.q_idx] += np.linalg.solve(jac, err)
        out[k] = q[chain.q_idx]
    return out


def test_inferred_from_foot_height_and_speed() -> None:
    # Feet on a designed path in the torso frame: flat stance (z constant, x moving back),
    # and a swing that rises by 6 cm as h·sin²(πs). The expected contact is the rule applied to
    # the design's own z(t) and ż(t), not to forward kinematics.
    robot = RobotModel.load("spirit")
    n = 1000
    t = np.arange(n) * 0.002
    stance = planned_contact(t)
    period, duty = 0.54, 0.5
    q = np.zeros((n, 12))
    expected = {}
    model, data = robot.model, robot.model.createData()
    nominal = robot.q_from_angles(np.tile(NOMINAL, 4)[[JOINT_NAMES.index(j)
                                                      for j in robot.joint_names]])
    pin.framesForwardKinematics(model, data, nominal)
    offsets = (0.0, 0.5, 0.5, 0.0)
    for i, leg in enumerate(LEGS):
        home = data.oMf[model.getFrameId(robot.chain(leg).foot_frame)].translation.copy()
        phase = (t / period + offsets[i]) % 1.0
        s = np.where(stance[:, i], phase / duty, (phase - duty) / (1 - duty))
        x = np.where(stance[:, i], 0.05 * (1 - 2 * s), -0.05 + 0.1 * (3 * s**2 - 2 * s**3))
        z = np.where(stance[:, i], 0.0, 0.06 * np.sin(np.pi * s) ** 2)
        zd = np.where(stance[:, i], 0.0,
                      0.06 * np.pi * np.sin(2 * np.pi * s) / ((1 - duty) * period))
        targets = home + np.column_stack([x, np.zeros(n), z])
        angles = _ik(robot, leg, targets, nominal)
        for k, j in enumerate(robot.chain(leg).joints):
            q[:, JOINT_NAMES.index(j)] = angles[:, k]
        expected[leg] = (z < HEIGHT_TOL_M) & (np.abs(zd) < SPEED_TOL_MPS)
    log = _log(n, {}, q)
    ph = infer_phases(log, robot)
    assert ph.source == "inferred" and ph.detail["height_tol_m"] == HEIGHT_TOL_M
    for leg in LEGS:
        got = ph.legs[leg]
        want = got.from_samples(leg, t, expected[leg])
        assert len(got.lift_off_s) == len(want.lift_off_s) >= 3
        # ż from central differences of FK vs the design's analytic ż: within one sample
        np.testing.assert_allclose(got.lift_off_s, want.lift_off_s, atol=0.0021)
        np.testing.assert_allclose(got.touchdown_s, want.touchdown_s, atol=0.0021)
        # the inferred lift-off trails the planned one by the ~10 ms the foot takes to speed up
        planned = t[np.flatnonzero(np.diff(stance[:, LEGS.index(leg)].astype(int)) == -1) + 1]
        seen = got.lift_off_s[got.lift_off_s > planned[0]]  # a log may start at a lift-off
        lag = seen - planned[np.searchsorted(planned, seen, "right") - 1]
        assert len(lag) >= 2 and np.all((lag > 0.004) & (lag < 0.02)), lag


def test_debounce_merges_short_runs() -> None:
    t = np.arange(200) * 0.002
    c = np.ones(200, dtype=bool)
    c[40:45] = False  # a 10 ms "swing": noise
    c[100:] = False
    out = _debounce(c, t, 0.04)
    assert out[:100].all() and not out[100:].any()
    c[150:153] = True  # a 6 ms "stance" inside the swing
    assert not _debounce(c, t, 0.04)[100:].any()
    c[:3] = False  # a run at an end of the log is never too short
    assert not _debounce(c, t, 0.04)[:3].any()


def test_intervals_of_a_leg_that_never_switches_or_never_lands() -> None:
    t = np.arange(10) * 0.1
    always = LegPhases.from_samples("FL", t, np.ones(10, dtype=bool))
    np.testing.assert_array_equal(always.intervals("stance", 1.0), [[0.0, 1.0]])
    assert always.intervals("swing", 1.0).shape == (0, 2)
    up = LegPhases.from_samples("FL", t, np.arange(10) < 4)  # lifts off at 0.4 s for good
    np.testing.assert_allclose(up.intervals("stance", 1.0), [[0.0, 0.4]])
    np.testing.assert_allclose(up.intervals("swing", 1.0), [[0.4, 1.0]])
    never = LegPhases.from_samples("FL", t, np.zeros(10, dtype=bool))
    np.testing.assert_array_equal(never.intervals("swing", 1.0), [[0.0, 1.0]])

"""Planned contact read as the robot's code reads the local plan (DOMAIN.md §3a)."""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from mboreplay.plan import PlanMessages, to_ns

LEGS = ("FL", "BL", "FR", "BR")


def _plans(arrival: list[int], state: list[int], offsets: list[list[int]],
           contact: list[list[list[bool]]]) -> PlanMessages:
    return PlanMessages(np.array(arrival), np.array(state), np.array(offsets),
                        np.array([len(o) for o in offsets]), np.array(contact), LEGS[:1])


def test_earlier_state_rule_with_exact_ties() -> None:
    """A tick exactly on a state's offset takes that state; just before, the one before."""
    plans = _plans([100], [100], [[0, 30, 60]], [[[True], [False], [True]]])
    ticks = np.array([99, 100, 129, 130, 159, 160, 10_000])
    contact, has = plans.contact_at(ticks)
    assert has.tolist() == [False, True, True, True, True, True, True]
    assert contact[:, 0].tolist() == [False, True, True, False, False, True, True]


def test_latest_plan_wins_from_its_arrival_and_before_its_first_state() -> None:
    """A plan received at 50 whose states start at 80 is used from 50 on, with state 0."""
    plans = _plans([0, 50], [0, 80], [[0, 30], [0, 30]],
                   [[[True], [True]], [[False], [True]]])
    contact, _ = plans.contact_at(np.array([49, 50, 79, 80, 109, 110]))
    assert contact[:, 0].tolist() == [True, False, False, False, False, True]


def test_short_plans_use_their_own_length() -> None:
    plans = PlanMessages(np.array([0]), np.array([0]), np.array([[0, 30, 30]]), np.array([2]),
                         np.array([[[True], [False], [True]]]), LEGS[:1])
    contact, _ = plans.contact_at(np.array([0, 29, 30, 500]))
    assert contact[:, 0].tolist() == [True, True, False, False]


def test_to_ns_is_exact_for_whole_ns_stamps() -> None:
    ns = np.array([0, 1, 4_000_000, 3_599_999_999_999], dtype=np.int64)
    assert np.array_equal(to_ns(ns / 1e9), ns)


NAMES = ["8", "0", "1", "9", "2", "3", "10", "4", "5", "11", "6", "7"]


@dataclass
class Reference:
    """Quad-SDK's reference log read with rosbags directly (not the project's ingestion)."""

    plans: PlanMessages
    state_ns: np.ndarray  # arrival of each state/ground_truth
    q: np.ndarray  # (N, 12) in NAMES order, log convention
    qd: np.ndarray
    effort: np.ndarray
    ticks: np.ndarray  # the source's ticks (ns)
    r: np.ndarray  # the source's r per tick (observer convention, NAMES order)
    contact: np.ndarray  # the planned contact the source read per tick and leg


@pytest.fixture(scope="module")
def reference(thirdparty: Path) -> Reference:
    """Read once for the tests that use it."""
    from rosbags.highlevel import AnyReader

    bag = thirdparty / "quad-sdk" / "estimator_input_free.bag"
    ref = thirdparty / "quad-sdk" / "estimator_reference_free.csv"
    if not bag.is_file() or not ref.is_file():
        pytest.skip(f"{bag} or {ref} is absent")

    def ns(stamp: Any) -> int:
        return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)

    arrival, state, offsets, contact = [], [], [], []
    state_ns, joints = [], []
    with AnyReader([bag]) as reader:
        for conn, t_ns, raw in reader.messages():
            if conn.topic.endswith("/state/ground_truth"):
                msg = reader.deserialize(raw, conn.msgtype)
                idx = [list(msg.joints.name).index(n) for n in NAMES]
                state_ns.append(t_ns)
                joints.append([np.asarray(getattr(msg.joints, f))[idx]
                               for f in ("position", "velocity", "effort")])
            elif conn.topic.endswith("/local_plan"):
                msg = reader.deserialize(raw, conn.msgtype)
                stamps = [ns(s.header.stamp) for s in msg.states]
                arrival.append(t_ns)
                state.append(ns(msg.state_timestamp))
                offsets.append([s - stamps[0] for s in stamps])
                contact.append([[f.contact for f in s.feet.feet] for s in msg.states])
    plans = PlanMessages(np.array(arrival), np.array(state), np.array(offsets),
                         np.array([len(o) for o in offsets]), np.array(contact, dtype=bool), LEGS)
    with ref.open() as f:
        rows = list(csv.DictReader(f))
    q, qd, effort = (np.array([j[k] for j in joints]) for k in range(3))
    return Reference(
        plans, np.array(state_ns), q, qd, effort,
        np.array([int(r["stamp_ns"]) for r in rows]),
        np.array([[float(r[f"r.{n}"]) for n in NAMES] for r in rows]),
        np.array([[int(r[f"contact.{leg}"]) for leg in LEGS] for r in rows], dtype=bool),
    )


def test_contact_equals_the_sources_on_the_reference_log(reference: Reference) -> None:
    """On Quad-SDK's known answer: the planned contact its estimator read, at every tick."""
    ref = reference
    plans, ticks, expected = ref.plans, ref.ticks, ref.contact
    got, has = plans.contact_at(ticks)
    assert has.all()
    assert np.array_equal(got, expected)
    # the test can fail: a plan arriving at a tick's own stamp is used at that tick, and
    # taking it one tick later changes the contact of some ticks
    late = PlanMessages(plans.arrival_ns + 1, plans.state_ns, plans.offsets_ns, plans.n_states,
                        plans.contact, LEGS)
    assert not np.array_equal(late.contact_at(ticks)[0], expected)


def test_the_model_and_the_plan_rule_reproduce_the_source_end_to_end(reference: Reference) -> None:
    """Quad-SDK's estimator, tick by tick, from this project's leg model and plan rule.

    A plain per-tick loop (DOMAIN.md §3a: latest state and plan at or before each tick, the
    t_up re-zero rule, sign(0) = −1, k = MO_ktau, forward Euler in the source's order) on the
    reference log equals the source's own output to 1e-6 Nm RMS and 1e-5 Nm at worst (the bound
    of issue 10; measured 7.3e-8 and 2.4e-7). It checks the pieces the faithful preset is built
    from, independently of the observer's vectorised runner.
    """
    from mboreplay.quadsdk_leg import estimator_leg, mirror_sign, source_momentum

    ref = reference
    ticks, expected = ref.ticks, ref.r
    planned, _ = ref.plans.contact_at(ticks)
    dirs, k = np.array([1.0, -1.0, 1.0]), np.array([0.546, 0.546, 1.092])
    f_c, f_v = np.array([-0.1977, -0.2242, -0.4360]), np.array([0.0354, 0.0451, -0.0265])
    gain, dt = 25.0, 1.0 / 250.0
    legs = [estimator_leg(mirror_sign(leg)) for leg in LEGS]
    p_hat, r, t_up = np.zeros((4, 3)), np.zeros((4, 3)), np.zeros(4, dtype=np.int64)
    out = np.zeros_like(expected)
    for n, tick in enumerate(ticks):
        latest = int(np.searchsorted(ref.state_ns, tick, side="right")) - 1
        q, qd, effort = ref.q[latest], ref.qd[latest], ref.effort[latest]
        for leg in range(4):
            js = slice(3 * leg, 3 * leg + 3)
            q_o, qd_o = dirs * q[js], dirs * qd[js]
            tau = k * dirs * effort[js] + np.where(qd_o > 0, 1.0, -1.0) * f_c + f_v * qd_o
            if planned[n, leg]:
                t_up[leg] = tick
            if not planned[n, leg] and tick - t_up[leg] < 30_000_000:
                p_hat[leg], r[leg] = 0.0, 0.0
                continue
            model = legs[leg]
            p = source_momentum(model.mass_matrix(q_o) @ qd_o, qd_o)
            dp_hat = tau - model.beta(q_o, qd_o) + r[leg]
            r[leg] = gain * (p - p_hat[leg])
            p_hat[leg] = p_hat[leg] + dp_hat * dt
        out[n] = r.ravel()
    err = out - expected
    assert np.sqrt(np.mean(err**2, axis=0)).max() < 1e-6  # Nm RMS per joint
    assert np.abs(err).max() < 1e-5  # Nm at worst

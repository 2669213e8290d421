"""Planned contact read as the robot's code reads the local plan (DOMAIN.md §3a)."""

from __future__ import annotations

import csv
from pathlib import Path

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


def test_contact_equals_the_sources_on_the_reference_log(thirdparty: Path) -> None:
    """On Quad-SDK's known answer: the planned contact its estimator read, at every tick.

    The plans are read here with rosbags directly, independently of the project's ingestion.
    """
    from rosbags.highlevel import AnyReader

    bag = thirdparty / "quad-sdk" / "estimator_input_free.bag"
    ref = thirdparty / "quad-sdk" / "estimator_reference_free.csv"
    if not bag.is_file() or not ref.is_file():
        pytest.skip(f"{bag} or {ref} is absent")

    def ns(stamp: object) -> int:
        return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)  # type: ignore[attr-defined]

    arrival, state, offsets, contact = [], [], [], []
    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic.endswith("/local_plan")]
        for conn, t_ns, raw in reader.messages(connections=conns):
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
    ticks = np.array([int(r["stamp_ns"]) for r in rows])
    expected = np.array([[int(r[f"contact.{leg}"]) for leg in LEGS] for r in rows], dtype=bool)
    got, has = plans.contact_at(ticks)
    assert has.all()
    assert np.array_equal(got, expected)
    # the test can fail: a plan arriving at a tick's own stamp is used at that tick, and
    # taking it one tick later changes the contact of some ticks
    late = PlanMessages(plans.arrival_ns + 1, plans.state_ns, plans.offsets_ns, plans.n_states,
                        plans.contact, LEGS)
    assert not np.array_equal(late.contact_at(ticks)[0], expected)

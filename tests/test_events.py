"""Entanglement events and the threshold sweep, against the bench's truth."""

from __future__ import annotations

import csv
import itertools
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from mboreplay.events import prepare, sweep
from mboreplay.ingest import ingest

LOGS = Path(__file__).resolve().parents[1] / "logs"
THRESHOLD_NM = 2.0  # the robot's tau_contact_start (DOMAIN §4)
TRUTH_NM = 1.0  # [events] truth_nm's default


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "mboreplay", *args], capture_output=True,
                          text=True, check=False)


@pytest.fixture(scope="module")
def bench() -> dict[str, object]:
    """The shipped bench logs with truth, replayed with the true parameters."""
    names = ("bungee_default.bag", "free.bag", "wire.bag", "bungee.bag")
    return {n: prepare(ingest(LOGS / n), policies=("none", "swing", "match"), params="truth")
            for n in names}


def _end(td: float) -> float:
    """A swing's end: its touchdown, or beyond the log for the last, unfinished one."""
    return float(td) if math.isfinite(td) else math.inf


def _truth_by_hand(log, legs, phases, truth_nm: float) -> list[tuple[str, int, float]]:
    """(leg, swing, onset s) of every entangled swing, straight from the truth topic.

    Independent of mboreplay.events: the raw ground_truth/obstacle_joint_torques samples
    inside [lift-off, touchdown), hip and knee in the observer's obstruction-positive sign
    (DOMAIN §3: hip −1, knee +1), entangled above truth_nm; the onset is where that contact
    began (the last zero before the first sample above truth_nm).
    """
    import numpy as np

    st = log.stream("truth_tau_ext")
    tau = np.asarray(st.fields["tau"], dtype=float)
    out = []
    for leg, joints in legs.items():
        hip, knee = st.columns.index(joints[1]), st.columns.index(joints[2])
        y = np.maximum(-tau[:, hip], tau[:, knee])
        for si, (lo, td) in enumerate(phases.legs[leg].swings()):
            inside = np.flatnonzero((st.t >= lo - 1e-9) & (st.t < _end(td) - 1e-9))
            if len(inside) and y[inside].max() > truth_nm:
                k = int(np.argmax(y[inside] > truth_nm))
                while k > 0 and y[inside[k - 1]] > 0.0:
                    k -= 1
                out.append((leg, si, float(st.t[inside[k]])))
    return out


def _by_hand(p, policy: str, thr: float, truth: list[tuple[str, int, float]]) -> dict[str, int]:
    """Detected and early entangled swings at one threshold, one swing at a time."""
    import numpy as np

    detected = early = 0
    for leg, si, onset in truth:
        lo, td = p.phases.legs[leg].swings()[si]
        joints = p.legs[leg]
        x = np.max(p.tau[policy][:, [p.joints.index(joints[1]), p.joints.index(joints[2])]],
                   axis=1)
        after = (p.t >= lo + p.window_s - 1e-9) & (p.t < _end(td) - 1e-9)
        above = after & (x > thr)
        detected += bool(np.any(above & (p.t >= onset - 1e-9)))
        early += bool(above.any() and p.t[np.argmax(above)] < onset - 1e-9)
    return {"detected": detected, "early": early}


def test_the_sweep_counts_against_the_truth_by_hand(bench) -> None:
    """Entanglements, detections and early triggers of the one-pass sweep, recounted one
    swing and one threshold at a time from the truth topic itself."""
    p = bench["bungee.bag"]
    truth = _truth_by_hand(p.log, p.legs, p.phases, TRUTH_NM)
    thresholds = [0.5, 1.0, 2.0, 3.0]
    rows = sweep([p], thresholds)
    assert len(truth) > 10
    for r in rows:
        assert r["entanglements"] == len(truth)
        hand = _by_hand(p, r["policy"], r["threshold_nm"], truth)
        assert (r["detected"], r["early_triggers"]) == (hand["detected"], hand["early"]), r
    # and the events at one threshold carry the same summary as the sweep's row
    ev = p.events("swing", THRESHOLD_NM, ("hip", "knee"))
    row = next(r for r in rows if r["policy"] == "swing" and r["threshold_nm"] == THRESHOLD_NM)
    assert ev.truth == {k: v for k, v in row.items() if k not in ("threshold_nm", "policy")}


def test_an_entanglement_the_ideal_observer_shows_is_detected(bench) -> None:
    """Where the truth through the observer's own filter (each rule's ideal output) exceeds
    the threshold by more than the estimate's noise floor, the estimate crosses it too.

    (With `none` the floor is the stance torque leaking into swing, 4–5 Nm: no margin.)
    """
    clear = 0
    for name in ("bungee_default.bag", "bungee.bag"):
        p = bench[name]
        for policy in ("swing", "match"):
            ev = p.events(policy, THRESHOLD_NM, ("hip", "knee"))
            margin = max(ev.floor_nm.values())  # the 99th percentile of |τ̂| on free swings
            for e in ev.events:
                if e.truth_kind != "entangled":
                    continue
                joints = p.legs[e.leg]
                cols = [p.joints.index(joints[1]), p.joints.index(joints[2])]
                end = e.t_touchdown if e.t_touchdown is not None else p.t[-1] + 1
                k = (p.t >= max(e.t_truth_contact, e.t_liftoff + p.window_s)) & (p.t < end)
                assert p.truth_tau is not None
                if k.any() and p.truth_tau[policy][k][:, cols].max() > THRESHOLD_NM + margin:
                    clear += 1
                    assert e.latency_s is not None and e.latency_s >= 0, (name, policy, e)
    assert clear >= 10


def test_free_walking_has_at_most_one_false_trigger_per_100_swings(bench) -> None:
    rows = sweep([bench["free.bag"]], [1.0, THRESHOLD_NM])
    by = {(r["threshold_nm"], r["policy"]): r for r in rows}
    assert by[(THRESHOLD_NM, "swing")]["contact_free_swings"] >= 40
    assert by[(THRESHOLD_NM, "swing")]["false_per_100"] <= 1.0
    # without re-zeroing the stance torque leaking into early swing trips a 1 Nm threshold in
    # most swings; with it, none (Fig. 6's argument, side by side)
    assert by[(1.0, "none")]["false_per_100"] > 20.0
    assert by[(1.0, "swing")]["false_per_100"] <= 1.0


def test_a_wire_gives_small_events_that_do_not_trigger(bench) -> None:
    ev = bench["wire.bag"].events("swing", THRESHOLD_NM, ("hip", "knee")).to_dict()
    assert ev["truth"]["weak_contacts"] > 0  # the wire touched the legs
    assert ev["obstructed"] == 0  # …below the threshold (Fig. 6, bottom)
    touched = [e for e in ev["events"] if e["truth_contact"]]
    assert max(e["peak_nm"] for e in touched) < THRESHOLD_NM
    # the estimate did see them: above the noise floor measured on the contact-free swings
    floor = max(ev["noise_floor_nm"].values())
    assert max(e["peak_nm"] for e in touched) > floor


@pytest.fixture(scope="module")
def rigid_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    pytest.importorskip("mujoco")
    from mboreplay.sim.run import RunOptions, simulate

    path = tmp_path_factory.mktemp("rigid") / "rigid.bag"
    simulate(RunOptions("rigid", "default", duration_s=5.0, seed=0, truth_seed=1), path, "bag")
    return path


def test_a_rigid_obstacle_is_classed_rigid(rigid_log: Path) -> None:
    """A rigid beam stops the leg as the torque rises: most of its detected entanglements are
    classed rigid and none is given another class, with the report's replay (the model's own
    parameters, which the class rule was measured with).

    Measured: 8 of 9 rigid; the other's knee peaks at 7.9 Nm on a still leg, just under the
    rule's 8 (which a bungee at its 8 cm knee, ~4 Nm, is kept well clear of).
    """
    from mboreplay.obstacle_class import event_candidate, precision

    ev = prepare(ingest(rigid_log), policies=("swing",)).events(
        "swing", THRESHOLD_NM, ("hip", "knee"))
    hits = [e for e in ev.events if e.obstructed and e.truth_contact
            and e.latency_s is not None and e.latency_s >= 0]
    assert len(hits) >= 5
    assert {e.cls for e in hits} <= {"rigid", "unclassified"}
    rigid = [e for e in hits if e.cls == "rigid"]
    assert len(rigid) >= 0.8 * len(hits)
    for e in rigid:  # the rule's own reading of the features the event records
        assert event_candidate(e) == "rigid"
        assert e.confidence == round(precision("rigid") or 0.0, 3)


def test_cli_writes_events_and_the_sweep(tmp_path: Path) -> None:
    out_csv, out_json = tmp_path / "events.csv", tmp_path / "events.json"
    proc = _cli("events", str(LOGS / "bungee_default.bag"), "--params", "truth", "--out",
                str(out_csv))
    assert proc.returncode == 0, proc.stderr
    with out_csv.open() as f:
        rows = list(csv.DictReader(f))
    assert rows and {"leg", "swing", "t_trigger", "class", "latency_s"} <= set(rows[0])
    assert sum(r["obstructed"] == "True" for r in rows) >= 15
    proc = _cli("events", str(LOGS / "free.bag"), str(LOGS / "bungee_default.bag"), "--params",
                "truth", "--sweep", "1:3:1", "--json", "--out", str(out_json))
    assert proc.returncode == 0, proc.stderr
    rec = json.loads(proc.stdout)
    assert rec == json.loads(out_json.read_text())
    assert {r["policy"] for r in rec["sweep"]} == {"none", "swing", "match"}
    assert [r["threshold_nm"] for r in rec["sweep"]][::3] == [1.0, 2.0, 3.0]
    assert all("early_triggers" in r and r["truth_nm"] == TRUTH_NM for r in rec["sweep"])
    bad = _cli("events", str(LOGS / "free.bag"), "--sweep", "3:1:1")
    assert bad.returncode == 2 and "STOP" in bad.stderr and "Traceback" not in bad.stderr


def test_one_truth_on_fresh_underbrush_runs(underbrush_runs) -> None:
    """Bench runs with seeds logs/ does not ship (1 and 2; logs/ uses 0), rigid, rope, soft
    and bungee under the underbrush controller: one sweep per run over 0.5–4 Nm."""
    fresh = [p for p in underbrush_runs
             if p.stem.split("-")[0] in ("rigid", "rope", "soft", "bungee")
             and p.stem.split("-")[-1] in ("1", "2")]
    assert len(fresh) == 8
    thresholds = [0.5 + 0.25 * k for k in range(15)]
    total = 0
    for path in fresh:
        p = prepare(ingest(path), policies=("none", "swing", "match"), params="truth")
        rows = sweep([p], thresholds)
        # the same truth for every policy and threshold, and it is the truth topic's own
        counts = {r["entanglements"] for r in rows}
        assert counts == {len(_truth_by_hand(p.log, p.legs, p.phases, TRUTH_NM))}, path.name
        total += counts.pop()
        for policy in ("none", "swing", "match"):
            mine = [r for r in rows if r["policy"] == policy]
            recall = [r["detected"] for r in mine]
            # a point above a higher threshold is above every lower one: recall cannot rise
            assert all(a >= b for a, b in itertools.pairwise(recall)), (path.name, policy, recall)
            for r in mine:
                assert r["detected"] + r["missed"] == r["entanglements"]
                lat = r["latency_s"]
                assert lat["median"] is None or 0.0 <= lat["median"] <= lat["p95"], r
            for e in p.events(policy, THRESHOLD_NM, ("hip", "knee")).events:
                assert e.latency_s is None or e.latency_s >= 0.0, (path.name, policy, e)
    assert total > 20


def test_by_start_splits_every_swing(bench) -> None:
    """by_start's groups add up to the whole; swings of a log without commands are `unknown`."""
    from dataclasses import replace

    import numpy as np

    with_cmd = bench["bungee.bag"]
    truth = with_cmd.swing_truth()
    assert truth is not None and (truth.starts_retracting == 1).any()  # carry-overs there
    other = bench["bungee_default.bag"]
    t2 = other.swing_truth()
    assert t2 is not None
    without = replace(other, _truth=replace(t2, starts_retracting=np.full(len(t2), -1)))
    for rows in (sweep([with_cmd], [THRESHOLD_NM]), sweep([with_cmd, without], [THRESHOLD_NM])):
        for r in rows:
            groups = r["by_start"].values()
            for key, total in (("swings", "contact_free_swings"), ("detected", "detected"),
                               ("false_triggers", "false_triggers"),
                               ("entanglements", "entanglements"),
                               ("early_triggers", "early_triggers")):
                assert sum(g[key] for g in groups) == r[total], (key, r)
    assert set(rows[0]["by_start"]) == {"retracting", "normal", "unknown"}
    assert rows[0]["by_start"]["unknown"]["swings"] == int((t2.kind == "free").sum())

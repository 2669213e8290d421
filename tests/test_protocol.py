"""`mboreplay protocol`: Table I's protocol per estimator variant, through the CLI, tiny.

2 strategies × 1 seed × 2 estimator variants × 3 s on the cords (the first cord, at 0.9 m, is
met at about 2.5 s): on a process pool, resumed, on a real Dask LocalCluster, and `report` on
the output directory. Every run fails at this length (no cord is cleared in 3 s), so each has a
cause, checked against the log's truth read here independently.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from mboreplay.ingest import ingest
from mboreplay.paper import TABLE_I
from mboreplay.protocol.table import protocol_tables

ROOT = Path(__file__).resolve().parents[1]
TINY = ["--strategies", "default,underbrush", "--variants", "as-coded,match+no-viscous",
        "--seeds", "1", "--duration", "3"]
STEMS = sorted(f"bungee-{s}-{v}-s0" for s in ("default", "underbrush")
               for v in ("as-coded", "match+no-viscous"))


def protocol(*args: Any, cache: Path, env: dict[str, str] | None = None,
             ) -> subprocess.CompletedProcess[str]:
    """`python -m mboreplay protocol ARGS`."""
    return subprocess.run(
        [sys.executable, "-m", "mboreplay", "protocol", *map(str, args)], cwd=ROOT,
        env={**os.environ, "MBOREPLAY_CACHE_DIR": str(cache), **(env or {})},
        capture_output=True, text=True, timeout=600, check=False)


def _record(done: subprocess.CompletedProcess[str]) -> dict[str, Any]:
    assert done.returncode == 0 and "Traceback" not in done.stderr, done.stderr
    return json.loads(done.stdout)


def _without_wall(rec: dict[str, Any]) -> dict[str, Any]:
    """The record without what depends on the machine (times, the directory)."""
    out = {k: v for k, v in rec.items() if k not in ("wall_s", "run_wall_s", "out")}
    return json.loads(json.dumps(out).replace(rec["out"], "OUT"))


@pytest.fixture(scope="module")
def cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("protocol-cache")


@pytest.fixture(scope="module")
def on_pool(tmp_path_factory: pytest.TempPathFactory, cache: Path) -> tuple[Path, dict]:
    out = tmp_path_factory.mktemp("protocol") / "runs"
    done = protocol(out, *TINY, "--workers", "2", "--json", cache=cache)
    return out, _record(done)


def test_the_protocol_runs_every_trial_and_writes_its_log(on_pool: tuple[Path, dict]) -> None:
    out, rec = on_pool
    assert rec["trials"] == rec["ran"] == 4 and rec["resumed"] == 0 and not rec["errors"]
    assert sorted(p.stem for p in out.glob("*.bag")) == STEMS
    assert sorted(p.stem for p in out.glob("*.json")) == STEMS
    assert [b["variant"] for b in rec["table_i"]] == ["as-coded", "match+no-viscous"]
    for block in rec["table_i"]:
        assert [r["strategy"] for r in block["rows"]] == ["default", "underbrush"]
        for row in block["rows"]:
            paper = TABLE_I[row["strategy"]]
            assert row["paper"]["power_free_w"] == paper.power_free_w
            # 3 s end before the first cord is passed: not a failure to clear, not judged
            assert row["success"] == "0/0" and row["not_judged"] == 1
            assert row["cleared"] == "0/4"
            (log,) = row["logs"]
            summary = json.loads((out / log.replace(".bag", ".json")).read_text())["summary"]
            # one seed: the mean is the run's own measure, with no spread
            assert row["power_free_w"]["mean"] == round(summary["power_free_w"], 1)
            assert row["power_free_w"]["spread"] is None
            # obstructed swings come from the truth and the plan alone: the same for both
            # strategies up to 3 s only where the motion is the same; the found ones are fewer
            det = json.loads((out / log.replace(".bag", ".json")).read_text())["detection"]
            assert 0 <= det["in_time"] <= det["detected"] <= det["obstructed"] >= 1, det
            assert row["detection"] == {k: det[k] for k in ("obstructed", "detected", "in_time")}
            if det["first_over_s"] is not None:
                assert det["first_over_s"] >= 0.0
            # the log records the variant the run says it ran
            obs = ingest(out / log, use_cache=False).meta.truth_params["observer"]
            assert obs["variant"] == block["variant"] == summary["estimator"]


def test_only_the_reaction_feels_the_estimator(on_pool: tuple[Path, dict]) -> None:
    # The default controller never reads τ̂: its run is the same under every variant, to the
    # bit (the bench is deterministic given its seeds); only the logged estimates differ.
    out, _ = on_pool

    def summary(stem: str) -> dict[str, Any]:
        s = json.loads((out / f"{stem}.json").read_text())["summary"]
        return {k: v for k, v in s.items() if k not in ("estimator", "wall_s")}

    assert summary("bungee-default-as-coded-s0") == summary("bungee-default-match+no-viscous-s0")
    a, b = (ingest(out / f"bungee-default-{v}-s0.bag", use_cache=False)
            for v in ("as-coded", "match+no-viscous"))
    np.testing.assert_array_equal(a.q, b.q)
    assert not np.array_equal(a.stream("observer_logged").fields["tau"],
                              b.stream("observer_logged").fields["tau"])


def test_a_failed_run_names_the_obstacle_and_what_the_reaction_did(
        on_pool: tuple[Path, dict]) -> None:
    out, rec = on_pool
    for stem in STEMS:
        record = json.loads((out / f"{stem}.json").read_text())
        cause = record["cause"]
        assert cause is not None, stem
        log = ingest(out / f"{stem}.bag", use_cache=False)
        truth = log.stream("truth_contact")
        contact = np.asarray(truth.fields["contact"], dtype=bool)
        # the legs the truth has on a cord in the last 2 s, and when each first touched it
        expected = {}
        for leg in ("FL", "BL", "FR", "BR"):
            hits = np.flatnonzero(contact[:, truth.columns.index(leg)] & (truth.t >= 1.0))
            if len(hits):
                expected[leg] = round(float(truth.t[hits[0]]), 3)
        assert expected, stem
        assert {h["leg"]: h["contact_from_s"] for h in cause["held_by"]} == expected
        assert "the obstacle at 0.90 m" in cause["why"]
        if "default" in stem:
            assert "default has no reaction" in cause["why"]
        else:  # the reaction's input in each swing in contact: τ̂ against the trigger
            swings = [s for h in cause["held_by"] for s in h["swings"]]
            assert swings and all("τ̂ peak" in s["what"] for s in swings)
            for s in swings:
                if s["retractions_logged"] == 0 and "stayed below" in s["what"]:
                    assert max(s["tau_hat_peak_nm"].values()) <= 2.0
    assert sorted(r["log"] for r in rec["runs"]) == [f"{s}.bag" for s in STEMS]


def test_a_complete_directory_is_resumed_not_rerun(on_pool: tuple[Path, dict],
                                                   cache: Path) -> None:
    out, first = on_pool
    stamps = {p.name: p.stat().st_mtime_ns for p in out.iterdir()}
    again = _record(protocol(out, *TINY, "--json", cache=cache))
    assert again["ran"] == 0 and again["resumed"] == 4
    assert {p.name: p.stat().st_mtime_ns for p in out.iterdir()} == stamps
    assert _without_wall(again)["table_i"] == _without_wall(first)["table_i"]


def test_a_cause_of_an_older_analysis_is_worked_out_again(on_pool: tuple[Path, dict],
                                                          cache: Path) -> None:
    out, _ = on_pool
    path = out / f"{STEMS[0]}.json"
    record = json.loads(path.read_text())
    log_stamp = (out / f"{STEMS[0]}.bag").stat().st_mtime_ns
    path.write_text(json.dumps({**record, "cause_version": 1, "cause": {"why": "old"}}))
    again = _record(protocol(out, *TINY, "--json", cache=cache))
    assert again["ran"] == 0 and again["resumed"] == 4 and again["causes_redone"] == 1
    assert (out / f"{STEMS[0]}.bag").stat().st_mtime_ns == log_stamp  # not simulated again
    assert json.loads(path.read_text())["cause"] == record["cause"]


def test_a_truncated_log_is_run_again(tmp_path: Path, cache: Path) -> None:
    args = ["--strategies", "default", "--variants", "as-coded", "--seeds", "1",
            "--duration", "0.5"]
    first = _record(protocol(tmp_path, *args, "--json", cache=cache))
    assert first["ran"] == 1
    log = tmp_path / "bungee-default-as-coded-s0.bag"
    log.write_bytes(log.read_bytes()[:1000])  # an interrupted copy: not the recorded size
    again = _record(protocol(tmp_path, *args, "--json", cache=cache))
    assert again["ran"] == 1 and again["resumed"] == 0
    assert log.stat().st_size == json.loads(log.with_suffix(".json").read_text())["log_bytes"]


def test_on_a_dask_cluster_the_table_is_the_pools(on_pool: tuple[Path, dict], cache: Path,
                                                  tmp_path: Path) -> None:
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(processes=True, n_workers=2, threads_per_worker=1,
                                  host="127.0.0.1", dashboard_address=None) as cluster:
        rec = _record(protocol(tmp_path / "runs", *TINY, "--scheduler",
                               cluster.scheduler_address, "--json", cache=cache))
    assert rec["ran"] == 4
    # the bench is deterministic given its seeds: the same logs, so the same table and causes
    assert _without_wall(rec) == {**_without_wall(on_pool[1])}


def test_bad_options_are_one_line(tmp_path: Path, cache: Path) -> None:
    for args, words in ((["--variants", "fast"], "unknown part 'fast'"),
                        (["--variants", "identified"], "needs the parameter file"),
                        (["--strategies", "hover"], "unknown ['hover']"),
                        (["--workers", "2", "--scheduler", "tcp://127.0.0.1:1"], "choose one")):
        done = protocol(tmp_path / "x", *args, cache=cache)
        assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1, done.stderr
        assert words in done.stderr, done.stderr


def test_table_i_per_variant_has_the_mean_and_spread_over_seeds() -> None:
    # Known answer: P_f 100, 110, 120 W over three seeds is 110 ± 10 W (sample sd, ddof 1).
    def record(seed: int, p_f: float, success: bool) -> dict[str, Any]:
        summary = {"success": success, "obstacles": {"total": 4, "cleared": 4 if success else 2},
                   "power_free_w": p_f, "power_obstacles_w": 150.0, "speed_free_mps": 0.4,
                   "speed_obstacles_mps": None, "why": "why"}
        return {"trial": {"variant": "match", "scenario": "bungee", "strategy": "underbrush",
                          "seed": seed}, "summary": summary, "log": f"s{seed}.bag",
                "cause": None if success else {"why": "held"}}

    short = record(3, 130.0, False)
    short["summary"]["why"] = "not a failure to clear: within 14 s the robot got 3.07 m"
    recs = [record(0, 100.0, True), record(1, 110.0, False), record(2, 120.0, True)]
    (block,) = protocol_tables([*recs, short], ["match"])["table_i"]
    (row,) = block["rows"]
    assert row["success"] == "2/3" and row["not_judged"] == 1  # the short run is not judged
    (block,) = protocol_tables(recs, ["match"])["table_i"]
    (row,) = block["rows"]
    assert row["power_free_w"] == {"mean": 110.0, "spread": 10.0, "seeds": [100.0, 110.0, 120.0]}
    assert row["power_obstacles_w"]["spread"] == 0.0
    assert row["speed_obstacles_mps"] == {"mean": None, "spread": None, "seeds": [None] * 3}
    assert row["success"] == "2/3" and row["cleared"] == "10/12"
    assert row["failed"] == [{"log": "s1.bag", "why": "held"}]


def test_report_on_the_directory_has_table_i_per_variant(on_pool: tuple[Path, dict],
                                                         cache: Path, tmp_path: Path) -> None:
    out, rec = on_pool
    done = subprocess.run(
        [sys.executable, "-m", "mboreplay", "report", str(out), "--out", str(tmp_path / "r"),
         "--json"], cwd=ROOT, env={**os.environ, "MBOREPLAY_CACHE_DIR": str(cache)},
        capture_output=True, text=True, timeout=600, check=False)
    assert done.returncode == 0, done.stderr
    table = json.loads(done.stdout)["tables"]["table1"]
    assert [(r["variant"], r["strategy"]) for r in table] == [
        ("as-coded", "default"), ("as-coded", "underbrush"),
        ("match+no-viscous", "default"), ("match+no-viscous", "underbrush")]
    mine = {(b["variant"], r["strategy"]): r for b in rec["table_i"] for r in b["rows"]}
    for r in table:
        assert r["logs"] == [f"runs/{mine[(r['variant'], r['strategy'])]['logs'][0]}"]
        assert r["cleared"] == "0/4"
        # the report measures P_f from the logged effort, the protocol from the bench's true
        # torque at 2 kHz: within the 2 % that test_report_numbers justifies
        bench = mine[(r["variant"], r["strategy"])]["power_free_w"]["mean"]
        assert abs(r["power_free_w"] - bench) <= 0.02 * bench
    page = (tmp_path / "r" / "index.html").read_text(encoding="utf-8")
    assert "robot estimator: as-coded" in page and "robot estimator: match+no-viscous" in page


def test_the_plan_has_every_trial_reaction_first_and_table_ii_on_request() -> None:
    from mboreplay.protocol.trials import plan_trials

    variants = ["as-coded", "match"]
    trials = plan_trials(list(TABLE_I), variants, 3, 14.0)
    assert len(trials) == 5 * 2 * 3 and len({t.stem for t in trials}) == 30
    # the reaction's runs first (the only ones a variant changes), seeds outermost
    assert [t.strategy for t in trials[:6]] == ["underbrush"] * 6
    assert [t.seed for t in trials[:6]] == [0, 0, 1, 1, 2, 2]
    assert {t.truth_seed - t.seed for t in trials} == {1}
    more = plan_trials(["underbrush"], ["match"], 1, 5.0, table_ii=True)
    assert sorted(t.scenario for t in more) == ["bungee", "mixed", "rigid", "rope", "soft"]
    assert {t.strategy for t in more} == {"underbrush"}


def test_table_ii_obstacle_types_on_request(tmp_path: Path, cache: Path) -> None:
    from mboreplay.paper import TABLE_II

    rec = _record(protocol(tmp_path, "--strategies", "underbrush", "--variants", "as-coded",
                           "--seeds", "1", "--duration", "1", "--table-ii", "--workers", "2",
                           "--json", cache=cache))
    assert rec["trials"] == 5 and not rec["errors"]  # the cords, and four obstacle types
    (block,) = rec["table_ii"]
    assert [r["obstacle"] for r in block["rows"]] == ["soft", "rope", "rigid", "mixed"]
    assert all(r["paper"] == TABLE_II[r["obstacle"]] and r["runs"] == 1 for r in block["rows"])
    assert (tmp_path / "rigid-underbrush-as-coded-s0.bag").exists()


def test_swing_detection_times_a_known_trigger(on_pool: tuple[Path, dict]) -> None:
    # Known answers: τ̂ zero but for one 3 Nm pulse on a leg's knee in an obstructed swing.
    # Before the contact's onset it finds nothing; after it and more than t_down before
    # touchdown it is found in time; within t_down of touchdown, found but too late.
    from mboreplay.check import Estimates, _runs
    from mboreplay.plan import PlanMessages, to_ns
    from mboreplay.protocol.cause import swing_detection
    from mboreplay.quadsdk import legs_of
    from mboreplay.reaction import ReactionParams, react

    out, _ = on_pool
    log = ingest(out / "bungee-underbrush-as-coded-s0.bag", use_cache=False)
    legs = {k: tuple(v) for k, v in legs_of(log.joints).items()}
    obs = log.stream("observer_logged")
    t_ns = to_ns(obs.t)
    zero = {leg: np.zeros((len(t_ns), 2)) for leg in legs}
    base = swing_detection(log, Estimates(t_ns, zero, "zero"))
    assert base["obstructed"] >= 1 and base["detected"] == base["in_time"] == 0
    ticks = to_ns(log.stream("command").t)
    rx = react(ticks, PlanMessages.from_stream(log.stream("local_plan")), t_ns, zero)
    truth = log.stream("truth_contact")
    t_down = ReactionParams().t_down
    chosen = None
    for leg in legs:  # an obstructed swing met early enough, that ends within the log
        on = np.asarray(truth.fields["contact"], dtype=bool)[:, truth.columns.index(leg)]
        for a, b in _runs(rx.legs[leg].swing):
            lo, hi = np.searchsorted(truth.t, [ticks[a] * 1e-9, ticks[b - 1] * 1e-9 + 1e-9])
            hits = np.flatnonzero(on[lo:hi])
            td = rx.legs[leg].t_td_ns[b - 1] * 1e-9
            if (chosen is None and len(hits) and td < obs.t[-1]
                    and truth.t[lo + hits[0]] < td - t_down - 0.02):
                chosen = (leg, float(truth.t[lo + hits[0]]), float(td))
    assert chosen is not None, "no obstructed swing met early enough in this run"
    leg, onset, td = chosen

    def pulse(at_s: float) -> dict[str, Any]:
        tau = {leg: v.copy() for leg, v in zero.items()}
        k = int(np.searchsorted(t_ns, round(at_s * 1e9)))
        tau[leg][k, 1] = 3.0
        return swing_detection(log, Estimates(t_ns, tau, "pulse"))

    early = pulse(onset - 0.012)
    assert early["detected"] == 0  # before the cord touched: not a detection of it
    found = pulse(onset + 0.008)
    assert (found["detected"], found["in_time"]) == (1, 1)
    late = pulse(td - t_down / 2)
    assert (late["detected"], late["in_time"]) == (1, 0)
    assert base["obstructed"] == early["obstructed"] == late["obstructed"]

"""The regress comparison and baseline file on made-up summaries (mboreplay.regress)."""

from __future__ import annotations

import copy
import json
from pathlib import Path
from typing import Any

import pytest

from mboreplay.regress.baseline import Baseline, BaselineError, dumps
from mboreplay.regress.compare import Tolerances, compare_logs
from mboreplay.regress.stages import quantile_name, rounded

TOL = Tolerances()


def summary() -> dict[str, Any]:
    leg = {
        "events": {"swing": {"swings": 10, "count": 2, "triggers": [
            {"t_s": 1.0, "peak_nm": 3.0, "joint": "knee", "class": "rigid", "swing": 2},
            {"t_s": 2.0, "peak_nm": 4.0, "joint": "hip", "class": "soft", "swing": 5}]}},
        "decisions": {"retractions": [[1.0, 1.1], [2.0, 2.2]]},
        "check": {"swings": 10, "agree": 9,
                  "mismatches": [{"swing": 5, "kind": "offline only", "tick_s": 2.0}]},
        "tau_ext": {"swing": {"knee": {"swing": {"p5": -1.0, "p50": 0.0, "p95": 2.0}}}},
    }
    return {"content_hash": "ab", "duration_s": 6.0, "preset": "exact", "agreement": 0.9,
            "notes": [], "legs": {"FL": leg}}


def changed(edit: Any) -> list[tuple[str, Any, Any, Any]]:
    now = copy.deepcopy(summary())
    edit(now["legs"]["FL"] if "legs" in now else now, now)
    return [(c.metric, c.baseline, c.now, c.delta)
            for c in compare_logs({"a": summary()}, {"a": now}, TOL)]


def test_identical_summaries_have_no_change() -> None:
    assert changed(lambda leg, s: None) == []


def test_within_the_tolerances_is_unchanged_and_beyond_is_a_change() -> None:
    def small(leg: dict[str, Any], _s: Any) -> None:
        ev = leg["events"]["swing"]["triggers"][0]
        ev["t_s"] += 0.0009  # < time_s
        ev["peak_nm"] += 9e-6  # < peak_abs_nm + peak_rel·3
        leg["decisions"]["retractions"][0][1] += 0.0009
        leg["tau_ext"]["swing"]["knee"]["swing"]["p95"] += 2.9e-6  # < 1e-6 + 1e-6·2
    assert changed(small) == []

    def large(leg: dict[str, Any], _s: Any) -> None:
        ev = leg["events"]["swing"]["triggers"][0]
        ev["t_s"] += 0.002  # one 2 ms control tick
        ev["peak_nm"] += 2e-5
        leg["tau_ext"]["swing"]["knee"]["swing"]["p95"] += 4e-6
    got = {m: d for m, _b, _n, d in changed(large)}
    assert got["events.swing.swing 2.t_s"] == pytest.approx(0.002)
    assert got["events.swing.swing 2.peak_nm"] == pytest.approx(2e-5)
    assert got["tau_ext.swing.knee.swing.p95"] == pytest.approx(4e-6)


def test_events_pair_by_swing_retractions_by_overlap() -> None:
    def edit(leg: dict[str, Any], _s: Any) -> None:
        ev = leg["events"]["swing"]
        ev["triggers"][1]["joint"] = "knee"
        ev["triggers"].append({"t_s": 3.0, "peak_nm": 2.5, "joint": "hip", "class": "rope",
                               "swing": 7})
        ev["count"] = 3
        del ev["triggers"][0]
        leg["decisions"]["retractions"] = [[2.004, 2.2], [3.0, 3.1]]
    got = changed(edit)
    assert ("events.swing.trigger", summary()["legs"]["FL"]["events"]["swing"]["triggers"][0],
            None, "gone") in got
    assert ("events.swing.swing 5.joint", "hip", "knee", "changed") in got
    assert any(m == "events.swing.trigger" and d == "new" and n["swing"] == 7
               for m, _b, n, d in got)
    # [1.0, 1.1] gone; [2.0, 2.2] and [2.004, 2.2] overlap: its start moved; [3.0, 3.1] new
    assert ("decisions.retraction", [1.0, 1.1], None, "gone") in got
    assert ("decisions.retraction", None, [3.0, 3.1], "new") in got
    moved = [x for x in got if x[0] == "decisions.retraction@2.000s.start"]
    assert moved and moved[0][3] == pytest.approx(0.004)


def test_check_and_whole_log_changes() -> None:
    def edit(leg: dict[str, Any], s: dict[str, Any]) -> None:
        leg["check"]["agree"] = 10
        leg["check"]["mismatches"] = []
        s["content_hash"] = "cd"
        s["agreement"] = 1.0
    got = changed(edit)
    assert ("check.agree", 9, 10, 1) in got
    assert ("check.mismatch", {"swing": 5, "kind": "offline only", "tick_s": 2.0}, None,
            "gone") in got
    assert ("log.content_hash", "ab", "cd", "changed") in got
    assert ("check.agreement", 0.9, 1.0, pytest.approx(0.1)) in got
    # a log new in the corpus, one of the baseline that was not run
    changes = compare_logs({"a": summary()}, {"b": summary()}, TOL)
    assert [(c.log, c.delta) for c in changes] == [("a", "gone"), ("b", "new")]


def test_decisions_are_listed_before_events_and_tau() -> None:
    def edit(leg: dict[str, Any], _s: Any) -> None:
        leg["tau_ext"]["swing"]["knee"]["swing"]["p5"] = -2.0
        leg["events"]["swing"]["swings"] = 11
        leg["decisions"]["retractions"].pop()
    order = [m.split(".")[0] for m, *_ in changed(edit)]
    assert order == sorted(order, key=["decisions", "check", "events", "tau_ext"].index)


def test_the_baseline_file_is_stable_and_reads_back(tmp_path: Path) -> None:
    base = Baseline({"b.bag": summary(), "a.bag": summary()}, {"replay": {"gain": None}})
    path = base.write(tmp_path / "b.json")
    text = path.read_text()
    assert text == base.to_json() and json.loads(text)["logs"]["a.bag"] == summary()
    # sorted keys: a.bag before b.bag; an event on one line with its keys sorted
    assert text.index('"a.bag"') < text.index('"b.bag"')
    assert ('{"class": "rigid", "joint": "knee", "peak_nm": 3.0, "swing": 2, "t_s": 1.0}'
            in text)
    again = Baseline.read(path)
    assert again.logs == base.logs and again.config == base.config and again.schema == 1
    assert json.loads(dumps({"x": [float("nan")]})) == {"x": [None]}  # never NaN in JSON
    (tmp_path / "bad.json").write_text("{")
    with pytest.raises(BaselineError, match=r"bad\.json: not a regress baseline"):
        Baseline.read(tmp_path / "bad.json")


def test_summary_numbers() -> None:
    assert [quantile_name(q) for q in (0.05, 0.5, 0.95, 0.999)] == ["p5", "p50", "p95",
                                                                     "p99.9"]
    assert rounded(1 / 3) == 0.3333333333 and rounded(float("nan")) is None
    assert rounded(None) is None

"""Tables I and II add up: every total is the sum of the rows it covers, on real outcomes."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from mboreplay.outcome import CLEARED, NOT_REACHED, ObstacleState, Outcome
from mboreplay.tables import Run, table_i, table_ii

EXAMPLE = Path(__file__).resolve().parents[1] / "reports" / "example" / "report.json"


def _outcome(statuses: list[str], success: bool | None) -> Outcome:
    obstacles = [ObstacleState(f"o{i}", "bungee", 0.9 + 0.7 * i, s)
                 for i, s in enumerate(statuses)]
    return Outcome(success, "test", sum(s == CLEARED for s in statuses), len(statuses), 3.0,
                   success is False, obstacles)


def _frac(cell: str | None) -> tuple[int, int]:
    if not cell:
        return 0, 0
    k, n = cell.split("/")
    return int(k), int(n)


def _check_totals(rows: list[dict]) -> None:
    """Each total row equals the sums over the rows it covers."""
    body = [r for r in rows if not r["total"]]
    for total in (r for r in rows if r["total"]):
        covered = [r for r in body if r["in_paper"]] if total["obstacle"] == "total" else body
        assert total["logs"] == [n for r in covered for n in r["logs"]]
        for key in ("success", "cleared"):
            sums = [sum(_frac(r[key])[i] for r in covered) for i in (0, 1)]
            assert _frac(total[key]) == tuple(sums), (total["obstacle"], key)
        for key in ("judged", "not_judged"):
            assert total[key] == sum(r[key] for r in covered), (total["obstacle"], key)
        reached = [r["not_reached"] for r in covered if r["not_reached"] is not None]
        assert total["not_reached"] == (sum(reached) if reached else None)


def test_table_ii_totals_are_the_sums_of_the_rows() -> None:
    runs = [
        Run("soft-1.bag", "soft-1", "soft", "underbrush", None,
            _outcome([CLEARED, CLEARED, CLEARED], True)),
        Run("soft-2.bag", "soft-2", "soft", "underbrush", None,
            _outcome([CLEARED, NOT_REACHED, NOT_REACHED], None)),
        Run("rigid.bag", "rigid", "rigid", "underbrush", None, _outcome([CLEARED], True)),
        Run("rope.bag", "rope", "rope", "underbrush", None,
            _outcome([CLEARED, "reached, not yet passed"], False)),
        Run("bungee.bag", "bungee", "bungee", "underbrush", None,
            _outcome([CLEARED] * 4, True)),
    ]
    rows = table_ii(runs)
    by = {r["obstacle"]: r for r in rows}
    # the total of the paper's types: 3 judged logs (soft-1, rigid, rope), 2 won, 1 not judged
    assert by["total"]["success"] == "2/3" and by["total"]["not_judged"] == 1
    assert by["total"]["cleared"] == "6/9" and by["total"]["not_reached"] == 2
    # bungee is not one of the paper's types: a second total covers every row
    assert by["total, every type"]["success"] == "3/4"
    assert by["total, every type"]["cleared"] == "10/13"
    _check_totals(rows)


def test_a_one_log_report_totals_its_log() -> None:
    """One log of a type the paper has not: the total of every type holds it, not "no log"."""
    rows = table_ii([Run("bungee.bag", "bungee", "bungee", "underbrush", None,
                         _outcome([CLEARED] * 4, True))])
    every = rows[-1]
    assert every["obstacle"] == "total, every type" and every["logs"] == ["bungee.bag"]
    assert every["success"] == "1/1" and every["cleared"] == "4/4"
    _check_totals(rows)
    one = table_ii([Run("rigid.bag", "rigid", "rigid", "underbrush", None,
                        _outcome([CLEARED], True))])
    assert one[-1]["obstacle"] == "total" and one[-1]["logs"] == ["rigid.bag"]
    assert one[-1]["success"] == "1/1"


def test_table_i_rows_count_their_logs() -> None:
    runs = [Run(f"ar{i}.bag", f"ar{i}", "bungee", "always-retract", None,
                _outcome(s, ok)) for i, (s, ok) in enumerate(
                    [([CLEARED] * 4, True), ([CLEARED, NOT_REACHED, NOT_REACHED, NOT_REACHED],
                                             None)])]
    (row,) = table_i(runs)
    assert row["judged"] + row["not_judged"] == len(row["logs"]) == 2
    assert row["success"] == "1/1" and row["cleared"] == "5/8" and row["not_reached"] == 3


@pytest.mark.skipif(not EXAMPLE.is_file(), reason="no example report")
def test_the_example_adds_up_and_judges_every_strategy() -> None:
    record = json.loads(EXAMPLE.read_text(encoding="utf-8"))
    _check_totals(record["tables"]["table2"])
    table1 = record["tables"]["table1"]
    strategies = {r["strategy"]: r for r in table1}
    for name in ("default", "high-step", "knee-forward", "always-retract", "underbrush"):
        assert strategies[name]["judged"] == len(strategies[name]["logs"]) >= 1, name
        assert strategies[name]["not_judged"] == 0, name
    runs = {r["log"]: r for r in record["tables"]["runs"]}
    for row in table1:
        cleared = [_frac(runs[n]["cleared"]) for n in row["logs"] if runs[n]["cleared"]]
        if cleared:
            assert _frac(row["cleared"]) == tuple(sum(c[i] for c in cleared) for i in (0, 1))


def test_a_class_under_the_bar_on_the_pages_logs_is_said_so() -> None:
    """The class section's sentence for a class these logs give right less often than 0.8:
    its counts from the matrix, the measured counts it was admitted on, and the logs of its
    wrong events; nothing for a class at or above the bar."""
    from mboreplay.obstacle_class import MEASURED, Confusion
    from mboreplay.report.classes import below_bar

    m = Confusion.empty()
    for truth, n in (("rigid", 6), ("soft", 3)):
        for _ in range(n):
            m.add(truth, "rigid")
    wrong = {"rigid": {"logs/bungee.bag": 2, "logs/soft.bag": 1}, "rope": {}, "soft": {}}
    (text,) = below_bar(m, wrong)
    right, given = MEASURED["rigid"]
    assert text.startswith("On these logs rigid is right 6 of 9 (0.667), under the 0.80 bar")
    assert f"right {right} of {given}" in text
    assert "2 in logs/bungee.bag, 1 in logs/soft.bag" in text
    for _ in range(6):  # 12 of 15 right: at the bar, not under it
        m.add("rigid", "rigid")
    assert below_bar(m, wrong) == []

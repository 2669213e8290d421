"""`mboreplay report` through the real CLI: bad input, per-log errors, replacing a report."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tests.test_bad_input import one_line_error

LOGS = Path(__file__).resolve().parents[1] / "logs"


@pytest.fixture(scope="module")
def cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """One ingest cache for this module's runs (each decodes the same small log)."""
    return tmp_path_factory.mktemp("report-cache")


def report(args: list[object], cwd: Path, cache: Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "MBOREPLAY_CACHE_DIR": str(cache)}
    return subprocess.run([sys.executable, "-m", "mboreplay", "report", *map(str, args)],
                          capture_output=True, text=True, env=env, cwd=cwd, timeout=300,
                          check=False)


def _leftovers(directory: Path) -> list[str]:
    """Temporary build directories a failed run would have left."""
    return sorted(p.name for p in directory.iterdir() if p.name.startswith("."))


def test_an_output_that_is_not_a_report_is_refused(tmp_path: Path, cache: Path) -> None:
    out = tmp_path / "notes"
    out.mkdir()
    (out / "keep.txt").write_text("mine", encoding="utf-8")
    result = report([LOGS / "sample_trot.bag", "--out", out], tmp_path, cache)
    one_line_error(result, out, "not a previous report")
    assert (out / "keep.txt").read_text(encoding="utf-8") == "mine"
    assert sorted(p.name for p in out.iterdir()) == ["keep.txt"]
    file_out = tmp_path / "file.html"
    file_out.write_text("x", encoding="utf-8")
    one_line_error(report([LOGS / "sample_trot.bag", "--out", file_out], tmp_path, cache),
                   file_out, "a file")
    assert _leftovers(tmp_path) == []


def test_usage_errors_are_one_line(tmp_path: Path, cache: Path) -> None:
    missing = tmp_path / "no" / "such" / "dir"
    one_line_error(report([LOGS / "sample_trot.bag", "--out", missing], tmp_path, cache),
                   missing, "does not exist")
    out = tmp_path / "r"
    one_line_error(report([LOGS / "sample_trot.bag", "--out", out, "--format", "bmp"],
                          tmp_path, cache), Path("bmp"), "png, svg, pdf")
    empty = tmp_path / "empty"
    empty.mkdir()
    one_line_error(report([empty, "--out", out], tmp_path, cache), empty, "no logs")
    assert not out.exists() and _leftovers(tmp_path) == []


def test_no_usable_log_is_an_error_and_writes_nothing(tmp_path: Path, cache: Path) -> None:
    bad = tmp_path / "bad.bag"
    bad.write_bytes(b"#ROSBAG V2.0\n" + b"\x00garbage" * 64)
    out = tmp_path / "r"
    one_line_error(report([bad, "--out", out], tmp_path, cache), bad, "no usable log")
    assert not out.exists() and _leftovers(tmp_path) == []


def test_an_unreadable_log_is_reported_and_the_rest_run(tmp_path: Path, cache: Path) -> None:
    logs = tmp_path / "mine"
    logs.mkdir()
    shutil.copy(LOGS / "sample_trot.bag", logs / "trot.bag")
    (logs / "bad.bag").write_bytes(b"#ROSBAG V2.0\n" + b"\x00garbage" * 64)
    out = tmp_path / "r"
    result = report([logs, "--out", out, "--json", "--format", "svg,pdf"], tmp_path, cache)
    assert result.returncode == 0, result.stderr
    assert "Traceback" not in result.stderr
    errors = [line for line in result.stderr.splitlines() if "bad.bag" in line]
    assert len(errors) == 1 and "not used" in errors[0]
    record = json.loads(result.stdout)
    assert record == json.loads((out / "report.json").read_text(encoding="utf-8"))
    assert [e["log"] for e in record["errors"]] == ["mine/bad.bag"]
    assert [entry["name"] for entry in record["logs"]] == ["mine/trot.bag"]
    page = (out / "index.html").read_text(encoding="utf-8")
    assert "Logs that could not be used" in page and "mine/bad.bag" in page
    assert str(tmp_path) not in page and str(tmp_path) not in (out / "report.json").read_text(
        encoding="utf-8")
    # a log without truth: success is not judged; its obstacle type comes from its events
    table1 = {r["strategy"]: r for r in record["tables"]["table1"]}
    assert table1["trot"]["success"] is None and table1["trot"]["paper"] is None
    assert table1["trot"]["power_free_w"] is not None
    for name in ("fig6", "sweep"):  # svg and pdf beside the png where a figure is drawn
        files = record["figures"][name]["files"]
        assert files == [] or {Path(f).suffix for f in files} == {".png", ".svg", ".pdf"}
    assert sorted(record["files"]) == sorted(
        p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file())


def test_a_previous_report_is_replaced(tmp_path: Path, cache: Path) -> None:
    out = tmp_path / "r"
    first = report([LOGS / "sample_trot.bag", "--out", out, "--title", "first"], tmp_path,
                   cache)
    assert first.returncode == 0, first.stderr
    (out / "stale.txt").write_text("from before", encoding="utf-8")
    second = report([LOGS / "sample_trot.bag", "--out", out, "--title", "second"], tmp_path,
                    cache)
    assert second.returncode == 0, second.stderr
    assert not (out / "stale.txt").exists()
    assert "<title>second</title>" in (out / "index.html").read_text(encoding="utf-8")
    assert _leftovers(tmp_path) == []


def test_debug_shows_the_traceback(tmp_path: Path, cache: Path) -> None:
    out = tmp_path / "notes"
    out.mkdir()
    (out / "keep.txt").write_text("mine", encoding="utf-8")
    env = {**os.environ, "MBOREPLAY_CACHE_DIR": str(cache)}
    result = subprocess.run([sys.executable, "-m", "mboreplay", "--debug", "report",
                             str(LOGS / "sample_trot.bag"), "--out", str(out)],
                            capture_output=True, text=True, env=env, check=False)
    assert result.returncode != 0
    assert "Traceback (most recent call last)" in result.stderr


def test_the_report_section_of_the_configuration(tmp_path: Path, cache: Path) -> None:
    """`[report]` is a configuration section like the others: shown, read, checked."""
    env = {**os.environ, "MBOREPLAY_CACHE_DIR": str(cache)}
    shown = subprocess.run([sys.executable, "-m", "mboreplay", "config", "show", "--json"],
                           capture_output=True, text=True, env=env, cwd=tmp_path, check=False)
    assert shown.returncode == 0, shown.stderr
    assert json.loads(shown.stdout)["report"]["obstacle_s"] == 0.5
    out = tmp_path / "r"
    default = report([LOGS / "sample_trot.bag", "--out", out, "--json"], tmp_path, cache)
    assert default.returncode == 0, default.stderr
    (tmp_path / "mboreplay.toml").write_text("[report]\nobstacle_s = 0.25\nramp_s = 2.0\n",
                                             encoding="utf-8")
    result = report([LOGS / "sample_trot.bag", "--out", out, "--json"], tmp_path, cache)
    assert result.returncode == 0, result.stderr
    record = json.loads(result.stdout)
    assert record["options"]["report"]["obstacle_s"] == 0.25
    before = json.loads(default.stdout)["tables"]["runs"][0]["walking_from_s"]
    # walking starts ramp_s after the first planned lift-off: 1 s later than the default's
    assert record["tables"]["runs"][0]["walking_from_s"] == pytest.approx(before + 1.0)
    assert record["configuration"]["source"] == "mboreplay.toml"  # named, not located
    (tmp_path / "mboreplay.toml").write_text("[report]\nstall_window_s = 0\n",
                                             encoding="utf-8")
    one_line_error(report([LOGS / "sample_trot.bag", "--out", out], tmp_path, cache),
                   Path("mboreplay.toml"), "report.stall_window_s")


def test_a_params_file_adds_the_identification_summary(tmp_path: Path, cache: Path) -> None:
    """--params FILE: the replays use it, and the page sums it up. With the bench's true
    parameters, the observer's free-swing residual must be smaller than with the URDF's on
    every joint (the truth differs from the URDF by --truth-seed; the residual is then noise)."""
    from mboreplay.ingest import ingest
    from mboreplay.params import Params

    log = ingest(LOGS / "free.bag")
    params = Params.from_dict(log.meta.truth_params["params"], "truth")
    params.provenance = {"method": "the bench's truth", "consistent": True}
    params.save(tmp_path / "truth.yaml")
    out = tmp_path / "r"
    result = report([LOGS / "free.bag", "--out", out, "--params", tmp_path / "truth.yaml",
                     "--json"], tmp_path, cache)
    assert result.returncode == 0, result.stderr
    rows = json.loads(result.stdout)["tables"]["identification"]
    assert len(rows) == 12
    for row in rows:
        name = row["joint"].split("(")[1].rstrip(")")
        assert row["c_nm"] == pytest.approx(params.joints[name].c)
        assert row["free_swing_rms_params_nm"] < row["free_swing_rms_model_nm"], row
    page = (out / "index.html").read_text(encoding="utf-8")
    assert "Identification — the parameters given" in page and "the bench&#x27;s truth" in page
    assert str(tmp_path) not in page  # the file is named, not located


def test_progress_shows_on_a_terminal_only(tmp_path: Path, cache: Path) -> None:
    from tests.terminal import stderr_on_terminal

    piped = report([LOGS / "sample_trot.bag", "--out", tmp_path / "a"], tmp_path, cache)
    assert piped.returncode == 0, piped.stderr
    assert "reporting" not in piped.stderr and len(piped.stderr.splitlines()) == 1
    code, seen = stderr_on_terminal(
        [sys.executable, "-m", "mboreplay", "report", str(LOGS / "sample_trot.bag"), "--out",
         str(tmp_path / "b")], {**os.environ, "MBOREPLAY_CACHE_DIR": str(cache)}, tmp_path)
    assert code == 0
    assert b"reporting" in seen

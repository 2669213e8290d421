"""`mboreplay regress` through the real CLI, on the sample log and short bench logs (issue 13).

One ingest cache for the module (the logs are decoded once); each test writes its own
baselines and configuration files in its own directory.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from mboreplay import __version__

ROOT = Path(__file__).resolve().parents[1]
LOGS = ROOT / "logs"
#: The sample log and three short bench logs (default controller, and underbrush on a wire).
CORPUS = [LOGS / "sample_trot.bag", LOGS / "free.bag", LOGS / "wire.bag",
          LOGS / "bungee_default.bag"]


@pytest.fixture(scope="module")
def cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("regress-cache")


def regress(*args: Any, cwd: Path, cache: Path, env: dict[str, str] | None = None,
            ) -> subprocess.CompletedProcess[str]:
    """`python -m mboreplay regress ARGS` in `cwd`, with the module's cache."""
    return subprocess.run(
        [sys.executable, "-m", "mboreplay", "regress", *map(str, args)], cwd=cwd,
        env={**os.environ, "MBOREPLAY_CACHE_DIR": str(cache), **(env or {})},
        capture_output=True, text=True, timeout=300, check=False)


def report(done: subprocess.CompletedProcess[str]) -> dict[str, Any]:
    assert "Traceback" not in done.stderr, done.stderr
    return json.loads(done.stdout)


@pytest.fixture(scope="module")
def baseline(tmp_path_factory: pytest.TempPathFactory, cache: Path) -> Path:
    """The corpus's baseline with the default configuration (written by --update)."""
    where = tmp_path_factory.mktemp("baseline")
    path = where / "baseline.json"
    done = regress(*CORPUS, "--baseline", path, "--update", "--json", cwd=where, cache=cache)
    assert done.returncode == 0, done.stderr
    rec = report(done)
    assert rec["updated"] and rec["status"] == "updated" and not rec["errors"]
    return path


def test_an_unchanged_configuration_exits_0(baseline: Path, cache: Path, tmp_path: Path) -> None:
    done = regress(*CORPUS, "--baseline", baseline, "--json", cwd=tmp_path, cache=cache)
    assert done.returncode == 0, done.stderr
    rec = report(done)
    assert rec["status"] == "unchanged" and rec["changes"] == [] and rec["errors"] == []
    assert rec["logs"] == [p.as_posix() for p in CORPUS]
    assert "no change beyond the tolerances" in done.stderr


def test_the_baseline_is_stable_reviewable_json(baseline: Path) -> None:
    text = baseline.read_text()
    data = json.loads(text)
    assert data["format"] == "mboreplay-regress-baseline" and data["schema"] == 1
    assert data["version"] == __version__ and data["tool"] == "mboreplay"
    assert data["config"]["reaction"]["t_down"] == 0.135 and "regress" in data["config"]

    def sorted_everywhere(value: Any) -> bool:
        if isinstance(value, dict):
            return list(value) == sorted(value) and all(map(sorted_everywhere, value.values()))
        if isinstance(value, list):
            return all(map(sorted_everywhere, value))
        return True

    # json.loads keeps the file's order: every level's keys are written sorted
    assert sorted_everywhere(data)
    wire = data["logs"][(LOGS / "wire.bag").as_posix()]
    assert set(wire["legs"]) == {"FL", "BL", "FR", "BR"}
    leg = wire["legs"]["FL"]
    assert {"events", "decisions", "check", "tau_ext"} <= set(leg)
    assert set(leg["tau_ext"]["swing"]["knee"]) == {"stance", "swing"}
    assert set(leg["tau_ext"]["swing"]["knee"]["swing"]) == {"p5", "p50", "p95"}
    # one event, one retraction interval, one quantile set per line (a change is a line)
    bungee = data["logs"][(LOGS / "bungee_default.bag").as_posix()]["legs"]["FL"]
    first = bungee["events"]["swing"]["triggers"][0]
    assert json.dumps(first, sort_keys=True) in text
    assert json.dumps(bungee["decisions"]["retractions"][0]) in text


CHANGES = {
    # what each changes, at least: the trigger threshold (tau_contact_start: the events'
    # threshold too, unless [events] sets one), the observer's gain and reset window, and one
    # of the reaction's timings
    "threshold": ("reaction", "tau_contact_start", 3.0, {"events", "decisions"}),
    "gain": ("replay", "gain", 30.0, {"events", "decisions", "tau_ext"}),
    "reset window": ("replay", "window_ms", 50.0, {"events", "decisions", "tau_ext"}),
    "reaction t_down": ("reaction", "t_down", 0.2, {"decisions", "check"}),
}


@pytest.mark.parametrize("what", list(CHANGES))
def test_a_changed_parameter_exits_1_listing_events_and_decisions_then_update_exits_0(
        what: str, baseline: Path, cache: Path, tmp_path: Path) -> None:
    section, key, value, sections = CHANGES[what]
    config = tmp_path / "changed.toml"
    config.write_text(f"[{section}]\n{key} = {value}\n")
    mine = tmp_path / "baseline.json"
    shutil.copy(baseline, mine)
    done = regress(*CORPUS, "--baseline", mine, "--config", config, "--json", cwd=tmp_path,
                   cache=cache)
    assert done.returncode == 1, done.stderr
    rec = report(done)
    assert rec["status"] == "changed" and sections <= set(rec["counts"]), rec["counts"]
    assert [c["key"] for c in rec["config_changes"]] == [f"{section}.{key}"]
    # the table on stderr lists each change: log, leg, metric, baseline, now, Δ
    for c in rec["changes"]:
        assert c["metric"] in done.stderr and c["log"] in done.stderr
        assert c["baseline"] != c["now"]
    if "events" in sections:
        assert any(c["metric"].startswith("events.") for c in rec["changes"])
    assert any(c["metric"].startswith("decisions.retraction") for c in rec["changes"])
    # --update rewrites the baseline (atomically; the tool version and the config recorded)
    done = regress(*CORPUS, "--baseline", mine, "--config", config, "--update", cwd=tmp_path,
                   cache=cache)
    assert done.returncode == 0, done.stderr
    assert f"baseline {mine} written" in done.stderr
    written = json.loads(mine.read_text())
    assert written["config"][section][key] == value and written["version"] == __version__
    assert not list(tmp_path.glob(".baseline.json.*"))  # no temporary file left behind
    if what == "gain":  # and the next run is unchanged (once: each run costs a second)
        done = regress(*CORPUS, "--baseline", mine, "--config", config, cwd=tmp_path,
                       cache=cache)
        assert done.returncode == 0, done.stderr


def test_the_events_threshold_alone_changes_the_events_only(baseline: Path, cache: Path,
                                                             tmp_path: Path) -> None:
    (tmp_path / "mboreplay.toml").write_text("[events]\nthreshold_nm = 3.0\n")
    done = regress(*CORPUS, "--baseline", baseline, "--json", cwd=tmp_path, cache=cache)
    assert done.returncode == 1, done.stderr
    assert set(report(done)["counts"]) == {"events"}


def test_two_workers_give_the_same_report_as_one(baseline: Path, cache: Path,
                                                 tmp_path: Path) -> None:
    (tmp_path / "mboreplay.toml").write_text("[replay]\ngain = 30.0\n")
    one = regress(*CORPUS, "--baseline", baseline, "--json", cwd=tmp_path, cache=cache)
    two = regress(*CORPUS, "--baseline", baseline, "--json", "--workers", "2", cwd=tmp_path,
                  cache=cache)
    assert one.returncode == two.returncode == 1, (one.stderr, two.stderr)
    assert report(one) == report(two)


def test_dask_scheduler_gives_the_same_report_as_workers_1(
        baseline: Path, cache: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    distributed = pytest.importorskip("distributed")
    (tmp_path / "mboreplay.toml").write_text("[reaction]\nt_down = 0.2\n")
    # the workers inherit this process's environment: the module's cache, this worktree
    monkeypatch.setenv("MBOREPLAY_CACHE_DIR", str(cache))
    with distributed.LocalCluster(processes=True, n_workers=2, threads_per_worker=1,
                                  host="127.0.0.1", dashboard_address=None) as cluster:
        on_dask = regress(*CORPUS, "--baseline", baseline, "--json", "--scheduler",
                          cluster.scheduler_address, cwd=tmp_path, cache=cache)
    here = regress(*CORPUS, "--baseline", baseline, "--json", "--workers", "1", cwd=tmp_path,
                   cache=cache)
    assert on_dask.returncode == here.returncode == 1, on_dask.stderr
    assert report(on_dask) == report(here)
    assert report(here)["changes"]


def test_a_missing_dask_is_one_clear_error(baseline: Path, cache: Path, tmp_path: Path) -> None:
    # a `distributed` package that fails to import stands for one that is not installed
    fake = tmp_path / "fake"
    fake.mkdir()
    (fake / "distributed.py").write_text("raise ImportError('no distributed here')\n")
    done = regress(CORPUS[0], "--baseline", baseline, "--scheduler", "tcp://127.0.0.1:8786",
                   cwd=tmp_path, cache=cache,
                   env={"PYTHONPATH": os.pathsep.join([str(fake), str(ROOT)])})
    assert done.returncode == 2 and len(done.stderr.splitlines()) == 1, done.stderr
    assert "Dask is not installed" in done.stderr and "mboreplay[dask]" in done.stderr


@pytest.mark.parametrize("workers", ["1", "2"])
def test_a_corrupt_log_fails_alone(workers: str, baseline: Path, cache: Path,
                                   tmp_path: Path) -> None:
    broken = tmp_path / "corpus" / "broken.bag"
    broken.parent.mkdir()
    data = (LOGS / "free.bag").read_bytes()
    broken.write_bytes(data[: len(data) // 2])  # cut in the middle of a record
    done = regress(broken, *CORPUS, "--baseline", baseline, "--json", "--workers", workers,
                   cwd=tmp_path, cache=cache)
    assert done.returncode == 2, done.stderr
    rec = report(done)
    assert [e["log"] for e in rec["errors"]] == [broken.as_posix()]
    assert "cut off or corrupt" in rec["errors"][0]["error"]
    # the others ran and are unchanged
    assert rec["changes"] == [] and rec["logs"] == [p.as_posix() for p in [broken, *CORPUS]]
    assert "logs that failed" in done.stderr and str(broken) in done.stderr
    # --update does not write a baseline from a run where a log failed
    fresh = tmp_path / "fresh.json"
    done = regress(broken, CORPUS[0], "--baseline", fresh, "--update", cwd=tmp_path, cache=cache)
    assert done.returncode == 2 and not fresh.exists(), done.stderr
    assert "not updated" in done.stderr


def _rewrite(src: Path, dst: Path, **top: Any) -> Path:
    data = json.loads(src.read_text())
    data.update(top)
    dst.write_text(json.dumps(data))
    return dst


def test_a_baseline_of_an_older_version_is_read_or_refused(baseline: Path, cache: Path,
                                                           tmp_path: Path) -> None:
    older = _rewrite(baseline, tmp_path / "older.json", version="0.0.9")
    done = regress(*CORPUS, "--baseline", older, "--json", cwd=tmp_path, cache=cache)
    assert done.returncode == 0, done.stderr
    assert report(done)["baseline_version"] == "0.0.9"
    assert "written by mboreplay 0.0.9" in done.stderr and "read as it is" in done.stderr
    old_schema = _rewrite(baseline, tmp_path / "schema0.json", version="0.0.1", schema=0)
    done = regress(*CORPUS, "--baseline", old_schema, cwd=tmp_path, cache=cache)
    assert done.returncode == 2 and "Traceback" not in done.stderr
    lines = done.stderr.splitlines()
    assert len(lines) == 1, done.stderr
    for text in (str(old_schema), "schema 0", "mboreplay 0.0.1", f"mboreplay {__version__} "
                 "reads schema 1", "--update"):
        assert text in lines[0], (text, lines[0])
    # --update replaces it with a baseline this version reads
    done = regress(*CORPUS, "--baseline", old_schema, "--update", cwd=tmp_path, cache=cache)
    assert done.returncode == 0, done.stderr
    assert json.loads(old_schema.read_text())["schema"] == 1 and "replaced" in done.stderr


def test_compare_two_saved_baselines(baseline: Path, cache: Path, tmp_path: Path) -> None:
    (tmp_path / "mboreplay.toml").write_text("[reaction]\nt_down = 0.2\n")
    other = tmp_path / "other.json"
    done = regress(*CORPUS, "--baseline", other, "--update", "--json", cwd=tmp_path,
                   cache=cache)
    assert done.returncode == 0, done.stderr
    run_changes = report(done)["changes"]  # no previous baseline: nothing compared
    assert run_changes == []
    done = regress("--compare", baseline, other, "--json", cwd=tmp_path, cache=cache)
    assert done.returncode == 1, done.stderr
    rec = report(done)
    assert rec["baseline"] == str(baseline) and rec["now"] == str(other)
    assert {"decisions", "check"} <= set(rec["counts"])
    assert rec["config_changes"] == [{"key": "reaction.t_down", "baseline": 0.135, "now": 0.2,
                                      "baseline_effective": 0.135, "now_effective": 0.2}]
    # the same changes as running the new configuration against the old baseline
    direct = regress(*CORPUS, "--baseline", baseline, "--json", cwd=tmp_path, cache=cache)
    assert report(direct)["changes"] == rec["changes"]
    assert "decisions.retraction" in done.stderr
    same = regress("--compare", baseline, baseline, cwd=tmp_path, cache=cache)
    assert same.returncode == 0 and "no change" in same.stderr


def test_bad_usage_is_one_line_and_exit_2(baseline: Path, cache: Path, tmp_path: Path) -> None:
    missing = tmp_path / "none.json"
    for args, found in (((*CORPUS,), "--baseline"),
                        ((CORPUS[0], "--baseline", missing), str(missing)),
                        ((CORPUS[0], "--baseline", baseline, "--workers", "0"), "--workers"),
                        (("--compare", baseline, missing), str(missing)),
                        ((CORPUS[0], "--compare", baseline, baseline), "--compare"),
                        ((tmp_path / "nothing.bag", "--baseline", baseline), "nothing.bag")):
        done = regress(*args, cwd=tmp_path, cache=cache)
        assert done.returncode == 2, (args, done.stderr)
        assert len(done.stderr.splitlines()) == 1 and found in done.stderr, done.stderr
        assert done.stderr.startswith("mboreplay: error:"), done.stderr


def test_keys_are_relative_to_the_baseline_so_any_working_directory_matches(
        cache: Path, tmp_path: Path) -> None:
    """A repository with its baseline at the top and its logs in logs/: the keys are
    "logs/…", whether the job runs from the top (logs/) or from a subfolder (../logs/)."""
    repo = tmp_path / "repo"
    (repo / "logs").mkdir(parents=True)
    (repo / "sub").mkdir()
    shutil.copy(LOGS / "free.bag", repo / "logs" / "free.bag")
    done = regress("logs", "--baseline", "regress.json", "--update", cwd=repo, cache=cache)
    assert done.returncode == 0, done.stderr
    assert list(json.loads((repo / "regress.json").read_text())["logs"]) == ["logs/free.bag"]
    done = regress("../logs/free.bag", "--baseline", "../regress.json", "--json",
                   cwd=repo / "sub", cache=cache)
    assert done.returncode == 0, done.stderr
    assert report(done)["logs"] == ["logs/free.bag"]

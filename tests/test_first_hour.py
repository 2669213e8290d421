"""A new user's first hour (issue 14): each trip, through the real CLI."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from tests.test_bad_input import one_line_error, run_cli

PANDA = [f"panda_joint{i}" for i in range(1, 8)]


def _arm_csv(path: Path, quantities: tuple[str, ...]) -> Path:
    """A 2 s, 100 Hz CSV for the Panda model with only `quantities` per joint."""
    t = np.arange(200) * 0.01
    names = ["time"] + [f"{j}.{q}" for q in quantities for j in PANDA]
    rows = np.column_stack([t] + [np.sin(t + k) for k in range(len(names) - 1)])
    np.savetxt(path, rows, delimiter=",", header=",".join(names), comments="")
    return path


def test_missing_effort_is_an_error_for_replay_and_identify(tmp_path: Path) -> None:
    log = _arm_csv(tmp_path / "noeff.csv", ("position", "velocity"))
    for command in ("replay", "identify"):
        result = run_cli([command, log, "--model", "panda"], tmp_path)
        assert result.returncode == 2, result.stderr
        line = one_line_error(result, log, "panda_joint1.effort", "profile csv", command)
        assert "efforts" in line


def test_missing_velocity_is_differentiated_with_a_warning(tmp_path: Path) -> None:
    log = _arm_csv(tmp_path / "novel.csv", ("position", "effort"))
    result = run_cli(["info", log, "--json"], tmp_path)
    assert result.returncode == 0, result.stderr
    assert "differentiated from position" in result.stdout
    assert "moving average" in result.stdout


def test_simulate_mcap_writes_one_standalone_file(tmp_path: Path) -> None:
    out = tmp_path / "x.mcap"
    result = run_cli(["simulate", "free", "--duration", "0.3", "--format", "mcap", "--out", out],
                     tmp_path)
    assert result.returncode == 0, result.stderr
    assert out.is_file()
    info = run_cli(["info", out, "--json"], tmp_path)
    assert info.returncode == 0, info.stderr
    assert '"format": "mcap-ros2"' in info.stdout
    # a rosbag2 directory only when asked for, and never named *.mcap
    refused = run_cli(["simulate", "free", "--duration", "0.3", "--format", "rosbag2",
                       "--out", tmp_path / "y.mcap"], tmp_path)
    assert refused.returncode == 2
    assert not (tmp_path / "y.mcap").exists()
    one_line_error(refused, tmp_path / "y.mcap", "directory")
    bag2 = tmp_path / "run_rosbag2"
    made = run_cli(["simulate", "free", "--duration", "0.3", "--format", "rosbag2",
                    "--out", bag2], tmp_path)
    assert made.returncode == 0, made.stderr
    assert (bag2 / "metadata.yaml").is_file()


LOGS = Path(__file__).resolve().parents[1] / "logs"


def test_replay_table_names_joints_explains_swing_and_has_no_none(tmp_path: Path) -> None:
    result = run_cli(["replay", LOGS / "bungee.bag", "--params", "truth"], tmp_path)
    assert result.returncode == 0, result.stderr
    err = result.stderr
    assert "None" not in err
    for label in ("FL abad (8)", "FL hip (0)", "FL knee (1)", "BR knee (7)"):
        assert label in err
    # a one-line legend per metric
    for metric in ("vs logged RMS / max:", "vs truth swing / stance RMS:", "early-swing bias:"):
        assert sum(line.startswith(metric) for line in err.splitlines()) == 1, metric
    # the split that explains swing's larger swing RMS: the carry-over retraction's K_O·p
    why = next(line for line in err.splitlines() if line.startswith("why swing's swing RMS"))
    assert "carry-over retraction" in why and "K_O·p" in why
    assert "swings that start retracting" in err
    # piped: nothing cut at 80 columns
    assert "…" not in err.split("why")[0]


def test_replay_with_nothing_to_compare_shows_what_was_estimated(
    tmp_path: Path, thirdparty: Path
) -> None:
    result = run_cli(["replay", thirdparty / "franka_panda", "--profile", "franka-text",
                      "--model", "panda"], tmp_path)
    assert result.returncode == 0, result.stderr
    err = result.stderr
    assert "None" not in err
    assert "peak |τ̂|" in err and "peak at (s)" in err
    rows = [line for line in err.splitlines() if line.startswith("│ panda_joint")]
    assert len(rows) == 7
    for row in rows:
        cells = [c.strip() for c in row.strip("│").split("│")]
        assert all(c != "-" for c in cells), row
        assert float(cells[2]) >= float(cells[1]) > 0  # peak ≥ RMS


def test_real_layouts_are_detected_or_the_error_names_what_works(
    tmp_path: Path, thirdparty: Path
) -> None:
    for path, profile in ((thirdparty / "franka_panda", "franka-text"),
                          (thirdparty / "kinova_gen3" / "RunTrajectory1.csv", "kinova-gen3")):
        result = run_cli(["info", path, "--json"], tmp_path)
        assert result.returncode == 0, result.stderr
        assert f'"profile": "{profile}"' in result.stdout
    headerless = thirdparty / "ext_observer" / "input.csv"
    result = run_cli(["info", headerless], tmp_path)
    one_line_error(result, headerless, "header = false", "README")
    folder = tmp_path / "texts"
    folder.mkdir()
    (folder / "q.txt").write_text("1\n2\n")
    result = run_cli(["info", folder], tmp_path)
    one_line_error(result, folder, "franka-text", 'layout = "files"')


def test_headerless_csv_reads_with_column_indices(tmp_path: Path) -> None:
    """The README's `header = false` profile, as documented."""
    log = tmp_path / "x.csv"
    np.savetxt(log, np.column_stack([np.arange(50) * 0.01] + [np.ones(50)] * 3), delimiter=",")
    profile = tmp_path / "p.toml"
    profile.write_text('[profile]\nbase = "csv"\n[csv]\nheader = false\ndelimiter = ","\n'
                       "time = 0\n[csv.joints.joint_1]\nposition = 1\nvelocity = 2\neffort = 3\n")
    result = run_cli(["info", log, "--profile", profile, "--json"], tmp_path)
    assert result.returncode == 0, result.stderr
    assert '"joint_1"' in result.stdout


def test_only_the_message_before_a_header_only_csv_or_broken_urdf(tmp_path: Path) -> None:
    header_only = tmp_path / "h.csv"
    header_only.write_text("time,a.position,a.velocity,a.effort\n")
    one_line_error(run_cli(["info", header_only], tmp_path), header_only, "no rows")
    urdf = tmp_path / "bad.urdf"
    urdf.write_text('<robot name="x"><link name="a"></robot>')
    result = run_cli(["replay", LOGS / "free.bag", "--model", urdf], tmp_path)
    one_line_error(result, urdf, "XML_ERROR_MISMATCHED_ELEMENT")


def test_truth_params_leave_no_temp_file_and_parallel_runs_agree(tmp_path: Path) -> None:
    import os
    import subprocess
    import sys

    tmp = tmp_path / "tmp"
    tmp.mkdir()
    env = {**os.environ, "TMPDIR": str(tmp), "MBOREPLAY_CACHE_DIR": str(tmp_path / "cache")}
    args = [sys.executable, "-m", "mboreplay", "replay", str(LOGS / "free.bag"),
            "--params", "truth", "--reset", "none", "--json"]
    runs = [subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env,
                             cwd=tmp_path, text=True) for _ in range(2)]
    outs = [r.communicate(timeout=300) for r in runs]
    assert [r.returncode for r in runs] == [0, 0], outs
    assert outs[0][0] == outs[1][0]
    assert list(tmp.iterdir()) == []


def test_outputs_follow_the_umask_and_a_missing_out_directory_is_refused(
    tmp_path: Path, thirdparty: Path
) -> None:
    import os
    import stat

    # the CLI's subprocess inherits this process's umask; 022 is the usual one
    old = os.umask(0o022)
    try:
        for suffix in (".csv", ".parquet", ".npz"):
            out = tmp_path / f"tau{suffix}"
            result = run_cli(["replay", LOGS / "free.bag", "--reset", "none", "--out", out],
                             tmp_path)
            assert result.returncode == 0, result.stderr
            assert stat.S_IMODE(out.stat().st_mode) == 0o644, suffix
        yaml, urdf = tmp_path / "p.yaml", tmp_path / "p.urdf"
        result = run_cli(["identify", thirdparty / "franka_panda", "--profile", "franka-text",
                          "--model", "panda", "--out", yaml,
                          "--urdf-out", urdf], tmp_path)
        assert result.returncode == 0, result.stderr
        assert "excitation is not enough" not in result.stderr  # a well-excited run
        for out in (yaml, urdf):
            assert stat.S_IMODE(out.stat().st_mode) == 0o644, out
    finally:
        os.umask(old)
    missing = tmp_path / "nowhere" / "tau.csv"
    for args in (["replay", LOGS / "free.bag", "--out", missing],
                 ["simulate", "free", "--duration", "0.3", "--out", missing.with_suffix(".bag")],
                 ["identify", LOGS / "excitation.bag", "--out", missing.with_suffix(".yaml")]):
        result = run_cli(args, tmp_path)
        one_line_error(result, tmp_path / "nowhere", "does not exist")
    assert not (tmp_path / "nowhere").exists()


def test_config_show_prints_toml_on_stdout_with_each_origin(tmp_path: Path) -> None:
    import json
    import tomllib

    (tmp_path / "mboreplay.toml").write_text('[replay]\nwindow_ms = 20.0\n')
    result = run_cli(["config", "show", "--profile", "csv"], tmp_path)
    assert result.returncode == 0, result.stderr
    assert result.stderr == ""
    shown = tomllib.loads(result.stdout)
    assert shown["replay"]["window_ms"] == 20.0 and shown["ingest"]["profile"] == "csv"
    lines = result.stdout.splitlines()
    assert "window_ms = 20.0  # file " in next(x for x in lines if x.startswith("window_ms"))
    assert next(x for x in lines if x.startswith("profile")).endswith("# flag --profile")
    assert next(x for x in lines if x.startswith("preset")).endswith("# default")
    as_json = json.loads(run_cli(["config", "show", "--json", "--profile", "csv"],
                                 tmp_path).stdout)
    assert as_json["ingest"]["profile"] == "csv" and as_json["replay"]["window_ms"] == 20.0


def test_help_shows_metavars_and_piped_tables_are_not_cut(tmp_path: Path) -> None:
    import re

    for command in ([], ["info"], ["identify"], ["replay"], ["simulate"], ["config", "show"]):
        result = run_cli([*command, "--help"], tmp_path)
        assert result.returncode == 0, result.stderr
        # no Python type names (<str>, <list[Path]>) and no {logs}
        assert not re.search(r"<[a-zA-Z\[\]]+>|\{", result.stdout), (command, result.stdout)
    assert "Usage: python -m mboreplay info [OPTIONS] LOG..." in run_cli(
        ["info", "--help"], tmp_path).stdout
    assert "--profile NAME|FILE.toml" in run_cli(["replay", "--help"], tmp_path).stdout
    piped = run_cli(["info", LOGS / "free.bag"], tmp_path)
    assert piped.returncode == 0, piped.stderr
    out = piped.stdout + piped.stderr
    assert "/robot_1/control/joint_command " in out and "…" not in out


def test_simulate_shows_progress_on_a_terminal_only(tmp_path: Path) -> None:
    import os
    import sys

    from tests.terminal import stderr_on_terminal

    args = [sys.executable, "-m", "mboreplay", "simulate", "free", "--duration", "0.6", "--out"]
    piped = run_cli([*args[3:], tmp_path / "a.bag"], tmp_path)
    assert piped.returncode == 0, piped.stderr
    assert "simulating" not in piped.stderr and len(piped.stderr.splitlines()) == 1
    env = {**os.environ, "MBOREPLAY_CACHE_DIR": str(tmp_path / "cache")}
    code, seen = stderr_on_terminal([*args, str(tmp_path / "b.bag")], env, tmp_path)
    assert code == 0
    assert b"simulating free" in seen


def test_unexplained_results_are_explained(tmp_path: Path, thirdparty: Path) -> None:
    import json

    result = run_cli(["simulate", "bungee", "--duration", "0.4", "--out", tmp_path / "b.bag",
                      "--json"], tmp_path)
    assert result.returncode == 0, result.stderr
    summary = json.loads(result.stdout)
    assert summary["success"] is False
    assert summary["why"].startswith("not a failure to clear")
    assert set(summary["obstacle_status"]) == {"not reached"}
    line = run_cli(["simulate", "bungee", "--duration", "0.4", "--out", tmp_path / "c.bag"],
                   tmp_path).stderr
    assert "not a failure to clear" in line and "None" not in line
    kinova = thirdparty / "kinova_gen3"
    result = run_cli(["identify", kinova / "RunTrajectory1.csv", "--model",
                      kinova / "kinovaGen3.urdf"], tmp_path)
    assert result.returncode == 0, result.stderr
    warning = next(x for x in result.stderr.splitlines() if "excitation is not enough" in x)
    assert "training samples for" in warning and "condition number" in warning

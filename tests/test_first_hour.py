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

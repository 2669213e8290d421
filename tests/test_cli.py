"""The CLI's shared behaviour: configuration layering, JSON on stdout, exit codes."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from mboreplay.synthetic import write_synthetic_log


def _cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "mboreplay", *args],
        capture_output=True,
        text=True,
        check=False,
        cwd=cwd,
    )


def test_config_defaults_file_and_flag_layers(tmp_path: Path) -> None:
    defaults = json.loads(_cli("config", "show", "--json", cwd=tmp_path).stdout)
    assert defaults["source"] is None and defaults["model"]["name"] is None
    (tmp_path / "mboreplay.toml").write_text('[model]\nname = "spirit"\n[ingest]\ncache = false\n')
    cfg = json.loads(_cli("config", "show", "--json", cwd=tmp_path).stdout)
    assert cfg["model"]["name"] == "spirit" and cfg["ingest"]["cache"] is False
    log = tmp_path / "a.bag"
    write_synthetic_log(log, "bag", duration_s=0.1)
    # The file's model gives legs; a flag overrides that one key.
    rec = json.loads(_cli("info", "--json", str(log), cwd=tmp_path).stdout)
    assert rec["legs"]["FL"] == ["8", "0", "1"]
    proc = _cli("info", "--json", str(log), "--model", "go1", cwd=tmp_path)
    assert proc.returncode == 2 and "go1" in proc.stderr  # Spirit's joint names are not Go1's


def test_bad_config_is_one_line_exit_2(tmp_path: Path) -> None:
    bad = tmp_path / "x.toml"
    bad.write_text("[ingest]\nprofle = 'csv'\n")
    proc = _cli("--config", str(bad), "config", "show")
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "ingest.profle" in proc.stderr
    missing = _cli("--config", str(tmp_path / "none.toml"), "config", "show")
    assert missing.returncode == 2 and "not found" in missing.stderr


def test_usage_errors_exit_2_and_version() -> None:
    assert _cli("info", "--no-such-flag", "x").returncode == 2
    assert _cli("--version").stdout.startswith("mboreplay ")

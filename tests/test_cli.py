"""The CLI's shared behaviour: configuration layering, JSON on stdout, exit codes."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from mboreplay.sim.synthetic import write_synthetic_log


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


ROOT = Path(__file__).resolve().parents[1]
EXCITATION = str(ROOT / "logs" / "excitation.bag")


def _configured(cwd: Path, text: str) -> dict:
    """Write `text` as cwd/mboreplay.toml; the effective configuration `config show` prints."""
    (cwd / "mboreplay.toml").write_text(text)
    return json.loads(_cli("config", "show", "--json", cwd=cwd).stdout)


def test_replay_section_takes_effect_and_flags_override(tmp_path: Path) -> None:
    log = tmp_path / "a.bag"
    write_synthetic_log(log, "bag", duration_s=1.0)
    for name in ("from_config.yaml", "from_flag.yaml"):
        (tmp_path / name).write_text("joints: {}\n")
    (tmp_path / "mboreplay.toml").write_text(
        '[replay]\npreset = "quad-sdk"\nreset = ["none", "swing"]\ngain = 30\nwindow_ms = 40\n'
        'phases = "plan"\nparams = "from_config.yaml"\n'
    )
    shown = json.loads(_cli("config", "show", "--json", cwd=tmp_path).stdout)["replay"]
    assert shown["preset"] == "quad-sdk" and shown["reset"] == ["none", "swing"]
    rec = json.loads(_cli("replay", str(log), "--json", cwd=tmp_path).stdout)
    assert rec["preset"] == "quad-sdk" and rec["policies"] == ["none", "swing"]
    assert set(rec["observer"]["gain"].values()) == {30.0}
    assert rec["observer"]["window_ms"] == 40.0 and rec["phase_source"] == "plan"
    assert rec["params"].endswith("from_config.yaml")
    proc = _cli("replay", str(log), "--json", "--preset", "exact", "--reset", "match",
                "--gain", "20", "--window-ms", "10", "--params", "from_flag.yaml", cwd=tmp_path)
    rec = json.loads(proc.stdout)
    assert rec["preset"] == "exact" and rec["policies"] == ["match"]
    assert set(rec["observer"]["gain"].values()) == {20.0}
    assert rec["observer"]["window_ms"] == 10.0 and rec["params"].endswith("from_flag.yaml")
    # --phases overrides the file's "plan": this log has no measured contact
    proc = _cli("replay", str(log), "--json", "--phases", "measured", cwd=tmp_path)
    assert proc.returncode == 2 and "phases from 'measured'" in proc.stderr


def test_identify_section_takes_effect_and_flags_override(tmp_path: Path) -> None:
    log = EXCITATION
    shown = _configured(tmp_path, '[identify]\nmethod = "euclidean"\ngamma = 0.5\nholdout = 0.3\n'
                        'friction = "none"\narmature = false\n')["identify"]
    assert shown == {"method": "euclidean", "gamma": 0.5, "holdout": 0.3, "friction": "none",
                     "armature": False, "tie": False, "solver": "CLARABEL", "ellipsoids": False,
                     "allow_inaccurate": False, "v_min": 0.05, "filter": "butter",
                     "cutoff_hz": 10.0, "window_s": 0.1, "decimate_hz": 50.0}
    rec = json.loads(_cli("identify", log, "--json", cwd=tmp_path).stdout)
    assert rec["method"] == "euclidean" and rec["gamma"] == 0.5 and rec["gamma_rule"] == "given"
    assert rec["samples"]["test"] > 0  # the holdout
    assert not any(rec["friction"].values())  # no friction identified
    fixed = rec["armature"]  # the model's armature, not identified
    proc = _cli("identify", log, "--json", "--method", "geometric", "--gamma", "0.25",
                "--holdout", "0", "--friction", "coulomb-viscous", "--armature", cwd=tmp_path)
    rec = json.loads(proc.stdout)
    assert rec["method"] == "geometric" and rec["gamma"] == 0.25
    assert rec["samples"]["test"] == 0
    assert all(f["c"] > 0 for f in rec["friction"].values())
    assert rec["armature"] != fixed


def test_identify_solver_tie_ellipsoid_and_filter_keys_and_their_flags(tmp_path: Path) -> None:
    import yaml

    shown = _configured(tmp_path, '[identify]\nmethod = "ols"\ntie = true\nellipsoids = true\n'
                        'solver = "scs"\nv_min = 0.1\nfilter = "savgol"\nwindow_s = 0.2\n'
                        "decimate_hz = 40.0\n")["identify"]
    assert shown["solver"] == "SCS" and shown["tie"] is True and shown["filter"] == "savgol"

    def run(*flags: str) -> tuple[dict, dict]:
        proc = _cli("identify", EXCITATION, "--json", "--out", "p.yaml", *flags, cwd=tmp_path)
        assert proc.returncode == 0, proc.stderr
        options = yaml.safe_load((tmp_path / "p.yaml").read_text())["provenance"]["options"]
        return json.loads(proc.stdout), options

    rec, options = run()
    assert rec["filter"]["kind"] == "savgol" and rec["filter"]["window_s"] == 0.2
    assert rec["filter"]["decimate_hz"] == 40.0
    assert options["tie"] is True and options["ellipsoids"] is True
    assert options["solver"] == "SCS" and options["v_min"] == 0.1
    assert len({f["c"] for f in rec["friction"].values()}) == 3  # tied: one per joint kind
    assert any("bounding ellipsoid" in w for w in rec["warnings"])
    rec, options = run("--no-tie", "--no-ellipsoids", "--solver", "clarabel", "--v-min", "0.05",
                       "--filter", "butter", "--cutoff", "12", "--decimate", "50")
    assert rec["filter"]["kind"] == "butter" and rec["filter"]["cutoff_hz"] == 12.0
    assert rec["filter"]["decimate_hz"] == 50.0
    assert options["tie"] is False and options["ellipsoids"] is False
    assert options["solver"] == "CLARABEL" and options["v_min"] == 0.05
    assert len({f["c"] for f in rec["friction"].values()}) == 12  # one per joint
    assert not any("bounding ellipsoid" in w for w in rec["warnings"])


def test_bad_replay_or_identify_value_is_one_line_exit_2(tmp_path: Path) -> None:
    log = tmp_path / "a.bag"
    write_synthetic_log(log, "bag", duration_s=0.1)
    cases = {
        '[replay]\ngain = "fast"\n': ("replay", "replay.gain", "'fast'"),
        '[replay]\nreset = ["swing", "all"]\n': ("replay", "replay.reset", "['swing', 'all']"),
        "[identify]\nholdout = 1.5\n": ("identify", "identify.holdout", "1.5"),
        '[identify]\narmature = "no"\n': ("identify", "identify.armature", "'no'"),
        "[replay]\nwindow_ms = true\n": ("config", "replay.window_ms", "True"),
        "[identify]\ngamma = nan\n": ("config", "identify.gamma", "nan"),
        "[replay]\ngain = inf\n": ("config", "replay.gain", "inf"),
        '[identify]\nsolver = "gurobi"\n': ("config", "identify.solver", "'gurobi'"),
        "[identify]\ntie = 1\n": ("identify", "identify.tie", "1"),
        "[identify]\ncutoff_hz = 0\n": ("identify", "identify.cutoff_hz", "0"),
    }
    for i, (text, (command, key, found)) in enumerate(cases.items()):
        bad = tmp_path / f"bad{i}.toml"
        bad.write_text(text)
        args = ("config", "show") if command == "config" else (command, str(log))
        proc = _cli("--config", str(bad), *args)
        assert proc.returncode == 2, text
        err = proc.stderr.strip()
        assert err.count("\n") == 0 and "Traceback" not in err, err
        assert str(bad) in err and key in err and f"found {found}" in err, err


def test_config_show_prints_a_file_that_reads_back(tmp_path: Path) -> None:
    import tomllib

    text = ('[model]\nname = "spirit"\nlock = { a = 0.5 }\n[replay]\nreset = ["none", "swing"]\n'
            'gain = [20.0, 25.0, 30.0]\n[identify]\narmature = false\nholdout = 0.3\n')
    (tmp_path / "mboreplay.toml").write_text(text)
    # issue 14 item 8: the TOML is on stdout (it was on stderr, so `> f.toml` was empty)
    shown = _cli("config", "show", cwd=tmp_path).stdout
    again = tomllib.loads(shown)  # unset keys are comments, so this parses as TOML
    want = json.loads(_cli("config", "show", "--json", cwd=tmp_path).stdout)
    for section, values in again.items():
        for key, value in values.items():
            assert want[section][key] == value, (section, key)
    assert again["identify"]["armature"] is False and again["model"]["lock"] == {"a": 0.5}
    assert "gamma" not in again["identify"]  # None: shown as a comment

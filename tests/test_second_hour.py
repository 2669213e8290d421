"""A new user's second hour: what still cost time or trust, each through the real CLI.

One test (or two) per trip, numbered as the list of trips: report's effective configuration
(1), which estimates an agreement uses (2), identify's joint names and order (3), simulate's
summaries (4), folders with no usable log (5), phase words (6), short and stance-less logs (7),
CSV contact columns (8), outputs written without a word (9), regress's effective values (10)
and the help (11). Each fails on the code before these fixes.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from mboreplay.quadsdk import JOINT_NAMES, LEGS
from tests.test_bad_input import one_line_error, run_cli

ROOT = Path(__file__).resolve().parents[1]
LOGS = ROOT / "logs"
README = ROOT / "README.md"
#: Spirit's joints in leg order (FL, BL, FR, BR) and joint order (abad, hip, knee), as the
#: robot's RobotState names them (DOMAIN §2), with the replay's labels.
SPIRIT_LABELS = [f"{leg} {kind} ({name})" for (leg, kind), name in zip(
    [(leg, kind) for leg in LEGS for kind in ("abad", "hip", "knee")], JOINT_NAMES, strict=True)]


def _table_rows(text: str, labels: list[str]) -> list[str]:
    """The labels in the order the table rows show them."""
    found = [(text.find(f"│ {label} "), label) for label in labels]
    assert all(at >= 0 for at, _ in found), text
    return [label for _, label in sorted(found)]


def _spirit_csv(path: Path, *, samples: int | None = None,
                contact: dict[str, np.ndarray] | None = None) -> tuple[Path, np.ndarray]:
    """free.bag's joints as a CSV (`<joint>.position/.velocity/.effort`), optional contact.

    Returns the path and the planned contact (FL, BL, FR, BR) held at each joint sample, the
    truth a contact column is made from.
    """
    from mboreplay.ingest import ingest

    log = ingest(LOGS / "free.bag", None, use_cache=False)
    n = len(log.t) if samples is None else samples
    plan = log.stream("contact_plan")
    assert plan is not None and tuple(plan.columns) == LEGS
    held = np.searchsorted(np.asarray(plan.t), log.t[:n], side="right") - 1
    flags = np.asarray(plan.fields["contact"], dtype=bool)[np.clip(held, 0, None)]
    names = ["time"] + [f"{j}.{q}" for j in log.joints for q in ("position", "velocity", "effort")]
    cols = [log.t[:n]] + [a[:n, k] for k in range(len(log.joints))
                          for a in (log.q, log.qd, log.tau)]
    for column, values in (contact or {}).items():
        names.append(column)
        cols.append(values[:n])
    np.savetxt(path, np.column_stack(cols), delimiter=",", header=",".join(names), comments="",
               fmt="%.10g")
    return path, flags


def _swing_count(flags: np.ndarray) -> int:
    """The swings of one leg's contact flags: runs of False after a True (a lift-off each)."""
    return int(np.sum(flags[:-1] & ~flags[1:]))


@pytest.fixture(scope="module")
def identified(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    """identify on the excitation log, with --out and --urdf-out: (params.yaml, stderr)."""
    where = tmp_path_factory.mktemp("identify")
    result = run_cli(["identify", LOGS / "excitation.bag", "--out", where / "params.yaml",
                      "--urdf-out", where / "spirit_identified.urdf"], where)
    assert result.returncode == 0, result.stderr
    return where / "params.yaml", result.stderr


# 1 -------------------------------------------------------------------------------------------


def test_report_effective_configuration_names_the_params_file(
        tmp_path: Path, identified: tuple[Path, str]) -> None:
    params = tmp_path / "params.yaml"
    params.write_bytes(identified[0].read_bytes())
    result = run_cli(["report", LOGS / "free.bag", "--out", tmp_path / "r", "--params",
                      "params.yaml", "--preset", "exact", "--json"], tmp_path)
    assert result.returncode == 0, result.stderr
    record = json.loads(result.stdout)
    assert record["options"]["params"] == "params.yaml"  # the provenance line
    assert record["configuration"]["replay"]["params"] == "params.yaml"  # was null
    assert record["configuration"]["replay"]["preset"] == "exact"
    page = (tmp_path / "r" / "index.html").read_text(encoding="utf-8")
    assert "&quot;params&quot;: &quot;params.yaml&quot;" in page  # the configuration block
    assert str(tmp_path) not in page  # named, not located


# 2 -------------------------------------------------------------------------------------------


def test_check_says_which_estimates_and_that_unexplained_is_not_gated(tmp_path: Path) -> None:
    log = LOGS / "bungee.bag"
    human = run_cli(["check", log], tmp_path)
    assert human.returncode == 0, human.stderr
    head = human.stderr.splitlines()[0]
    assert "on τ̂ logged body_force/joint_torques" in head, head
    explained = next(x for x in human.stderr.splitlines() if x.startswith("logged retractions"))
    assert "unexplained (not gated: exit 1 only with --max-unexplained N)" in explained
    record = json.loads(run_cli(["check", log, "--json"], tmp_path).stdout)
    assert record["agreement_estimates"].startswith("logged body_force/joint_torques")
    assert record["max_unexplained"] is None and record["explained"]["unexplained"] > 0
    # gated: the count against the limit, exit 1 (the robot's carry-overs are unexplained)
    gated = run_cli(["check", log, "--max-unexplained", "0"], tmp_path)
    assert gated.returncode == 1
    assert "exit 1 above --max-unexplained 0" in gated.stderr
    replayed = json.loads(run_cli(["check", log, "--estimates", "replayed", "--json"],
                                  tmp_path).stdout)
    assert replayed["agreement_estimates"] == "replayed with preset quad-sdk (policy swing)"


def test_regress_says_its_agreement_is_on_replayed_estimates(tmp_path: Path) -> None:
    result = run_cli(["regress", LOGS / "wire.bag", "--baseline", tmp_path / "b.json",
                      "--update", "--json"], tmp_path)
    assert result.returncode == 0, result.stderr
    record = json.loads(result.stdout)
    assert record["agreement_estimates"].startswith("replayed with preset exact (policy swing)")
    assert "not the logged body_force/joint_torques" in record["agreement_estimates"]
    line = next(x for x in result.stderr.splitlines() if x.startswith("check.agreement:"))
    assert "replayed with preset exact" in line


# 3 -------------------------------------------------------------------------------------------


def test_identify_names_joints_as_replay_does_in_leg_order(identified: tuple[Path, str]) -> None:
    params, err = identified
    joints_table, bodies_table = err.split("bodies (by joint")[:2]
    assert _table_rows(joints_table, SPIRIT_LABELS) == SPIRIT_LABELS
    assert _table_rows(bodies_table, SPIRIT_LABELS) == SPIRIT_LABELS
    data = yaml.safe_load(params.read_text(encoding="utf-8"))
    assert list(data["bodies"]) == list(JOINT_NAMES)  # FL abad (8), FL hip (0), …, BR knee (7)
    assert list(data["joints"]) == list(JOINT_NAMES)


# 4 -------------------------------------------------------------------------------------------


def test_simulate_summaries_fit_the_scenario(tmp_path: Path) -> None:
    def line(scenario: str) -> str:
        result = run_cli(["simulate", scenario, "--duration", "0.3", "--out",
                          tmp_path / f"{scenario}.bag"], tmp_path)
        assert result.returncode == 0, result.stderr
        return result.stderr.strip()

    stand = line("excitation")
    assert "on a stand" in stand and "for identification" in stand
    for wrong in (" m in ", "cleared", "success", "obstacle", "kept moving"):
        assert wrong not in stand, stand
    free = line("free")
    assert "no obstacle, kept moving" in free and "success" not in free
    cord = line("bungee")  # 0.3 s: no cord reached yet
    assert "cleared 0/4: not judged (not a failure to clear" in cord, cord
    assert "no success" not in cord and "failed" not in cord


# 5 -------------------------------------------------------------------------------------------


def test_no_usable_input_exits_2_in_every_command(tmp_path: Path) -> None:
    """check and events printed `skipped:` and exited 0; the others already exited 2."""
    folder = tmp_path / "runs"
    folder.mkdir()
    (folder / "a.bag").write_bytes(b"#ROSBAG V2.0\n" + b"\0" * 64)  # a cut header
    (folder / "b.csv").write_text("time,x\n", encoding="utf-8")  # a header, no rows
    for command in ("check", "events", "report", "regress", "replay", "info", "identify"):
        one_log = [folder / "a.bag"] if command in ("replay", "info", "identify") else [folder]
        extra = {"report": ["--out", tmp_path / "r"],
                 "regress": ["--baseline", tmp_path / "b.json", "--update"]}.get(command, [])
        result = run_cli([command, *one_log, *extra, "--json"], tmp_path)
        if command == "regress":  # its table of failed logs is on stderr, its report on stdout
            assert result.returncode == 2, result.stderr
            assert json.loads(result.stdout)["status"] == "error"
            continue
        line = one_line_error(result, one_log[0])
        if command in ("check", "events"):
            assert "no usable log among 2" in line, line


# 6 -------------------------------------------------------------------------------------------


def test_phase_words_fit_the_source(tmp_path: Path) -> None:
    log, flags = _spirit_csv(tmp_path / "spirit.csv")
    inferred = run_cli(["replay", log, "--model", "spirit"], tmp_path)
    assert inferred.returncode == 0, inferred.stderr
    err = inferred.stderr
    assert "phases inferred from the feet's height and speed" in err
    assert "phases from inferred" not in err and "planned lift-off" not in err
    assert "after each inferred lift-off" in err
    assert "all swings (the log" not in err  # was "over 42 all swings (the log has no truth)"
    bias = next(x for x in err.splitlines() if x.startswith("early-swing bias"))
    assert "over all" in bias and "the log has no truth" in bias
    measured_log, _ = _spirit_csv(tmp_path / "measured.csv", contact={
        f"{leg}.contact": flags[:, k].astype(float) for k, leg in enumerate(LEGS)})
    measured = run_cli(["replay", measured_log, "--model", "spirit"], tmp_path)
    assert measured.returncode == 0, measured.stderr
    assert "phases from the measured contact" in measured.stderr
    assert "after each measured lift-off" in measured.stderr
    planned = run_cli(["replay", LOGS / "free.bag"], tmp_path).stderr
    assert "phases from the plan (planned contact)" in planned
    assert "after each planned lift-off" in planned


# 7 -------------------------------------------------------------------------------------------


def test_short_and_stanceless_logs_warn(tmp_path: Path) -> None:
    # 12 samples at 500 Hz: 22 ms, against 3/K_O = 120 ms at K_O = 25 1/s (95 % of a step)
    short, _ = _spirit_csv(tmp_path / "short.csv", samples=12)
    result = run_cli(["replay", short, "--model", "spirit", "--json"], tmp_path)
    assert result.returncode == 0, result.stderr
    warned = [w for w in json.loads(result.stdout)["warnings"] if "settling time" in w]
    assert len(warned) == 1 and "22 ms of log" in warned[0] and "120 ms" in warned[0], warned
    # with K_O = 200 1/s the settling time is 15 ms: the same 22 ms are enough
    fast = run_cli(["replay", short, "--model", "spirit", "--gain", "200", "--json"], tmp_path)
    assert not [w for w in json.loads(fast.stdout)["warnings"] if "settling time" in w]
    # measured phases that never reach stance: every contact column 0
    never = {f"{leg}.contact": np.zeros(3000) for leg in LEGS}
    air, _ = _spirit_csv(tmp_path / "air.csv", contact=never)
    result = run_cli(["replay", air, "--model", "spirit"], tmp_path)
    assert result.returncode == 0, result.stderr
    assert "warning:" in result.stderr and "no leg is ever in stance in the measured phases" \
        in result.stderr
    walking = run_cli(["replay", LOGS / "free.bag", "--json"], tmp_path)
    assert not [w for w in json.loads(walking.stdout)["warnings"]
                if "settling time" in w or "ever in stance" in w]


# 8 -------------------------------------------------------------------------------------------


@pytest.mark.parametrize("names", [("FL", "RL", "FR", "RR"), ("LF", "LH", "RF", "RH")],
                         ids=["unitree", "anymal"])
def test_csv_contact_by_common_leg_names_and_a_threshold(tmp_path: Path,
                                                          names: tuple[str, ...]) -> None:
    # raw foot-force counts (a Go1 reads 0–250): ~180 in contact, 2–12 in the air
    _, flags = _spirit_csv(tmp_path / "probe.csv")
    rng = np.random.default_rng(0)
    counts = {f"{name}.contact": np.where(flags[:, k], 180.0, 0.0) + rng.uniform(2, 12, len(flags))
              for k, name in enumerate(names)}
    log, _ = _spirit_csv(tmp_path / "feet.csv", contact=counts)
    profile = tmp_path / "feet.toml"
    profile.write_text('[profile]\nbase = "csv"\n[csv]\ncontact_threshold = 20.0  # counts\n',
                       encoding="utf-8")
    result = run_cli(["replay", log, "--profile", profile, "--model", "spirit", "--json"],
                     tmp_path)
    assert result.returncode == 0, result.stderr
    rec = json.loads(result.stdout)
    assert rec["phase_source"] == "measured"
    # each model leg's swings are the written flags' swings (the leg at the same corner)
    got = {leg: rec["phases"]["legs"][leg]["swing"]["count"] for leg in LEGS}
    assert got == {leg: _swing_count(flags[:, k]) for k, leg in enumerate(LEGS)}
    assert all(n >= 9 for n in got.values())  # 6 s of trot: the test sees real swings
    # at the old fixed 0.5 every count is contact: no swing at all, and the warning of item 7
    # does not fire (the legs are in stance throughout)
    default = json.loads(run_cli(["replay", log, "--model", "spirit", "--json"],
                                 tmp_path).stdout)
    assert all(v["swing"]["count"] == 0 for v in default["phases"]["legs"].values())
    # a named column under [csv.contact], by an ANYmal or Unitree name
    mapped = tmp_path / "mapped.toml"
    mapped.write_text('[profile]\nbase = "csv"\n[csv]\ncontact_threshold = 20.0\n'
                      f'[csv.contact]\n{names[1]} = "{names[1]}.contact"\n', encoding="utf-8")
    rec = json.loads(run_cli(["replay", log, "--profile", mapped, "--model", "spirit",
                              "--json"], tmp_path).stdout)
    assert rec["phases"]["legs"]["BL"]["swing"]["count"] == _swing_count(flags[:, 1])
    bad = tmp_path / "bad.toml"
    bad.write_text('[profile]\nbase = "csv"\n[csv.contact]\nXX = "FL.contact"\n',
                   encoding="utf-8")
    one_line_error(run_cli(["info", log, "--profile", bad], tmp_path), bad, "csv.contact.XX",
                   "RL", "LH")
    # a column the file does not have is named, with what the file has (it was dropped in
    # silence: the leg then had no measured contact)
    missing = tmp_path / "missing.toml"
    missing.write_text(f'[profile]\nbase = "csv"\n[csv.contact]\n{names[1]} = "hind_left"\n',
                       encoding="utf-8")
    one_line_error(run_cli(["replay", log, "--profile", missing, "--model", "spirit"],
                           tmp_path), missing, f"csv.contact.{names[1]}", "'hind_left'",
                   "no such column", str(log))


# 9 -------------------------------------------------------------------------------------------


def test_outputs_are_announced_and_a_table_has_no_empty_topics(
        tmp_path: Path, identified: tuple[Path, str]) -> None:
    out = tmp_path / "events.csv"
    result = run_cli(["events", LOGS / "wire.bag", "--out", out], tmp_path)
    assert result.returncode == 0, result.stderr
    rows = out.read_text(encoding="utf-8").splitlines()[1:]
    assert f"wrote {out} ({len(rows)} rows, one per swing and policy" in result.stderr
    as_json = run_cli(["events", LOGS / "wire.bag", "--out", tmp_path / "e.json", "--json"],
                      tmp_path)
    assert f"wrote {tmp_path / 'e.json'} (events of 1 log, policy swing)" in as_json.stderr
    params, err = identified
    assert f"wrote {params} (12 bodies' inertias, 12 joints' friction and armature)" in err
    assert "spirit_identified.urdf (URDF with" in err
    csv_log, _ = _spirit_csv(tmp_path / "spirit.csv", samples=50)
    info = run_cli(["info", csv_log], tmp_path)
    assert info.returncode == 0, info.stderr
    assert "topics" not in info.stderr.replace("no topics", "")
    assert "no topics: a csv log is read by its columns" in info.stderr
    assert "/robot_1/control/joint_command" in run_cli(["info", LOGS / "free.bag"],
                                                        tmp_path).stderr


# 10 ------------------------------------------------------------------------------------------


def test_regress_prints_effective_values_of_a_changed_config(tmp_path: Path) -> None:
    baseline = tmp_path / "b.json"
    made = run_cli(["regress", LOGS / "wire.bag", "--baseline", baseline, "--update"], tmp_path)
    assert made.returncode == 0, made.stderr
    config = tmp_path / "window.toml"
    config.write_text("[replay]\nwindow_ms = 40.0\n", encoding="utf-8")
    result = run_cli(["regress", LOGS / "wire.bag", "--baseline", baseline, "--config", config,
                      "--json"], tmp_path)
    assert result.returncode == 1, result.stderr
    # the default re-zeroing window is Quad-SDK's 0.03 s (DOMAIN §3a)
    assert ("config: replay.window_ms 30.0 (unset: the default) → 40.0 (baseline → now)"
            in result.stderr), result.stderr
    assert "None" not in next(x for x in result.stderr.splitlines() if x.startswith("config:"))
    change = next(c for c in json.loads(result.stdout)["config_changes"]
                  if c["key"] == "replay.window_ms")
    assert change == {"key": "replay.window_ms", "baseline": None, "now": 40.0,
                      "baseline_effective": 30.0, "now_effective": 40.0}


# 11 ------------------------------------------------------------------------------------------

LOG_COMMANDS = ("info", "identify", "replay", "check", "events", "report", "regress")


def test_help_is_whole_and_every_option_says_what_it_does(tmp_path: Path) -> None:
    import typer

    top = run_cli(["--help"], tmp_path).stdout
    commands = top.split("Commands:")[1]
    assert "..." not in commands and "…" not in commands, commands
    assert "check, provenance." in " ".join(commands.split())  # report's line, whole
    report = run_cli(["report", "--help"], tmp_path).stdout
    assert "--out DIR" in report and "--out FILE" not in report
    from mboreplay.cli import app

    def commands(group: Any, prefix: str = "") -> list[tuple[str, Any]]:
        """Every command under `group`, sub-groups' too (`config show`)."""
        out = []
        for name, command in getattr(group, "commands", {}).items():
            out += [(f"{prefix}{name}", command), *commands(command, f"{prefix}{name} ")]
        return out

    every = commands(typer.main.get_command(app))  # the options as the parser has them
    assert {"info", "simulate", "report", "regress", "config show"} <= {n for n, _ in every}
    bare = [f"{name} {max(p.opts, key=len)}" for name, command in every
            for p in command.params if p.param_type_name == "option"
            and not (p.help or "").strip()]
    assert bare == [], bare
    for command in LOG_COMMANDS:
        shown = run_cli([command, "--help"], tmp_path).stdout
        assert "--strict" in shown, command


def test_strict_refuses_a_damaged_log_in_every_command(tmp_path: Path) -> None:
    from tests.mutations import _chunk_spans

    data = (LOGS / "wire.bag").read_bytes()
    spans = _chunk_spans(data, "wire.bag")
    a, b = spans[len(spans) // 2]
    damaged = tmp_path / "hole.bag"  # a middle chunk's data zeroed: read around, with a warning
    damaged.write_bytes(data[:(a + b) // 2] + bytes(64) + data[(a + b) // 2 + 64:])
    for command in ("check", "events", "report"):
        extra = ["--out", tmp_path / f"r-{command}"] if command == "report" else []
        lenient = run_cli([command, damaged, *extra], tmp_path)
        assert lenient.returncode == 0, (command, lenient.stderr)
        strict = run_cli([command, damaged, "--strict", *extra], tmp_path)
        one_line_error(strict, damaged, "--strict")


def test_readme_documents_the_options_and_speaks_of_the_project_alone() -> None:
    text = README.read_text(encoding="utf-8")
    assert "issue" not in text.lower()
    shared = text.split("Options shared by every command that reads logs:")[1].split("\n\n")[1]
    assert "| `--strict` |" in shared
    assert "coulomb-viscous-offset" in text
    assert "--signs" in text
    assert "contact_threshold" in text and "LF/LH/RF/RH" in text and "FL/RL/FR/RR" in text

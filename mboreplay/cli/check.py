"""`mboreplay check`: the reaction run offline against the decisions the controller logged."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import typer
from rich.table import Table

from mboreplay.cli.common import (
    ALLOW_PARTIAL,
    AS_JSON,
    DISTRO,
    LOCK,
    MSG_DIR,
    NO_CACHE,
    PROFILE,
    STATE,
    STRICT,
    err_console,
    print_json,
    read_choices,
)
from mboreplay.cli.progress import steps
from mboreplay.cli.saving import SAVE_HELP, save_result, save_targets
from mboreplay.errors import ConfigError
from mboreplay.numbers import cell

_REACTION_KEYS = ("retract_vel", "tau_push", "tau_contact_start", "tau_contact_end",
                  "min_switch", "t_down", "t_up")


def _ms(value: float | None) -> str:
    return "-" if value is None else f"{cell(value, 'ms')} ms"


def _table(rec: dict[str, Any]) -> None:
    err_console.print(
        f"[bold]{rec['path']}[/]  {rec['swings']} swings  "
        f"agreement {cell(rec['agreement'], 'ratio')} on τ̂ {rec['agreement_estimates']}  "
        f"entry Δ median {_ms(rec['entry_dt_ms']['median'])}  exit Δ median "
        f"{_ms(rec['exit_dt_ms']['median'])}"
    )
    kinds = Table("both", "neither", "offline only", "logged only", title="retraction per swing",
                  title_justify="left")
    kinds.add_row(*(str(rec["kinds"][k]) for k in ("both", "neither", "offline only",
                                                   "logged only")))
    err_console.print(kinds)
    if rec["mismatches"]:
        t = Table("leg", "swing", "kind", "first differing tick (s)", "offline rule",
                  "hip τ̂ (Nm)", "knee τ̂ (Nm)", title="mismatches", title_justify="left")
        for m in rec["mismatches"][:20]:
            w = m["why"]
            t.add_row(m["leg"], str(m["swing"]), m["kind"], cell(w["tick_s"], "s"),
                      w["offline_rule"], cell(w["hip_nm"], "nm"), cell(w["knee_nm"], "nm"))
        err_console.print(t)
        if len(rec["mismatches"]) > 20:
            err_console.print(f"… {len(rec['mismatches']) - 20} more in the JSON")
    ex = rec["explained"]
    if ex is not None:
        gate = ("not gated: exit 1 only with --max-unexplained N"
                if rec["max_unexplained"] is None
                else f"exit 1 above --max-unexplained {rec['max_unexplained']}")
        err_console.print(f"logged retractions: {ex['explained']} explained by a truth contact "
                          f"(or its carry-over), {ex['unexplained']} unexplained ({gate})")


def check(
    logs: list[Path] = typer.Argument(..., metavar="LOG_OR_DIR",
                                      help="Logs, or directories of logs."),
    estimates: str = typer.Option("logged", "--estimates", metavar="logged|replayed",
                                  help="The τ̂ that drives the offline reaction: the robot's "
                                  "logged one, or a replay (see --preset)."),
    preset: str = typer.Option("quad-sdk", "--preset", metavar="quad-sdk|exact",
                               help="The replay's preset, with --estimates replayed."),
    viscous: bool = typer.Option(True, "--viscous/--no-viscous",
                                 help="With --estimates replayed and quad-sdk: keep (default) "
                                 "or drop the robot's viscous friction compensation term."),
    tolerance_ms: float = typer.Option(2.0, "--tolerance-ms", metavar="MS",
                                       help="Entry and exit times agree within this (default "
                                       "one 500 Hz control tick)."),
    min_agreement: float = typer.Option(0.995, "--min-agreement", metavar="A",
                                        help="Exit 1 below this fraction of agreeing swings."),
    max_unexplained: int = typer.Option(None, "--max-unexplained", metavar="N",
                                        help="Exit 1 when more logged retractions than this "
                                        "have no truth contact behind them (default: the count "
                                        "is reported, not gated)."),
    retract_vel: float = typer.Option(None, "--retract-vel", metavar="RAD_S",
                                      help="Hip velocity set-point of a retraction, rad/s "
                                      "(default: [reaction] retract_vel, 15)."),
    tau_push: float = typer.Option(None, "--tau-push", metavar="NM",
                                   help="Knee feed-forward torque of a retraction, Nm "
                                   "(default: [reaction] tau_push, 2)."),
    tau_contact_start: float = typer.Option(None, "--tau-contact-start", metavar="NM",
                                            help="Enter retraction above this knee (or hip) "
                                            "τ̂, Nm (default: [reaction] tau_contact_start, 2)."),
    tau_contact_end: float = typer.Option(None, "--tau-contact-end", metavar="NM",
                                          help="Leave retraction below this knee τ̂, Nm "
                                          "(default: [reaction] tau_contact_end, 2)."),
    min_switch: float = typer.Option(None, "--min-switch", metavar="S",
                                     help="Least time between two switches, s (default: "
                                     "[reaction] min_switch, 0.1)."),
    t_down: float = typer.Option(None, "--t-down", metavar="S",
                                 help="Extend again when touchdown is nearer than this, s "
                                 "(default: [reaction] t_down, 0.135)."),
    t_up: float = typer.Option(None, "--t-up", metavar="S",
                               help="After lift-off, the hip τ̂ is ignored and a stuck leg "
                               "retracts again for this long, s (default: [reaction] t_up, "
                               "0.04)."),
    out: Path = typer.Option(None, "--out", metavar="FILE.json",
                             help="Write the JSON record (all logs) to a file."),
    save: Path = typer.Option(None, "--save", metavar="FILE.npz|DIR",
                              help=SAVE_HELP.format(kind="check")),
    model: str = typer.Option(None, "--model", help="Robot model name or URDF."),
    profile: str = PROFILE,
    lock: list[str] = LOCK,
    msg_dir: list[Path] = MSG_DIR,
    distro: str = DISTRO,
    allow_partial: bool = ALLOW_PARTIAL,
    strict: bool = STRICT,
    no_cache: bool = NO_CACHE,
    as_json: bool = AS_JSON,
) -> None:
    """Check the reaction offline against the decisions the robot's controller logged."""
    import json

    from mboreplay.atomic import write_atomically
    from mboreplay.check import check_result, logged_estimates, replayed_estimates
    from mboreplay.corpus import expand, run_each
    from mboreplay.reaction import ReactionParams
    from mboreplay.robot import model_for_log

    if estimates not in ("logged", "replayed"):
        raise ConfigError(f"--estimates {estimates!r}: choose logged or replayed")
    if not 0.0 <= min_agreement <= 1.0:
        raise ConfigError(f"--min-agreement {min_agreement}: a fraction from 0 to 1")
    flags = dict(zip(_REACTION_KEYS, (retract_vel, tau_push, tau_contact_start, tau_contact_end,
                                      min_switch, t_down, t_up), strict=True))
    cfg = STATE.config
    params = ReactionParams.from_config(cfg["reaction"], flags)
    ch = read_choices(profile, msg_dir, distro, allow_partial, no_cache, model, lock,
                      strict=strict)
    targets = save_targets(save, expand(logs), "check")
    options = {"estimates": estimates, "preset": preset, "viscous": viscous,
               "tolerance_ms": tolerance_ms, "model": ch.model, "lock": ch.locks,
               "reaction": params.to_dict()}
    uses = ("logged body_force/joint_torques (the robot's own estimates)" if estimates == "logged"
            else f"replayed with preset {preset} (policy swing"
            f"{'' if viscous else ', no viscous friction term'})")
    with steps("checking", len(expand(logs))) as step:

        def one(path: Path) -> dict[str, Any]:
            log = ch.read(path)
            robot = model_for_log(ch.model, log, lock=ch.locks)
            legs = {leg: tuple(j) for leg, j in robot.legs.items()}
            est = (logged_estimates(log, legs) if estimates == "logged" else
                   replayed_estimates(log, legs, preset=preset, viscous=viscous,
                                      model=None if ch.model is None else robot))
            res = check_result(log, legs, est, params, tolerance_ms)
            save_result(res, targets.get(path), log, "check", cfg, options)
            step()
            return {"path": str(path), **res.to_dict(), "agreement_estimates": uses,
                    "max_unexplained": max_unexplained}

        records, skipped = run_each(logs, logs, one)
    single = len(records) == 1 and not skipped
    result = records[0] if single else {"logs": records, "skipped": skipped}
    if out is not None:
        text = json.dumps(result, indent=2)
        write_atomically(out, lambda tmp: tmp.write_text(text + "\n", encoding="utf-8"))
    if as_json:
        print_json(result)
    else:
        for rec in records:
            _table(rec)
    for s in skipped:
        err_console.print(f"[yellow]skipped:[/] {s['reason']}")
    failed = [r for r in records if r["agreement"] is not None and r["agreement"] < min_agreement]
    if max_unexplained is not None:
        failed += [r for r in records
                   if r["explained"] and r["explained"]["unexplained"] > max_unexplained]
    if failed:
        raise typer.Exit(1)

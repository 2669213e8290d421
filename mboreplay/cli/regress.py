"""`mboreplay regress`: a corpus of logs against its baseline (or two baselines compared)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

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
    ReadChoices,
    err_console,
    print_json,
    read_choices,
)
from mboreplay.cli.progress import steps
from mboreplay.errors import ConfigError

if TYPE_CHECKING:
    from mboreplay.regress import RegressReport

#: The configuration sections a baseline records (what the summaries depend on, and the
#: tolerances they were compared with).
RECORDED_SECTIONS = ("ingest", "model", "replay", "reaction", "events", "regress")


def recorded_config(cfg: dict[str, Any], ch: ReadChoices) -> dict[str, Any]:
    """The configuration a baseline records: the sections above, with the read flags applied.

    The cache setting is left out: it changes how fast a log is read, not what is read.
    """
    out = {s: dict(cfg[s]) for s in RECORDED_SECTIONS}
    out["ingest"].update(profile=ch.profile, msg_dirs=[str(d) for d in ch.msg_dirs],
                         distro=ch.distro, allow_partial=ch.allow_partial, strict=ch.strict)
    out["ingest"].pop("cache", None)
    out["model"].update(name=ch.model, lock=dict(ch.locks))
    return out


def _cell(value: Any) -> str:
    """A baseline or current value as the table shows it."""
    if value is None:
        return "-"
    if isinstance(value, float):
        return f"{value:.6g}"
    if isinstance(value, dict) and "t_s" in value:  # an event
        return (f"{value['t_s']:.3f} s, {value['peak_nm']:.3f} Nm {value['joint']} "
                f"{value['class']}")
    if isinstance(value, dict) and "kind" in value:  # a mismatching swing
        tick = "-" if value["tick_s"] is None else f"{value['tick_s']:.3f} s"
        return f"swing {value['swing']} {value['kind']}, first differs at {tick}"
    if isinstance(value, list) and len(value) == 2:  # a retraction [start, end)
        return f"{value[0]:.3f}–{value[1]:.3f} s"
    return str(value)


def _setting(setting: dict[str, Any], side: str) -> str:
    """A changed setting's effective value on one side, and what was recorded when unset."""
    recorded, used = setting[side], setting.get(f"{side}_effective", setting[side])
    if recorded == used:
        return repr(used)
    return f"{used!r} (unset: the default)"


def _delta(value: Any) -> str:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return str(value)
    return f"{value:+d}" if isinstance(value, int) else f"{value:+.4g}"


def _logs(n: int) -> str:
    return f"{n} log" if n == 1 else f"{n} logs"


def print_report(report: RegressReport) -> None:
    """The table of changes, failed logs, configuration changes and notes, on stderr."""
    rec = report.to_dict()
    against = (f"{report.now} against {report.baseline}" if report.now != "this run"
               else f"{_logs(len(report.logs))} against {report.baseline}")
    version = f" (mboreplay {report.baseline_version})" if report.baseline_version else ""
    if report.baseline_version is None and report.now == "this run":
        err_console.print(f"[bold]regress[/]: {against}: no baseline yet")
    elif report.changes:
        parts = ", ".join(f"{k} {v}" for k, v in report.counts().items())
        err_console.print(f"[bold]regress[/]: {against}{version}: {len(report.changes)} "
                          f"changes in {_logs(len(rec['changed_logs']))} ({parts})")
        table = Table("log", "leg", "metric", "baseline", "now", "Δ")
        for c in report.changes:
            table.add_row(c.log, c.leg, c.metric, _cell(c.baseline), _cell(c.now),
                          _delta(c.delta))
        err_console.print(table)
    else:
        err_console.print(f"[bold]regress[/]: {against}{version}: no change beyond the "
                          "tolerances")
    if report.errors:
        failed = Table("log", "error", title="logs that failed (the others ran)",
                       title_justify="left")
        for e in report.errors:
            failed.add_row(e["log"], e["error"])
        err_console.print(failed)
    for setting in report.config_changes:
        err_console.print(f"config: {setting['key']} {_setting(setting, 'baseline')} → "
                          f"{_setting(setting, 'now')} (baseline → now)", markup=False)
    if report.estimates:
        err_console.print(f"check.agreement: the reaction on τ̂ {report.estimates}",
                          markup=False)
    for note in report.notes:
        err_console.print(f"note: {note}", markup=False)
    if report.updated:
        err_console.print(f"baseline {report.baseline} written ({_logs(len(report.logs))})")


def regress(
    logs: list[Path] = typer.Argument(None, metavar="LOG_OR_DIR",
                                      help="Logs, or directories of logs."),
    baseline: Path = typer.Option(None, "--baseline", metavar="FILE.json",
                                  help="The baseline to compare with (--update writes it)."),
    config: Path = typer.Option(None, "--config", metavar="FILE.toml",
                                help="Configuration file (as `mboreplay --config`)."),
    update: bool = typer.Option(False, "--update",
                                help="Rewrite the baseline from this run (atomically)."),
    workers: int = typer.Option(1, "--workers", metavar="N",
                                help="Processes on this machine (one log per task)."),
    scheduler: str = typer.Option(None, "--scheduler", metavar="tcp://HOST:PORT",
                                  help="Run the logs on this Dask distributed cluster "
                                  "(the dask extra)."),
    compare: tuple[Path, Path] | None = typer.Option(
        None, "--compare", metavar="A.json B.json",
        help="Compare two saved baselines (B against A) instead of running logs."),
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
    """Compare a corpus of logs with its baseline: events, decisions, check, τ̂ summaries."""
    from mboreplay.atomic import check_output_dir
    from mboreplay.corpus import expand
    from mboreplay.regress import Reading, Stages, Tolerances, compare_baselines
    from mboreplay.regress import regress as run_regress
    from mboreplay.regress.stages import absolute_path

    if config is not None:
        STATE.config_path = config
    cfg = STATE.config
    tolerances = Tolerances.from_config(cfg)
    if compare is not None and compare[0] is not None:
        if logs or baseline is not None or update:
            raise ConfigError("--compare A.json B.json compares two baselines: it takes no "
                              "logs, --baseline or --update")
        report = compare_baselines(compare[0], compare[1], tolerances)
    else:
        if not logs or baseline is None:
            raise ConfigError("regress: give LOG_OR_DIR... and --baseline FILE.json (or "
                              "--compare A.json B.json)")
        if workers < 1:
            raise ConfigError(f"--workers {workers}: at least 1")
        if scheduler is not None and workers != 1:
            raise ConfigError("--workers and --scheduler: choose one (the cluster has its "
                              "own workers)")
        if update:
            check_output_dir(baseline, "--baseline")
        ch = read_choices(profile, msg_dir, distro, allow_partial, no_cache, model, lock,
                          strict=strict)
        reading = Reading(absolute_path(ch.profile), tuple(str(d.absolute()) for d in ch.msg_dirs),
                          ch.distro, ch.allow_partial, ch.use_cache, ch.strict)
        stages = Stages.from_config(cfg, reading, ch.model, ch.locks)
        paths = expand(logs)
        with steps("regress", len(paths)) as step:
            report = run_regress(paths, stages, baseline, recorded_config(cfg, ch), tolerances,
                                 update=update, workers=workers, scheduler=scheduler,
                                 done=step, debug=STATE.debug)
    if as_json:
        print_json(report.to_dict())
    print_report(report)
    if report.exit_code:
        raise typer.Exit(report.exit_code)

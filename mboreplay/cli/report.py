"""`mboreplay report`: Fig. 6, Fig. 8, Tables I and II and the rest as one HTML page."""

from __future__ import annotations

from pathlib import Path

import typer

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
    with_flags,
)
from mboreplay.cli.progress import steps
from mboreplay.report.options import ReportOptions


def report(
    logs: list[Path] = typer.Argument(..., metavar="LOG_OR_DIR",
                                      help="Logs, or directories of logs."),
    out: Path = typer.Option(..., "--out", metavar="DIR",
                             help="The report's directory (new, empty, or a previous report, "
                             "which is replaced)."),
    params: str = typer.Option(None, "--params", metavar="FILE|truth",
                               help="Parameters for the replays; a FILE adds the "
                               "identification summary."),
    title: str = typer.Option("mboreplay report", "--title", metavar="T",
                              help="The page's title."),
    fmt: str = typer.Option("png", "--format", metavar="png|svg|pdf",
                            help="Figure formats besides the page's PNG (comma-separated)."),
    preset: str = typer.Option(None, "--preset", metavar="exact|quad-sdk",
                               help="The replays' preset (default: [replay] preset, exact)."),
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
    """Write DIR/index.html: figures 6 and 8, tables I and II, events, check, provenance."""
    from mboreplay.config import pick
    from mboreplay.corpus import expand
    from mboreplay.reaction import ReactionParams
    from mboreplay.report.build import BuildOptions, build_report, check_out

    check_out(out)
    cfg = STATE.config
    ch = read_choices(profile, msg_dir, distro, allow_partial, no_cache, model, lock,
                      strict=strict)
    reaction = ReactionParams.from_config(cfg["reaction"])
    replay = {"model": ch.model, "lock": ch.locks,
              "params": pick(params, cfg, "replay", "params"),
              "preset": pick(preset, cfg, "replay", "preset")}
    options = BuildOptions(
        title=title,
        formats=tuple(f.strip().lower() for f in fmt.split(",") if f.strip()),
        threshold_nm=reaction.tau_contact_start,
        truth_nm=float(cfg["events"]["truth_nm"]),
        reaction=reaction,
        report=ReportOptions.from_config(cfg["report"]),
        replay=replay,
        config=with_flags(cfg, ch, replay),
    )
    with steps("reporting", len(expand(logs))) as step:
        record = build_report(logs, out, ch.read, options, step=lambda _name: step())
    for e in record["errors"]:
        err_console.print(f"[yellow]not used:[/] {e['log']}: {e['error']}")
    if as_json:
        print_json(record)
    else:
        err_console.print(f"wrote {out / 'index.html'} ({len(record['files'])} files)")

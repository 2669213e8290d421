"""`mboreplay protocol`: the paper's Table I protocol on the bench, per estimator variant."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import typer
from rich.table import Table

from mboreplay.cli.common import STATE, err_console, print_json
from mboreplay.cli.progress import steps
from mboreplay.errors import ConfigError

if TYPE_CHECKING:
    from mboreplay.protocol.trials import Trial


def _cell(stat: dict[str, Any], fmt: str) -> str:
    if stat["mean"] is None:
        return "-"
    spread = "" if stat["spread"] is None else f" ± {stat['spread']:{fmt}}"
    return f"{stat['mean']:{fmt}}{spread}"


def print_tables(rec: dict[str, Any]) -> None:
    """Table I per variant (the paper's row beside each strategy), then every failed run."""
    for block in rec["table_i"]:
        table = Table("strategy", "success", "cleared", "P_f W", "P_o W", "v_f m/s", "v_o m/s",
                      "found in time", "paper: success, cleared, P_f, P_o, v_f, v_o",
                      title=f"Table I, estimator {block['variant']} (mean ± sd over seeds)",
                      title_justify="left")
        for r in block["rows"]:
            p = r["paper"]
            table.add_row(r["strategy"], r["success"] + (f" (+{r['not_judged']} not judged)"
                                                         if r["not_judged"] else ""),
                          r["cleared"],
                          _cell(r["power_free_w"], ".1f"), _cell(r["power_obstacles_w"], ".1f"),
                          _cell(r["speed_free_mps"], ".2f"),
                          _cell(r["speed_obstacles_mps"], ".2f"),
                          f"{r['detection']['in_time']}/{r['detection']['obstructed']}",
                          f"{p['success']}, {p['cleared']}, {p['power_free_w']:g}, "
                          f"{p['power_obstacles_w']:g}, {p['speed_free_mps']:.2f}, "
                          f"{p['speed_obstacles_mps']:.2f}")
        err_console.print(table)
    for block in rec["table_ii"]:
        table = Table("obstacle", "success", "cleared", "paper",
                      title=f"Table II, estimator {block['variant']}", title_justify="left")
        for r in block["rows"]:
            table.add_row(r["obstacle"], r["success"], r["cleared"], r["paper"])
        err_console.print(table)
    failed = [(b["variant"], f) for b in rec["table_i"] + rec["table_ii"] for r in b["rows"]
              for f in r["failed"]]
    for _variant, f in failed:
        err_console.print(f"failed: {f['log']}: {f['why']}", markup=False, soft_wrap=True)
    for e in rec["errors"]:
        err_console.print(f"error: {e['log']}: {e['error']}", markup=False, soft_wrap=True)
    err_console.print(
        f"{rec['trials']} runs ({rec['ran']} run now, {rec['resumed']} already complete) in "
        f"{rec['wall_s']:.0f} s wall; a run took {rec['run_wall_s']['mean'] or 0:.1f} s wall "
        f"on average ({rec['simulated_s'] / max(rec['trials'], 1):g} s simulated); logs in "
        f"{rec['out']}", markup=False)


def protocol(
    out: Path = typer.Argument(..., metavar="OUT_DIR",
                               help="Directory for the logs and their records (resumed if "
                               "it holds complete ones)."),
    strategies: str = typer.Option(
        "default,high-step,knee-forward,always-retract,underbrush", "--strategies",
        metavar="A,B,...", help="Table I's strategies (the bench's controllers)."),
    variants: str = typer.Option(
        "as-coded", "--variants", metavar="V,W,...",
        help="The robot's estimator variants: as-coded, or parts match, no-viscous, "
        "identified, k<K> (gain, 1/s), w<W>ms (window) joined by + (e.g. match+no-viscous)."),
    friction_file: Path = typer.Option(
        None, "--friction-file", metavar="PARAMS.yaml",
        help="The parameter file (as `mboreplay identify` writes) of the `identified` variant."),
    seeds: int = typer.Option(3, "--seeds", metavar="N",
                              help="Trials per strategy and variant (seeds 0..N−1)."),
    duration: float = typer.Option(14.0, "--duration", metavar="S",
                                   help="Simulated seconds per run."),
    table_ii: bool = typer.Option(False, "--table-ii",
                                  help="Also run the underbrush reaction on Table II's obstacle"
                                  " types (soft, rope, rigid, mixed)."),
    workers: int = typer.Option(1, "--workers", metavar="N",
                                help="Processes on this machine (one run per task)."),
    scheduler: str = typer.Option(None, "--scheduler", metavar="tcp://HOST:PORT",
                                  help="Run on this Dask distributed cluster (the dask extra;"
                                  " OUT_DIR must be at the same path on its workers)."),
    rerun: bool = typer.Option(False, "--rerun",
                               help="Run every trial again, even those already complete."),
    as_json: bool = typer.Option(False, "--json", help="Print the result as JSON on stdout."),
) -> None:
    """Run Table I's protocol (strategies × seeds × estimator variants) on the bench."""
    from mboreplay.protocol import plan_trials, run_protocol

    if workers < 1:
        raise ConfigError(f"--workers {workers}: at least 1")
    if scheduler is not None and workers != 1:
        raise ConfigError("--workers and --scheduler: choose one (the cluster has its own "
                          "workers)")
    if out.exists() and not out.is_dir():
        raise ConfigError(f"{out}: OUT_DIR is a file, expected a directory")
    names = [v.strip() for v in variants.split(",") if v.strip()]
    if friction_file is not None and not any("identified" in v for v in names):
        raise ConfigError("--friction-file is the `identified` variant's: add it to --variants")
    trials = plan_trials([s.strip() for s in strategies.split(",") if s.strip()], names,
                         seeds, duration, table_ii,
                         None if friction_file is None else str(friction_file.absolute()))
    with steps(f"protocol ({len(trials)} runs of {duration:g} s)", len(trials)) as step:
        count = 0

        def done(trial: Trial, rec: dict[str, Any] | None, err: str | None) -> None:
            nonlocal count
            count += 1
            step()
            if rec is not None and rec.get("resumed"):
                what = "already complete" + (", its cause worked out again"
                                             if rec.get("cause_redone") else "")
            elif rec is not None:
                s = rec["summary"]
                what = (f"{'success' if s['success'] else 'failed'}, cleared "
                        f"{s['obstacles']['cleared']}/{s['obstacles']['total']} "
                        f"(wall {s['wall_s']:.0f} s)")
            else:
                what = f"error: {err}"
            if not err_console.is_terminal:
                err_console.print(f"[{count}/{len(trials)}] {trial.stem}: {what}", markup=False,
                                  soft_wrap=True)

        result = run_protocol(trials, out, workers=workers, scheduler=scheduler,
                              resume=not rerun, done=done, debug=STATE.debug)
    rec = result.to_dict()
    if as_json:
        print_json(rec)
    print_tables(rec)
    if rec["errors"]:
        raise typer.Exit(2)

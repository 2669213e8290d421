"""`mboreplay replay`: the momentum observer replayed on a log, per reset policy."""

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
from mboreplay.errors import ConfigError


def parse_values(text: str | None, what: str) -> float | list[float] | None:
    """"25" → 25.0; "25,30,35" → [25.0, 30.0, 35.0]; None stays None."""
    if text is None:
        return None
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise ConfigError(f"{what} {text!r}: expected a number or comma-separated numbers"
                          ) from None
    if not values:
        raise ConfigError(f"{what} {text!r}: no value")
    return values[0] if len(values) == 1 else values


def _fmt(x: Any) -> str:
    return "-" if x is None else f"{x:.4f}"


def _table(rec: dict[str, Any]) -> None:
    err_console.print(
        f"[bold]{rec['path']}[/]  model {rec['model']}  preset {rec['preset']}  "
        f"{rec['samples']} points at {rec['rate_hz']:.1f} Hz  phases {rec['phase_source']}  "
        f"restarts {rec['restarts']}  out {rec['out']}"
    )
    logged, truth = rec["vs_logged"], rec["vs_truth"]
    for pol in rec["policies"]:
        # against the truth through the observer's own filter: the error beyond its designed
        # lag (the raw comparison, dominated by that lag, is in the JSON)
        table = Table("joint", "vs logged RMS", "vs logged max", "vs truth swing RMS*",
                      "vs truth stance RMS*", title=f"policy {pol}", title_justify="left")
        for j in rec["joints"]:
            lg = logged["policies"][pol][j] if logged else {}
            tr = truth["policies"][pol][j] if truth else {}
            table.add_row(j, _fmt(lg.get("rms")), _fmt(lg.get("max_abs")),
                          _fmt(tr.get("swing_rms_filtered")), _fmt(tr.get("stance_rms_filtered")))
        err_console.print(table)
    if truth:
        err_console.print(f"* Nm, against {truth['reference']} passed through the observer's "
                          "filter with the policy's resets (raw comparisons: --json)")
    bias = rec["early_swing_bias"]
    if bias:
        parts = "  ".join(f"{p} {_fmt(v)}" for p, v in bias["policies"].items())
        err_console.print(f"early-swing bias (mean |τ̂|, Nm, {bias['window_ms'][0]:g}–"
                          f"{bias['window_ms'][1]:g} ms after lift-off, {bias['swings']} "
                          f"swings, {bias['basis']}): {parts}")
        for kind, part in (bias.get("by_start") or {}).items():
            if part["swings"]:
                each = "  ".join(f"{p} {_fmt(v)}" for p, v in part["policies"].items())
                err_console.print(f"  swings that start {kind} ({part['swings']}): {each}")
    for w in rec["warnings"]:
        err_console.print(f"[yellow]warning:[/] {w}")


def replay(
    log: Path = typer.Argument(..., help="Log file or rosbag2 directory."),
    model: str = typer.Option(None, "--model", help="Robot model name or URDF (Quad-SDK logs: "
                              "spirit)."),
    params: str = typer.Option(None, "--params", help="Parameter YAML, or 'truth' for the "
                               "true parameters a bench log records."),
    preset: str = typer.Option(None, "--preset", help="exact (every sample, exact "
                               "discretisation; the default) or quad-sdk (the robot's 250 Hz "
                               "estimator)."),
    reset: str = typer.Option(None, "--reset", help="Reset policies, comma-separated: none, "
                              "swing, match (default: all three for legged robots)."),
    gain: str = typer.Option(None, "--gain", help="K_O in 1/s: one value, one per leg joint, "
                             "or one per joint."),
    window_ms: float = typer.Option(None, "--window-ms", help="Swing re-zeroing window "
                                    "(default 30 ms)."),
    phases: str = typer.Option(None, "--phases", help="plan, measured or inferred (default: "
                               "the best the log has)."),
    signs: str = typer.Option(None, "--signs", help="Observer sign vector (e.g. 1,-1,1 per "
                              "leg joint)."),
    torque_factor: str = typer.Option(
        None, "--torque-factor", metavar="auto|K[,K,K]",
        help="τ = factor·signs·effort. auto (quad-sdk default when the log has the robot's "
        "estimates) fits it per joint to them; else Quad-SDK's 0.546,0.546,1.092."),
    out: Path = typer.Option(None, "--out", help="Write FILE.parquet, .csv, .npz or .mcap."),
    profile: str = PROFILE,
    lock: list[str] = LOCK,
    msg_dir: list[Path] = MSG_DIR,
    distro: str = DISTRO,
    allow_partial: bool = ALLOW_PARTIAL,
    strict: bool = STRICT,
    no_cache: bool = NO_CACHE,
    as_json: bool = AS_JSON,
) -> None:
    """Replay the momentum observer on a log, with and without swing re-zeroing."""
    from mboreplay.config import pick
    from mboreplay.outputs import write_output
    from mboreplay.replay import replay as run_replay

    ch = read_choices(profile, msg_dir, distro, allow_partial, no_cache, model, lock,
                      strict=strict)
    cfg = STATE.config
    policies = (pick(None, cfg, "replay", "reset") if reset is None
                else [p.strip() for p in reset.split(",") if p.strip()])
    gains = pick(parse_values(gain, "--gain"), cfg, "replay", "gain")
    data = ch.read(log)
    result = run_replay(
        data, ch.model, params=pick(params, cfg, "replay", "params"),
        preset=pick(preset, cfg, "replay", "preset"), policies=policies, gain=gains,
        window_ms=pick(window_ms, cfg, "replay", "window_ms"),
        phases=pick(phases, cfg, "replay", "phases"),
        signs=parse_values(signs, "--signs"),
        torque_factor=("auto" if torque_factor == "auto"
                       else parse_values(torque_factor, "--torque-factor")), lock=ch.locks,
    )
    written = write_output(result, out) if out is not None else None
    rec = result.to_dict(written)
    if as_json:
        print_json(rec)
    else:
        _table(rec)

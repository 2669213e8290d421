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
from mboreplay.cli.progress import status
from mboreplay.cli.saving import SAVE_HELP, save_result, save_targets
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


#: Joint types of a leg, in the order a leg lists its joints (Spirit: abad, hip, knee).
LEG_JOINT_TYPES = ("abad", "hip", "knee")
#: One line per policy, for the legend; {lift_off} names where lift-off came from.
POLICY_LEGEND = {
    "none": "never reset (only started at the first sample and after gaps)",
    "swing": "p̂ = r = 0 for the window after each {lift_off} (the paper's re-zeroing)",
    "match": "p̂ = p at each {lift_off} (r = 0 at once)",
}
#: Phase source → where its stance and swing came from, in the header's words.
PHASE_WORDS = {
    "plan": "phases from the plan (planned contact)",
    "measured": "phases from the measured contact",
    "inferred": "phases inferred from the feet's height and speed (the log has no plan and no "
                "measured contact)",
}
#: Phase source → what a lift-off is, in the policy legend.
LIFT_OFF_WORDS = {"plan": "planned lift-off", "measured": "measured lift-off",
                  "inferred": "inferred lift-off"}


def policy_legend(policy: str, phase_source: str | None) -> str:
    """The legend line of a policy, in words that fit where the phases came from."""
    return POLICY_LEGEND.get(policy, "").format(
        lift_off=LIFT_OFF_WORDS.get(phase_source or "", "lift-off"))


def _fmt(x: Any) -> str:
    return "-" if x is None else f"{x:.4f}"


def joint_labels(joints: list[str], legs: dict[str, list[str]]) -> dict[str, str]:
    """Joint name → `FL hip (0)`: leg and joint type from the robot's legs; else the name."""
    labels = {j: j for j in joints}
    for leg, names in legs.items():
        types = LEG_JOINT_TYPES if len(names) == len(LEG_JOINT_TYPES) else ()
        for k, name in enumerate(names):
            kind = types[k] if types else f"joint {k + 1}"
            labels[name] = f"{leg} {kind} ({name})"
    return labels


def _header(rec: dict[str, Any]) -> str:
    phases = (PHASE_WORDS.get(rec["phase_source"], f"phases from {rec['phase_source']}")
              if rec["phase_source"] else "no gait phases (no reset at lift-off)")
    restarts = rec["restarts"]
    parts = [f"[bold]{rec['path']}[/]", f"model {rec['model']}",
             f"params {rec['params']}" if rec["params"] else "the model's own parameters",
             f"preset {rec['preset']}", f"{rec['samples']} points at {rec['rate_hz']:.1f} Hz",
             phases,
             f"{restarts} observer start{'s' if restarts != 1 else ''} (first sample, gaps)"]
    if rec["out"]:
        parts.append(f"written to {rec['out']}")
    return ", ".join(parts)


def _swing_explanation(rec: dict[str, Any], labels: dict[str, str]) -> str | None:
    """Why `swing` can score a larger swing RMS than `none`: the K_O·p transient, per start."""
    truth, bias = rec["vs_truth"], rec["early_swing_bias"]
    pols = truth["policies"] if truth else {}
    if "swing" not in pols or "none" not in pols or not bias:
        return None
    worse = [j for j in rec["joints"]
             if (pols["swing"][j].get("swing_rms_filtered") or 0.0)
             > 1.5 * (pols["none"][j].get("swing_rms_filtered") or 0.0)]
    split = bias.get("by_start") or {}
    carry, normal = split.get("retracting"), split.get("normal")
    if not worse or not carry or not carry["swings"] or not normal:
        return None
    shown = ", ".join(labels[j] for j in worse[:4]) + (" …" if len(worse) > 4 else "")
    return (
        f"why swing's swing RMS is larger than none's on {shown}: {carry['swings']} of "
        f"{bias['swings']} swings start in a carry-over retraction (the leg already moving "
        f"at lift-off); after the re-zeroing window p̂ = 0 while p is large, so the observer "
        f"output starts from r = K_O·p and decays over 1/K_O. Its early-swing bias on those "
        f"swings is {_fmt(carry['policies'].get('swing'))} Nm against "
        f"{_fmt(normal['policies'].get('swing'))} Nm on the {normal['swings']} that start "
        "normally."
    )


def _table(rec: dict[str, Any]) -> None:
    err_console.print(_header(rec))
    labels = joint_labels(rec["joints"], rec["legs"])
    logged, truth, bias = rec["vs_logged"], rec["vs_truth"], rec["early_swing_bias"]
    compared = bool(logged or truth)
    for pol in rec["policies"]:
        if compared:
            # against the truth through the observer's own filter: the error beyond its
            # designed lag (the raw comparison, dominated by that lag, is in the JSON)
            cols = ["joint", "vs logged RMS", "vs logged max", "vs truth swing RMS",
                    "vs truth stance RMS"] + (["early-swing bias"] if bias else [])
        else:
            cols = ["joint", "τ̂ RMS", "peak |τ̂|", "peak at (s)"]
        table = Table(*cols, title=f"policy {pol}: {policy_legend(pol, rec['phase_source'])}",
                      title_justify="left")
        for j in rec["joints"]:
            if not compared:
                e = rec["estimated"][pol][j]
                table.add_row(labels[j], _fmt(e["rms"]), _fmt(e["peak_abs"]),
                              "-" if e["peak_t_s"] is None else f"{e['peak_t_s']:.3f}")
                continue
            lg = logged["policies"][pol][j] if logged else {}
            tr = truth["policies"][pol][j] if truth else {}
            row = [labels[j], _fmt(lg.get("rms")), _fmt(lg.get("max_abs")),
                   _fmt(tr.get("swing_rms_filtered")), _fmt(tr.get("stance_rms_filtered"))]
            if bias:
                row.append(_fmt(bias["per_joint"].get(pol, {}).get(j)))
            table.add_row(*row)
        err_console.print(table)
    _legend(rec, compared)
    for w in rec["warnings"]:
        err_console.print(f"[yellow]warning:[/] {w}")


def _legend(rec: dict[str, Any], compared: bool) -> None:
    """One line per metric the tables show (all in Nm), then the split behind a surprise."""
    logged, truth, bias = rec["vs_logged"], rec["vs_truth"], rec["early_swing_bias"]
    lines = []
    if not compared:
        lines.append("τ̂ RMS, peak |τ̂| and when: the external torque the observer estimated "
                     "(Nm, s from the log start); the log has no logged estimate and no truth "
                     "to compare with")
    if compared:
        lines.append("vs logged RMS / max: the replay minus the robot's own logged estimate "
                     "(body_force/joint_torques), RMS and largest |difference|" if logged else
                     "vs logged: '-', the log has no observer estimate of the robot's own")
        lines.append(f"vs truth swing / stance RMS: the error in swing / stance against "
                     f"{truth['reference']}, passed through the observer's filter with the "
                     "policy's resets (raw comparisons: --json)" if truth else
                     "vs truth: '-', the log records no ground truth (a bench log does)")
    if bias:
        lift_off = LIFT_OFF_WORDS.get(rec["phase_source"] or "", "lift-off")
        basis = str(bias["basis"])
        if not bias["swings"]:
            scored = "no swing to score in this log"
        elif basis.startswith("all swings"):  # no truth to pick the contact-free ones
            scored = (f"over all {bias['swings']} swings (ideal 0 on a contact-free swing; the "
                      "log has no truth to tell which are)")
        else:
            scored = f"where the true torque is zero (ideal 0), over {bias['swings']} {basis}"
        lines.append(f"early-swing bias: mean |τ̂| {bias['window_ms'][0]:g}–"
                     f"{bias['window_ms'][1]:g} ms after {lift_off}, {scored}")
        parts = "  ".join(f"{p} {_fmt(v)}" for p, v in bias["policies"].items())
        lines.append(f"  all joints: {parts}")
        for kind, part in (bias.get("by_start") or {}).items():
            if part["swings"]:
                each = "  ".join(f"{p} {_fmt(v)}" for p, v in part["policies"].items())
                lines.append(f"  swings that start {kind} ({part['swings']}): {each}")
    for line in lines:
        err_console.print(line, markup=False)
    why = _swing_explanation(rec, joint_labels(rec["joints"], rec["legs"]))
    if why:
        err_console.print(f"[bold]{why}[/]")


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
    save: Path = typer.Option(None, "--save", metavar="FILE.npz|DIR",
                              help=SAVE_HELP.format(kind="replay")),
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
    from mboreplay.atomic import check_output_dir
    from mboreplay.config import pick
    from mboreplay.outputs import write_output
    from mboreplay.replay import replay as run_replay

    check_output_dir(out)
    target = save_targets(save, [log], "replay").get(log)
    ch = read_choices(profile, msg_dir, distro, allow_partial, no_cache, model, lock,
                      strict=strict)
    cfg = STATE.config
    policies = (pick(None, cfg, "replay", "reset") if reset is None
                else [p.strip() for p in reset.split(",") if p.strip()])
    gains = pick(parse_values(gain, "--gain"), cfg, "replay", "gain")
    data = ch.read(log)
    options: dict[str, Any] = {
        "model": ch.model, "params": pick(params, cfg, "replay", "params"),
        "preset": pick(preset, cfg, "replay", "preset"), "policies": policies, "gain": gains,
        "window_ms": pick(window_ms, cfg, "replay", "window_ms"),
        "phases": pick(phases, cfg, "replay", "phases"), "signs": parse_values(signs, "--signs"),
        "torque_factor": ("auto" if torque_factor == "auto"
                          else parse_values(torque_factor, "--torque-factor")), "lock": ch.locks,
    }
    with status(f"replaying the observer on {log.name}"):
        result = run_replay(data, **options)
    written = write_output(result, out) if out is not None else None
    save_result(result, target, data, "replay", cfg, options)
    rec = result.to_dict(written)
    if as_json:
        print_json(rec)
    else:
        _table(rec)

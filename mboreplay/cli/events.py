"""`mboreplay events`: entanglement events per leg and swing, and the threshold sweep."""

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

EVENT_COLUMNS = ("leg", "swing", "t_liftoff", "t_touchdown", "obstructed", "t_onset", "t_trigger",
                 "joint", "peak_nm", "duration_s", "cleared", "class", "confidence",
                 "class_reason", "truth_contact", "t_truth_contact", "truth_peak_nm",
                 "latency_s", "truth_kind", "early")


def parse_sweep(text: str) -> list[float]:
    """"0.5:4:0.25" → 0.5, 0.75, …, 4.0 (both ends included)."""
    try:
        lo, hi, step = (float(x) for x in text.split(":"))
    except ValueError:
        raise ConfigError(f"--sweep {text!r}: expected START:STOP:STEP in Nm") from None
    if step <= 0 or hi < lo:
        raise ConfigError(f"--sweep {text!r}: STEP must be > 0 and STOP ≥ START")
    return [round(lo + k * step, 9) for k in range(int((hi - lo) / step + 1e-9) + 1)]


def _cell(x: Any, unit: str = "text") -> str:
    return cell(x, unit)


#: the events table's columns and their units (mboreplay.numbers)
TABLE_COLUMNS = (("leg", "text"), ("swing", "count"), ("t_liftoff", "s"), ("t_trigger", "s"),
                 ("joint", "text"), ("peak_nm", "nm"), ("duration_s", "s"), ("cleared", "text"),
                 ("class", "text"), ("confidence", "ratio"), ("truth_contact", "text"),
                 ("latency_s", "s"))


def _events_table(rec: dict[str, Any]) -> None:
    err_console.print(f"[bold]{rec['path']}[/]  {rec['source']}  threshold "
                      f"{_cell(rec['threshold_nm'], 'nm')} Nm  {rec['obstructed']} of "
                      f"{rec['swings']} swings obstructed  classes "
                      f"{_cell(rec['classes'], 'count')}")
    t = Table("leg", "swing", "lift-off s", "trigger s", "joint", "peak Nm", "above s",
              "cleared", "class", "confidence", "truth", "latency s")
    for e in rec["events"]:
        if e["obstructed"] or e.get("truth_contact"):
            t.add_row(*(_cell(e[k], unit) for k, unit in TABLE_COLUMNS))
    err_console.print(t)
    if "truth" in rec:
        tr = rec["truth"]
        err_console.print(f"truth: {tr['detected']} of {tr['entanglements']} entanglements "
                          f"(raw truth > {tr['truth_nm']} Nm) detected, "
                          f"{tr['early_triggers']} early triggers, {tr['false_triggers']} "
                          f"false triggers in {tr['contact_free_swings']} contact-free swings, "
                          f"{tr['weak_contacts']} weak contact"
                          f"{'' if tr['weak_contacts'] == 1 else 's'}")


def _sweep_table(rows: list[dict[str, Any]]) -> None:
    truth_nm = rows[0]["truth_nm"] if rows else None
    t = Table("threshold Nm", "policy", "detected", "missed", "false /100 free swings",
              "early", "precision", "recall", "latency median s", "latency p95 s",
              title=f"threshold sweep (logs with truth; entangled: raw truth > {truth_nm} Nm)",
              title_justify="left")
    for r in rows:
        t.add_row(_cell(r["threshold_nm"], "nm"), r["policy"],
                  f"{r['detected']}/{r['entanglements']}", str(r["missed"]),
                  _cell(r["false_per_100"], "per100"), str(r["early_triggers"]),
                  _cell(r["precision"], "ratio"), _cell(r["recall"], "ratio"),
                  _cell(r["latency_s"]["median"], "s"), _cell(r["latency_s"]["p95"], "s"))
    err_console.print(t)


def events(
    logs: list[Path] = typer.Argument(..., metavar="LOG_OR_DIR",
                                      help="Logs, or directories of logs."),
    threshold: float = typer.Option(None, "--threshold", metavar="NM",
                                    help="Trigger threshold on the positive hip/knee τ̂ "
                                    "(default: [events] threshold_nm, else [reaction] "
                                    "tau_contact_start, 2 Nm)."),
    joints: str = typer.Option("hip,knee", "--joints", metavar="hip,knee",
                               help="The leg joints to watch (abad, hip, knee)."),
    estimates: str = typer.Option("replayed", "--estimates", metavar="replayed|logged",
                                  help="A replayed policy's τ̂ (see --preset, --reset) or the "
                                  "robot's logged one."),
    preset: str = typer.Option(None, "--preset", metavar="exact|quad-sdk",
                               help="The replay's preset, with --estimates replayed (default: "
                               "[replay] preset, exact)."),
    reset: str = typer.Option(None, "--reset", metavar="POLICY[,POLICY]",
                              help="Reset policies (default swing; the sweep: none,swing,"
                              "match)."),
    params: str = typer.Option(None, "--params", metavar="FILE|truth",
                               help="Parameter YAML for the replay, or 'truth' for the true "
                               "parameters a bench log records (logs without them are "
                               "skipped)."),
    sweep: str = typer.Option(None, "--sweep", metavar="START:STOP:STEP",
                              help="Detections and false triggers per threshold and policy."),
    out: Path = typer.Option(None, "--out", metavar="FILE.csv|FILE.json",
                             help="Write the events (CSV) or everything (JSON)."),
    save: Path = typer.Option(None, "--save", metavar="FILE.npz|DIR",
                              help=SAVE_HELP.format(kind="events")),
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
    """Label entanglement events on every leg's swings (and sweep the threshold)."""
    import csv
    import io
    import json

    from mboreplay.atomic import write_atomically
    from mboreplay.config import pick
    from mboreplay.corpus import expand, run_each
    from mboreplay.events import JOINT_KINDS, LogEvents, Prepared, prepare
    from mboreplay.events import sweep as run_sweep

    kinds = tuple(k.strip() for k in joints.split(",") if k.strip())
    if not kinds or any(k not in JOINT_KINDS for k in kinds):
        raise ConfigError(f"--joints {joints!r}: choose from {', '.join(JOINT_KINDS)}")
    cfg = STATE.config
    thr = float(pick(pick(threshold, cfg, "events", "threshold_nm"), cfg, "reaction",
                     "tau_contact_start"))
    thresholds = parse_sweep(sweep) if sweep else None
    policies = ([p.strip() for p in reset.split(",") if p.strip()] if reset
                else (["none", "swing", "match"] if thresholds else ["swing"]))
    if out is not None and out.suffix.lower() not in (".csv", ".json"):
        raise ConfigError(f"{out}: --out takes a .csv or .json file")
    ch = read_choices(profile, msg_dir, distro, allow_partial, no_cache, model, lock,
                      strict=strict)
    targets = save_targets(save, expand(logs), "events")
    options: dict[str, Any] = {
        "estimates": estimates, "policies": policies, "model": ch.model, "lock": ch.locks,
        "params": pick(params, cfg, "replay", "params"),
        "preset": pick(preset, cfg, "replay", "preset"),
        "truth_nm": float(cfg["events"]["truth_nm"])}
    records: list[dict[str, Any]] = []
    with steps("labelling", len(expand(logs))) as step:

        def one(path: Path) -> Prepared:
            log = ch.read(path)
            p = prepare(log, **options)
            found = {pol: p.events(pol, thr, kinds) for pol in p.tau}
            for pol, ev in found.items():
                records.append({"path": str(path), "policy": pol, **ev.to_dict()})
            save_result(LogEvents(str(path), found), targets.get(path), log, "events", cfg,
                        {**options, "threshold_nm": thr, "joints": list(kinds)})
            step()
            return p

        prepared, skipped = run_each(logs, logs, one)
    rows = run_sweep(prepared, thresholds, kinds) if thresholds else None
    result: dict[str, Any] = {"logs": records, "skipped": skipped}
    if rows is not None:
        result["sweep"] = rows
    if out is not None:
        if out.suffix.lower() == ".json":
            text = json.dumps(result, indent=2) + "\n"
        else:
            buf = io.StringIO()
            writer = csv.writer(buf)
            writer.writerow(["path", "policy", *EVENT_COLUMNS])
            for rec in records:
                for e in rec["events"]:
                    writer.writerow([rec["path"], rec["policy"], *("" if e[k] is None else e[k]
                                                                   for k in EVENT_COLUMNS)])
            text = buf.getvalue()
        write_atomically(out, lambda tmp: tmp.write_text(text, encoding="utf-8"))
    if as_json:
        print_json(result)
    else:
        for rec in records:
            _events_table(rec)
        if rows:
            _sweep_table(rows)
        for s in skipped:
            err_console.print(f"[yellow]skipped:[/] {s['reason']}")
    if out is not None:
        count = sum(len(rec["events"]) for rec in records)
        n_logs = len({rec["path"] for rec in records})
        runs = (f"{n_logs} log{'s' if n_logs != 1 else ''}, "
                f"polic{'ies' if len(policies) != 1 else 'y'} {', '.join(policies)}")
        what = (f"events of {runs}" + (" and the sweep" if rows is not None else "")
                if out.suffix.lower() == ".json"
                else f"{count} rows, one per swing and policy: {runs}")
        err_console.print(f"wrote {out} ({what})", markup=False)

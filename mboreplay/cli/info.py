"""`mboreplay info`: what a log holds, as mboreplay reads it."""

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
    STRICT,
    err_console,
    print_json,
    read_choices,
)
from mboreplay.ingest.containers import survey


def _topic_table(rec: dict[str, Any]) -> None:
    err_console.print(f"[bold]{rec['path']}[/]  {rec['format']}  definitions {rec['definitions']}")
    table = Table("topic", "type", "encoding", "count", "rate (Hz)", "decodes")
    for t in rec["topics"]:
        table.add_row(
            t["name"],
            t["type"],
            t.get("encoding", ""),
            str(t["count"]),
            f"{t['rate_hz']:.1f}",
            {True: "yes", False: "no", None: "-"}[t["decodes"]],
        )
    err_console.print(table)


def _table(rec: dict[str, Any]) -> None:
    err_console.print(
        f"[bold]{rec['path']}[/]  {rec['format']}  profile {rec['profile']}  "
        f"{rec['duration_s']:.3f} s  time base {rec['time_base']}"
    )
    if rec["topics"]:
        topics = Table("topic", "type", "count", "rate (Hz)", title="topics",
                       title_justify="left")
        for t in rec["topics"]:
            topics.add_row(t["name"], t["type"], str(t["count"]), f"{t['rate_hz']:.1f}")
        err_console.print(topics)
    else:  # a table (CSV, text files) has columns, not topics
        err_console.print(f"no topics: a {rec['format']} log is read by its columns")
    streams = Table("stream", "samples", "rate (Hz)", title="streams", title_justify="left")
    for name, s in rec["streams"].items():
        streams.add_row(name, str(s["count"]), f"{s['rate_hz']:.1f}")
    err_console.print(streams)
    if rec["legs"]:
        err_console.print(
            "legs: " + "  ".join(f"{k} {','.join(v)}" for k, v in rec["legs"].items())
        )
    else:
        err_console.print("joints: " + ", ".join(rec["joints"]))
    for w in rec["warnings"]:
        err_console.print(f"[yellow]warning:[/] {w}")


def info(
    logs: list[Path] = typer.Argument(..., help="Log files or rosbag2 directories."),
    profile: str = PROFILE,
    model: str = typer.Option(None, "--model", help="Robot model name or URDF, to map joints."),
    lock: list[str] = LOCK,
    msg_dir: list[Path] = MSG_DIR,
    distro: str = DISTRO,
    allow_partial: bool = ALLOW_PARTIAL,
    strict: bool = STRICT,
    no_cache: bool = NO_CACHE,
    topics: bool = typer.Option(False, "--topics", help="List the container's topics only."),
    as_json: bool = AS_JSON,
) -> None:
    """Show a log's topics, joints, legs, streams and rates."""
    ch = read_choices(profile, msg_dir, distro, allow_partial, no_cache, model, lock,
                      strict=strict)
    records = []
    for path in logs:
        if topics:
            rec = survey(path, allow_partial=ch.allow_partial, msg_dirs=ch.msg_dirs,
                         distro=ch.distro, strict=ch.strict)
            for w in rec["warnings"] if not as_json else []:
                err_console.print(f"[yellow]warning:[/] {w}")
            records.append(rec)
            if not as_json:
                _topic_table(rec)
            continue
        log = ch.read(path)
        if ch.model:
            from mboreplay.robot import model_for_log

            robot = model_for_log(ch.model, log, lock=ch.locks)
            rec = log.summary(robot.legs, robot.warnings)
        else:
            rec = log.summary()
        records.append(rec)
        if not as_json:
            _table(rec)
    if as_json:
        print_json(records[0] if len(records) == 1 else {"logs": records})

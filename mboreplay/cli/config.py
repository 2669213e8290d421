"""`mboreplay config show`: the effective configuration, as TOML on stdout, with its origins."""

from __future__ import annotations

import copy
import json
import sys
import tomllib
from pathlib import Path
from typing import Any

import typer

from mboreplay.cli.common import (
    ALLOW_PARTIAL,
    DISTRO,
    LOCK,
    MSG_DIR,
    NO_CACHE,
    PROFILE,
    STATE,
    parse_locks,
    print_json,
)


def _toml_value(value: Any) -> str:
    """A value as TOML writes it."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(v)}" for k, v in value.items()) + " }"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, str):
        return json.dumps(value)
    return repr(value)


def _file_keys(source: str | None) -> set[tuple[str, str]]:
    """(section, key) pairs the configuration file sets (it was already read and checked)."""
    if not source:
        return set()
    data = tomllib.loads(Path(source).read_text(encoding="utf-8"))
    return {(s, k) for s, values in data.items() if isinstance(values, dict) for k in values}


def render_config(cfg: dict[str, Any], flags: dict[tuple[str, str], str]) -> str:
    """TOML of `cfg` with each key's origin as a comment: default, the file, or a flag.

    `flags` maps (section, key) to the flag that set it; unset keys (None: the command
    decides) are comments.
    """
    source = cfg["source"]
    in_file = _file_keys(source)
    lines = [f"# effective configuration: defaults, then {source or 'no mboreplay.toml'},"
             " then the flags given"]
    for section, values in cfg.items():
        if not isinstance(values, dict):
            continue
        lines.append(f"\n[{section}]")
        for key, value in values.items():
            if (section, key) in flags:
                origin = f"flag {flags[(section, key)]}"
            elif (section, key) in in_file:
                origin = f"file {source}"
            else:
                origin = "default"
            lines.append(f"# {key}: unset ({origin}: the command decides)" if value is None
                         else f"{key} = {_toml_value(value)}  # {origin}")
    return "\n".join(lines) + "\n"


def config_show(
    as_json: bool = typer.Option(False, "--json", help="Print JSON instead of TOML."),
    profile: str = PROFILE,
    model: str = typer.Option(None, "--model", help="Robot model name or URDF path."),
    lock: list[str] = LOCK,
    msg_dir: list[Path] = MSG_DIR,
    distro: str = DISTRO,
    allow_partial: bool = ALLOW_PARTIAL,
    no_cache: bool = NO_CACHE,
) -> None:
    """Print the effective configuration as TOML on stdout, each value with its origin.

    Defaults, then mboreplay.toml (or --config), then the read flags given here.
    """
    cfg = copy.deepcopy(STATE.config)
    given: dict[tuple[str, str], str] = {}
    for (section, key), flag, value in (
        (("ingest", "profile"), "--profile", profile),
        (("ingest", "msg_dirs"), "--msg-dir", [str(d) for d in msg_dir] or None),
        (("ingest", "distro"), "--distro", distro),
        (("ingest", "allow_partial"), "--allow-partial", True if allow_partial else None),
        (("ingest", "cache"), "--no-cache", False if no_cache else None),
        (("model", "name"), "--model", model),
        (("model", "lock"), "--lock",
         {**cfg["model"]["lock"], **parse_locks(lock)} if lock else None),
    ):
        if value is not None:
            given[(section, key)] = flag
            cfg[section][key] = value
    if as_json:
        print_json(cfg)
        return
    sys.stdout.write(render_config(cfg, given))

"""`mboreplay config show`: the effective configuration."""

from __future__ import annotations

import json
from typing import Any

import typer

from mboreplay.cli.common import STATE, err_console, print_json


def _toml_value(value: Any) -> str:
    """A value as TOML writes it; unset keys (None) become a comment."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, dict):
        return "{ " + ", ".join(f"{k} = {_toml_value(v)}" for k, v in value.items()) + " }"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    if isinstance(value, str):
        return json.dumps(value)
    return repr(value)


def config_show(
    as_json: bool = typer.Option(False, "--json", help="Print JSON on stdout."),
) -> None:
    """Print the effective configuration (defaults, then mboreplay.toml or --config)."""
    cfg = STATE.config
    if as_json:
        print_json(cfg)
        return
    err_console.print(f"# from {cfg['source'] or 'defaults (no mboreplay.toml)'}", markup=False,
                      soft_wrap=True)
    for section, values in cfg.items():
        if not isinstance(values, dict):
            continue
        err_console.print(f"[{section}]", markup=False)
        for key, value in values.items():
            line = f"# {key}: unset (the default)" if value is None else (
                f"{key} = {_toml_value(value)}")
            err_console.print(line, markup=False, soft_wrap=True)

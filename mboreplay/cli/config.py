"""`mboreplay config show`: the effective configuration."""

from __future__ import annotations

import typer

from mboreplay.cli.common import STATE, err_console, print_json


def config_show(
    as_json: bool = typer.Option(False, "--json", help="Print JSON on stdout."),
) -> None:
    """Print the effective configuration (defaults, then mboreplay.toml or --config)."""
    cfg = STATE.config
    if as_json:
        print_json(cfg)
        return
    err_console.print(f"# from {cfg['source'] or 'defaults (no mboreplay.toml)'}")
    for section, values in cfg.items():
        if not isinstance(values, dict):
            continue
        err_console.print(f"[{section}]", markup=False)
        for key, value in values.items():
            err_console.print(f"{key} = {value!r}", markup=False)

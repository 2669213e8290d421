"""The `mboreplay` command line.

A thin layer: each command parses options, calls one library function and prints its result
(JSON on stdout; tables and progress on stderr).
"""

from __future__ import annotations

import sys
from pathlib import Path

import typer

from mboreplay import __version__
from mboreplay.cli import common
from mboreplay.cli.check import check
from mboreplay.cli.config import config_show
from mboreplay.cli.events import events
from mboreplay.cli.identify import identify
from mboreplay.cli.info import info
from mboreplay.cli.metavars import Group
from mboreplay.cli.protocol import protocol
from mboreplay.cli.regress import regress
from mboreplay.cli.replay import replay
from mboreplay.cli.report import report
from mboreplay.cli.simulate import simulate

app = typer.Typer(
    name="mboreplay",
    cls=Group,
    help="Offline log analysis and momentum-observer replay for legged robots.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
)


def _version(value: bool) -> None:
    if value:
        typer.echo(f"mboreplay {__version__}")
        raise typer.Exit


@app.callback()
def _root(
    debug: bool = typer.Option(False, "--debug", help="Show tracebacks on errors."),
    config: Path = typer.Option(
        None, "--config", help="Configuration file (default ./mboreplay.toml)."
    ),
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="Print the version."
    ),
) -> None:
    """mboreplay: ingest, identify, replay, label, check, report, regress."""
    common.STATE.debug = debug
    common.STATE.config_path = config


app.command("info")(info)
app.command("identify")(identify)
app.command("simulate")(simulate)
app.command("replay")(replay)
app.command("check")(check)
app.command("events")(events)
app.command("report")(report)
app.command("regress")(regress)
app.command("protocol")(protocol)
config_app = typer.Typer(help="Configuration.", no_args_is_help=True)
config_app.command("show")(config_show)
app.add_typer(config_app, name="config")


def main() -> None:
    """Console-script entry point: maps library errors to exit 2 and one line."""
    sys.exit(common.run(app))

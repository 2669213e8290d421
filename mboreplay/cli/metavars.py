"""Metavars for the help: what a value looks like (`NAME|FILE.toml`), not its Python type.

typer shows `<list[Path]>` and `{logs}...` where no metavar is given; `Group` fills every
parameter without one from `OPTION_METAVARS` (or the parameter's name) before it runs, so a new
option gets a readable one too. A metavar the command declares wins (`report --out DIR`,
`check --out FILE.json`): it says what that command takes.
"""

from __future__ import annotations

from typing import Any

from typer.core import TyperArgument, TyperGroup, TyperOption

#: Long option → what its value looks like.
OPTION_METAVARS = {
    "--config": "FILE.toml",
    "--profile": "NAME|FILE.toml",
    "--model": "NAME|FILE.urdf",
    "--lock": "NAME=VALUE",
    "--msg-dir": "DIR",
    "--distro": "noetic|humble|jazzy",
    "--params": "FILE.yaml|truth",
    "--preset": "exact|quad-sdk",
    "--reset": "POLICY[,POLICY]",
    "--gain": "K[,K,K]",
    "--window-ms": "MS",
    "--phases": "plan|measured|inferred",
    "--signs": "S[,S,S]",
    "--out": "FILE",
    "--urdf-out": "FILE.urdf",
    "--controller": "NAME",
    "--duration": "S",
    "--seed": "N",
    "--truth-seed": "N",
    "--speed": "M/S",
    "--period": "S",
    "--method": "NAME|all",
    "--validate": "LOG",
    "--holdout": "F",
    "--friction": "MODEL",
    "--gamma": "G",
    "--filter": "butter|savgol",
    "--cutoff": "HZ",
    "--window": "S",
    "--decimate": "HZ",
    "--v-min": "RAD/S",
    "--solver": "CLARABEL|SCS",
}


def _metavar(param: TyperOption | TyperArgument) -> str:
    if isinstance(param, TyperOption):
        longest = max(param.opts, key=len)
        return OPTION_METAVARS.get(longest, longest.lstrip("-").upper().replace("-", "_"))
    name = (param.name or "value").upper()
    return name.removesuffix("S") if param.nargs == -1 else name


class ReadableArgument(TyperArgument):
    """A positional argument shown as `LOG...` in the usage and help, without its Python type."""

    def display_type_rich(self, ctx: Any) -> str | None:
        """No `<list[Path]>`: the metavar says what it is."""
        return None

    def _usage_display_name(self) -> str:
        name = self.display_name_raw
        name = name if self.required else f"[{name}]"
        return name + ("..." if self.nargs != 1 else "")

    def _rich_display_name(self) -> str:
        return self._usage_display_name()


def fill_metavars(command: Any) -> None:
    """Give every parameter without a metavar one (sub-commands too).

    `command` is typer's click command or group (typer vendors click: no `click` types here).
    """
    for sub in getattr(command, "commands", {}).values():
        fill_metavars(sub)
    for param in command.params:
        if getattr(param, "is_flag", False) or not isinstance(param, (TyperOption, TyperArgument)):
            continue
        if param.metavar is None:
            param.metavar = _metavar(param)
        if type(param) is TyperArgument:
            param.__class__ = ReadableArgument


def fill_short_help(command: Any) -> None:
    """Give every sub-command its whole first sentence as the command list's line.

    click cuts a command's help to 45 characters and "..." in its parent's list; a short help
    of its own is shown whole (and wrapped).
    """
    for sub in getattr(command, "commands", {}).values():
        fill_short_help(sub)
        if not sub.short_help and sub.help:
            first = sub.help.strip().split("\n\n")[0]
            sub.short_help = " ".join(first.split())


class Group(TyperGroup):
    """The app's click group: fills the metavars and command-list lines before it runs."""

    def main(self, *args: Any, **kwargs: Any) -> Any:
        """Fill the metavars and short helps (every command is registered by now), then run."""
        fill_metavars(self)
        fill_short_help(self)
        return super().main(*args, **kwargs)

"""What every command shares: the error policy, JSON output, the stderr console, progress."""

from __future__ import annotations

import json
import signal
import sys
import threading
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import typer
from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from mboreplay.errors import MboreplayError

if TYPE_CHECKING:
    from collections.abc import Iterator

    from mboreplay.ingest.assemble import Progress as ProgressFn
    from mboreplay.log import JointLog

#: Files larger than this get a progress bar while they are decoded.
PROGRESS_BYTES = 20_000_000


@dataclass
class _State:
    debug: bool = False
    config_path: Path | None = None
    _loaded: tuple[tuple[Path | None, Path], dict[str, Any]] | None = None

    @property
    def config(self) -> dict[str, Any]:
        """The effective configuration (defaults, then the file), read once per command.

        Keyed by the --config path and the working directory (where mboreplay.toml is looked
        for), so a changed either reads it again.
        """
        from mboreplay.config import load_config

        key = (self.config_path, Path.cwd())
        if self._loaded is None or self._loaded[0] != key:
            self._loaded = (key, load_config(self.config_path))
        return self._loaded[1]


STATE = _State()
#: On a terminal, its width; piped or redirected, no width limit (nothing cut at 80 columns).
err_console = (Console(stderr=True) if sys.stderr.isatty()
               else Console(stderr=True, width=10_000, soft_wrap=True))


def run(app: typer.Typer) -> int:
    """Run the app; a MboreplayError becomes one line on stderr and exit code 2.

    Usage errors are the parser's own (exit 2 as well). `--debug`, anywhere on the command
    line, lets the traceback through.
    """
    args = sys.argv[1:]
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _terminated)
    if "--debug" in args:
        STATE.debug = True
        args = ["--debug", *(a for a in args if a != "--debug")]
        import logging  # the library's notes on costly fallbacks (e.g. MCAP definitions)

        logging.basicConfig(level=logging.INFO, format="mboreplay: debug: %(message)s")
    try:
        app(args=args)
    except MboreplayError as err:
        if STATE.debug:
            raise
        print(f"mboreplay: error: {' '.join(str(err).split())}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("mboreplay: interrupted", file=sys.stderr)
        return 130
    except Terminated:
        print("mboreplay: terminated", file=sys.stderr)
        return 128 + signal.SIGTERM
    return 0


class Terminated(BaseException):
    """SIGTERM, from `kill`, `timeout` or a scheduler: unwinds the command like Ctrl-C.

    A half-written output is then dropped (`LogWriter.abort`, the atomic writers) instead of
    left behind as a `.tmp-*` file.
    """


def _terminated(signum: int, frame: object) -> None:
    raise Terminated


def _default(obj: Any) -> Any:
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def print_json(obj: Any) -> None:
    """One JSON object on stdout."""
    sys.stdout.write(json.dumps(obj, indent=2, default=_default) + "\n")


@contextmanager
def progress_for(path: Path, what: str) -> Iterator[ProgressFn | None]:
    """A progress callback drawing a bar on stderr for large files, else None."""
    try:
        size = (
            path.stat().st_size
            if path.is_file()
            else sum(p.stat().st_size for p in path.iterdir() if p.is_file())
        )
    except OSError:
        size = 0
    if size < PROGRESS_BYTES:
        yield None
        return
    bar = Progress(
        TextColumn(f"{what} {path.name}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=err_console,
        transient=True,
    )
    with bar:
        task = bar.add_task(what, total=None)

        def update(done: int, total: int | None) -> None:
            bar.update(task, completed=done, total=total)

        yield update


@dataclass
class ReadChoices:
    """How to read logs and load the model: the flags, layered over the configuration."""

    profile: str | None
    msg_dirs: list[Path]
    distro: str | None
    allow_partial: bool
    use_cache: bool
    model: str | None
    locks: dict[str, float]
    strict: bool = False

    def read(self, path: Path) -> JointLog:
        """Ingest one log with these choices, with a progress bar on stderr if it is large."""
        from mboreplay.ingest import ingest

        with progress_for(path, "reading") as progress:
            return ingest(path, self.profile, allow_partial=self.allow_partial,
                          msg_dirs=self.msg_dirs, distro=self.distro, use_cache=self.use_cache,
                          progress=progress, strict=self.strict)


# The read options every command that reads logs declares (typer takes one OptionInfo per
# parameter; sharing them keeps the flags and their help the same everywhere).
PROFILE = typer.Option(None, "--profile", help="quad-sdk, joint-state, csv or FILE.toml.")
LOCK = typer.Option([], "--lock", help="NAME=VALUE for a model joint the log lacks.")
MSG_DIR = typer.Option([], "--msg-dir", help="Extra .msg definitions.")
DISTRO = typer.Option(None, "--distro", help="Fallback type store: noetic, humble, jazzy.")
ALLOW_PARTIAL = typer.Option(False, "--allow-partial", help="Read a cut-off log.")
STRICT = typer.Option(False, "--strict", help="Refuse a log with damaged parts (exit 2).")
NO_CACHE = typer.Option(False, "--no-cache", help="Decode again; ignore the cache.")
AS_JSON = typer.Option(False, "--json", help="Print JSON on stdout.")


def read_choices(
    profile: str | None,
    msg_dir: list[Path],
    distro: str | None,
    allow_partial: bool,
    no_cache: bool,
    model: str | None,
    lock: list[str],
    *,
    strict: bool = False,
) -> ReadChoices:
    """The shared read options of every command that reads logs (each flag overrides a key)."""
    from mboreplay.config import pick

    cfg = STATE.config
    return ReadChoices(
        profile=pick(profile, cfg, "ingest", "profile"),
        msg_dirs=[Path(d) for d in pick(msg_dir, cfg, "ingest", "msg_dirs")],
        distro=pick(distro, cfg, "ingest", "distro"),
        allow_partial=allow_partial or cfg["ingest"]["allow_partial"],
        use_cache=not (no_cache or not cfg["ingest"]["cache"]),
        model=pick(model, cfg, "model", "name"),
        locks={**cfg["model"]["lock"], **parse_locks(lock)},
        strict=strict or cfg["ingest"]["strict"],
    )


def with_flags(cfg: dict[str, Any], ch: ReadChoices,
               replay: dict[str, Any] | None = None) -> dict[str, Any]:
    """The effective configuration: `cfg` with the read flags (and replay keys) applied.

    What a page or result records as "the configuration" must be what ran, flags included
    (`report --params FILE` shows that FILE under [replay] params, not the default None).
    """
    import copy

    out = copy.deepcopy(cfg)
    out["ingest"].update(profile=ch.profile, msg_dirs=[str(d) for d in ch.msg_dirs],
                         distro=ch.distro, allow_partial=ch.allow_partial, strict=ch.strict,
                         cache=ch.use_cache)
    out["model"].update(name=ch.model, lock=dict(ch.locks))
    out["replay"].update({k: v for k, v in (replay or {}).items() if k in out["replay"]})
    return out


def parse_locks(values: list[str]) -> dict[str, float]:
    """`name=value` pairs from repeated --lock options."""
    from mboreplay.errors import ConfigError

    locks = {}
    for item in values:
        name, sep, value = item.partition("=")
        try:
            locks[name.strip()] = float(value)
        except ValueError:
            sep = ""
        if not sep or not name.strip():
            raise ConfigError(f"--lock {item!r}: expected NAME=VALUE with VALUE in rad or m")
    return locks

"""Progress on stderr for work that can take more than a couple of seconds.

Drawn only when stderr is a terminal (rich, transient); piped or redirected, nothing is
written, so logs and test output hold only the result.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager

from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from mboreplay.cli.common import err_console

Update = Callable[[int, int], None]


@contextmanager
def bar(what: str) -> Iterator[Update | None]:
    """A bar for `what` (update(done, total)) on a terminal; None when stderr is not one."""
    if not err_console.is_terminal:
        yield None
        return
    shown = Progress(TextColumn(what), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
                     console=err_console, transient=True)
    with shown:
        task = shown.add_task(what, total=None)

        def update(done: int, total: int) -> None:
            shown.update(task, completed=done, total=total)

        yield update


@contextmanager
def status(what: str) -> Iterator[None]:
    """A spinner with `what` for work without a count, on a terminal only."""
    if not err_console.is_terminal:
        yield
        return
    with err_console.status(what):
        yield


@contextmanager
def steps(what: str, total: int) -> Iterator[Callable[[], None]]:
    """A bar over `total` items (logs) on a terminal; call the step function after each."""
    with bar(what) as update:
        done = 0

        def step() -> None:
            nonlocal done
            done += 1
            if update is not None:
                update(done, total)

        yield step

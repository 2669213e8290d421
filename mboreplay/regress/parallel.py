"""Running the per-log task over a corpus: in this process, a process pool, or a Dask cluster.

Each task is one log (`stages.summarise_path`). `workers=1` runs them here, one after the
other; `workers=N` in a pool of N processes reused across the logs (forked on Linux after the
stages' modules are imported, so a worker costs a fork, not an interpreter start), each limited
to one BLAS thread so N workers use N cores; `scheduler="tcp://HOST:PORT"` submits them
to an existing dask.distributed cluster (the optional `dask` extra; the logs must be at the same
path on its workers, and each worker uses its own ingest cache). A log that fails with a
project error (corrupt, unreadable) fails alone: its outcome holds the error and the others
run. An unexpected exception in a task (a bug) is reported the same way, as an internal error,
unless `debug`, where it is raised.
"""

from __future__ import annotations

import multiprocessing
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mboreplay.errors import MboreplayError
from mboreplay.regress.stages import Stages, summarise_path

if TYPE_CHECKING:
    from collections.abc import Callable, Sequence
    from concurrent.futures import Future

#: How long to wait for a Dask scheduler to answer.
CONNECT_TIMEOUT_S = 10


class SchedulerError(MboreplayError):
    """The Dask scheduler cannot be used: not installed, unreachable or a bad address."""


@dataclass
class Outcome:
    """One log's result: its summary, or the error that stopped it."""

    log: str  # the path as the corpus names it (the baseline's key)
    summary: dict[str, Any] | None
    error: str | None


def run_tasks(logs: Sequence[Path], stages: Stages, *, workers: int = 1,
              scheduler: str | None = None, done: Callable[[], None] | None = None,
              debug: bool = False, names: Sequence[str] | None = None) -> list[Outcome]:
    """The outcome of every log, in the order of `logs`; `done()` after each finishes.

    `names` are the outcomes' keys (default: the paths as given).
    """
    names = list(names) if names is not None else [p.as_posix() for p in logs]
    tasks = [str(p.absolute()) for p in logs]
    def finished(_i: int, _result: Result) -> None:
        if done is not None:
            done()

    raw = map_tasks(partial(_summarise, stages=stages), tasks, workers=workers,
                    scheduler=scheduler, done=finished, debug=debug, order=largest_first(tasks))
    return [Outcome(name, summary, error) for name, (summary, error) in zip(names, raw,
                                                                              strict=True)]


Result = tuple[dict[str, Any] | None, str | None]


def _summarise(task: str, stages: Stages) -> Result:
    return summarise_path(task, stages)


def map_tasks(fn: Callable[[Any], Result], tasks: Sequence[Any], *, workers: int = 1,
              scheduler: str | None = None, done: Callable[[int, Result], None] | None = None,
              debug: bool = False, order: Sequence[int] | None = None,
              modules: Sequence[str] = ()) -> list[Result]:
    """`fn(task)` for every task, in the order of `tasks`: here, in a pool, or on Dask.

    `fn` returns (summary, error) and must be picklable (a module-level function or a
    partial of one). `order` is the order to start them in (default: as given); `done(i,
    result)` is called as each finishes; `modules` are imported before the pool forks.
    """
    start = list(order) if order is not None else list(range(len(tasks)))
    if scheduler is not None:
        return _on_dask(scheduler, fn, tasks, start, done, debug)
    if workers > 1 and len(tasks) > 1:
        return _in_pool(min(workers, len(tasks)), fn, tasks, start, done, debug, modules)
    out: list[Result] = [(None, "not run")] * len(tasks)
    for i in start:
        out[i] = _guarded(partial(fn, tasks[i]), debug)
        if done is not None:
            done(i, out[i])
    return out


def _guarded(call: Callable[[], Result], debug: bool) -> Result:
    """The task's result; an unexpected exception becomes an internal error (raised if debug)."""
    try:
        return call()
    except Exception as err:
        if debug:
            raise
        return None, f"internal error ({type(err).__name__}: {err}); --debug shows the traceback"


def largest_first(tasks: Sequence[str]) -> list[int]:
    """The tasks' indices, largest log first.

    The longest tasks start first, so the last to finish is a short one and the workers end
    together (a log's size in bytes stands for its work).
    """
    from mboreplay.cache import files_of

    def size(path: str) -> int:
        try:
            return sum(f.stat().st_size for f in files_of(Path(path)))
        except OSError:
            return 0

    sizes = [size(t) for t in tasks]
    return sorted(range(len(tasks)), key=lambda i: -sizes[i])


def _one_thread() -> None:
    """Pool initializer: one BLAS thread per worker process (N workers, N cores)."""
    from threadpoolctl import threadpool_limits

    threadpool_limits(1)


def _in_pool(workers: int, fn: Callable[[Any], Result], tasks: Sequence[Any],
             start: Sequence[int], done: Callable[[int, Result], None] | None, debug: bool,
             modules: Sequence[str]) -> list[Result]:
    from concurrent.futures import ProcessPoolExecutor, as_completed

    context = _pool_context(modules)
    out: list[Result | None] = [None] * len(tasks)
    with ProcessPoolExecutor(workers, mp_context=context, initializer=_one_thread) as pool:
        futures: dict[Future[Result], int] = {pool.submit(fn, tasks[i]): i for i in start}
        for fut in as_completed(futures):
            i = futures[fut]
            result = _guarded(fut.result, debug)
            out[i] = result
            if done is not None:
                done(i, result)
    return [r if r is not None else (None, "not run") for r in out]


#: What every task imports: loaded before the pool forks, so a worker starts with them.
TASK_MODULES = ("mboreplay.ingest", "mboreplay.replay", "mboreplay.events", "mboreplay.check",
                "mboreplay.robot", "mboreplay.dynamics", "mboreplay.plausibility",
                "mboreplay.params", "numpy.ma")  # numpy.ma: np.median's NaN check


def _pool_context(modules: Sequence[str] = ()) -> multiprocessing.context.BaseContext:
    """The pool's start method: fork on Linux, with the task's modules imported first.

    A worker then costs a fork, not an interpreter start and its imports. Elsewhere the
    platform's default (spawn on macOS and Windows, where fork is unsafe or absent).
    """
    import importlib
    import sys

    if sys.platform.startswith("linux"):
        for name in (*TASK_MODULES, *modules):
            importlib.import_module(name)
        return multiprocessing.get_context("fork")
    return multiprocessing.get_context()


def _on_dask(address: str, fn: Callable[[Any], Result], tasks: Sequence[Any],
             start: Sequence[int], done: Callable[[int, Result], None] | None,
             debug: bool) -> list[Result]:
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise SchedulerError(f"--scheduler {address}: Dask is not installed; pip install "
                             "'mboreplay[dask]' (dask and distributed)") from None
    try:
        client = Client(address, timeout=CONNECT_TIMEOUT_S)
    except (OSError, TimeoutError, ValueError, TypeError) as err:
        raise SchedulerError(f"--scheduler {address}: no Dask scheduler answers there "
                             f"({type(err).__name__}: {err})") from None
    out: list[Result | None] = [None] * len(tasks)
    with client:
        futures = {client.submit(fn, tasks[i], pure=False): i for i in start}
        for fut in as_completed(list(futures)):
            i = futures[fut]
            result = _guarded(fut.result, debug)
            out[i] = result
            if done is not None:
                done(i, result)
    return [r if r is not None else (None, "not run") for r in out]

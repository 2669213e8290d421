"""A corpus of logs: the log files and rosbag2 directories named by paths, in a stable order.

Commands that take LOG_OR_DIR... expand each directory that is not itself a rosbag2 bag (no
metadata.yaml) into the logs it holds, recursively: `.bag`, `.mcap` and `.csv` files and
rosbag2 directories, sorted by path.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from pathlib import Path
from typing import TypeVar

from mboreplay.errors import LogFormatError, MboreplayError

T = TypeVar("T")

LOG_SUFFIXES = (".bag", ".mcap", ".csv")


def expand(paths: Iterable[str | Path]) -> list[Path]:
    """The logs under `paths` (files as given; directories expanded); an error if none."""
    out: list[Path] = []
    for raw in paths:
        path = Path(raw)
        if not path.exists():
            raise LogFormatError(f"{path}: no such file or directory")
        if path.is_file() or (path / "metadata.yaml").is_file():
            out.append(path)
            continue
        found = sorted(_logs_in(path))
        if not found:
            raise LogFormatError(f"{path}: a directory with no logs ({', '.join(LOG_SUFFIXES)} "
                                 "files or rosbag2 directories)")
        out += found
    return list(dict.fromkeys(out))


def run_each(paths: Iterable[str | Path], named: Iterable[str | Path],
             work: Callable[[Path], T]) -> tuple[list[T], list[dict[str, str]]]:
    """`work` on every log of `paths`, with the logs it had to skip.

    A log found in a directory that fails with a project error is skipped and listed (path and
    reason); a log named on its own fails the run, and so does a corpus where every log was
    skipped (nothing usable is bad input, exit 2, as for `report` and `regress`).
    """
    given = {Path(p) for p in named}
    done: list[T] = []
    skipped: list[dict[str, str]] = []
    for path in expand(paths):
        try:
            done.append(work(path))
        except MboreplayError as err:
            if path in given:
                raise
            skipped.append({"path": str(path), "reason": str(err)})
    if not done and skipped:
        first = " ".join(skipped[0]["reason"].split())
        more = f" (and {len(skipped) - 1} more)" if len(skipped) > 1 else ""
        raise LogFormatError(f"no usable log among {len(skipped)}: {first}{more}")
    return done, skipped


def _logs_in(directory: Path) -> Iterable[Path]:
    for entry in sorted(directory.iterdir()):
        if entry.name.startswith("."):
            continue
        if entry.is_dir():
            if (entry / "metadata.yaml").is_file():
                yield entry
            else:
                yield from _logs_in(entry)
        elif entry.suffix.lower() in LOG_SUFFIXES:
            yield entry

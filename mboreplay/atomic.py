"""Atomic output: write to a temporary file beside the target, then rename it into place.

A crash or a failed check never leaves a half-written output (DESIGN.md "Conventions"). The
output gets the mode a plain `open()` would give it (0666 less the umask), not mkstemp's 0600.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable
from pathlib import Path

from mboreplay.errors import ConfigError


def umask_mode(mode: int = 0o666) -> int:
    """`mode` less the process's umask (read by setting and restoring it)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mode & ~mask


def check_output_dir(path: str | Path | None, option: str = "--out") -> None:
    """Refuse an output path whose directory does not exist (a typo would create one silently).

    Raises ConfigError naming the option, the path and the missing directory.
    """
    if path is None:
        return
    parent = Path(path).absolute().parent
    if not parent.is_dir():
        raise ConfigError(f"{option} {path}: the directory {parent} does not exist; create it"
                          " first")


def write_atomically(path: str | Path, write: Callable[[Path], object]) -> Path:
    """Run `write(tmp)` on a temporary file beside `path`, then rename it onto `path`.

    If `write` raises (including a verification it does on the temporary file), the
    temporary file is removed and `path` is left as it was.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    tmp = Path(name)
    try:
        write(tmp)
        if tmp.is_file():
            tmp.chmod(umask_mode())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return path

"""Run a command with stderr on a pseudo-terminal, as a person at a terminal would see it."""

from __future__ import annotations

import os
import pty
import subprocess
from collections.abc import Mapping, Sequence
from pathlib import Path


def stderr_on_terminal(cmd: Sequence[str], env: Mapping[str, str], cwd: Path,
                       timeout_s: float = 300) -> tuple[int, bytes]:
    """The exit code and everything written to stderr, which is a terminal (stdout is not)."""
    master, slave = pty.openpty()
    proc = subprocess.Popen(list(cmd), stdout=subprocess.DEVNULL, stderr=slave,
                            env={**env, "TERM": "xterm"}, cwd=cwd)
    os.close(slave)
    seen = b""
    while True:
        try:
            chunk = os.read(master, 4096)
        except OSError:  # the child closed the terminal
            break
        if not chunk:
            break
        seen += chunk
    os.close(master)
    return proc.wait(timeout=timeout_s), seen

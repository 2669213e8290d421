"""The versions of the software that made an artefact, for its provenance.

A recorded log says which physics engine and numerics wrote it, and a report which numerics
computed and drew it, so that a test (or a reader) can tell a change of the data from a
change of the tools.
"""

from __future__ import annotations

import platform
from importlib import metadata

from mboreplay import __version__

#: What the bench's logs record: the engine that integrates the physics, the numerics of
#: the controllers and sensors, and the writer.
SIM_PACKAGES = ("mujoco", "numpy")
#: What a report records: the numerics of the replay, its dynamics, and the plotting.
REPORT_PACKAGES = ("numpy", "scipy", "pin", "matplotlib")


def software(packages: tuple[str, ...]) -> dict[str, str]:
    """{"mboreplay": …, "python": …, package: version…} of the installed distributions."""
    out = {"mboreplay": __version__, "python": platform.python_version()}
    for name in packages:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "not installed"
    return out


def describe(versions: dict[str, str]) -> str:
    """One line: "mboreplay 0.1.0, python 3.11.7, mujoco 4.0.1, …"."""
    return ", ".join(f"{k} {v}" for k, v in versions.items())

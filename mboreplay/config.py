"""Configuration: defaults, then `mboreplay.toml` (or `--config FILE`), then command-line flags.

Each flag overrides exactly one key.
"""

from __future__ import annotations

import copy
import tomllib
from pathlib import Path
from typing import Any

from mboreplay.errors import ConfigError

DEFAULTS: dict[str, dict[str, Any]] = {
    "ingest": {
        "profile": None,  # auto-detect
        "msg_dirs": [],
        "distro": None,  # noetic for ROS 1 logs, humble for ROS 2
        "allow_partial": False,
        "cache": True,
    },
    "model": {
        "name": None,
        "lock": {},  # joint name -> value (rad or m)
    },
}
FILENAME = "mboreplay.toml"


def load_config(path: str | Path | None = None, cwd: Path | None = None) -> dict[str, Any]:
    """The effective configuration: defaults, then the file (given, or ./mboreplay.toml)."""
    cfg = copy.deepcopy(DEFAULTS)
    if path is None:
        candidate = (cwd or Path.cwd()) / FILENAME
        path = candidate if candidate.is_file() else None
    elif not Path(path).is_file():
        raise ConfigError(f"{path}: configuration file not found")
    if path is None:
        cfg["source"] = None
        return cfg
    try:
        data = tomllib.loads(Path(path).read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{path}: invalid TOML ({err})") from None
    for section, values in data.items():
        if section not in DEFAULTS or not isinstance(values, dict):
            raise ConfigError(f"{path}: unknown section [{section}]; known: {', '.join(DEFAULTS)}")
        for key, value in values.items():
            if key not in DEFAULTS[section]:
                known = ", ".join(DEFAULTS[section])
                raise ConfigError(f"{path}: unknown key {section}.{key}; known: {known}")
            cfg[section][key] = value
    cfg["source"] = str(path)
    return cfg


def pick(flag: Any, cfg: dict[str, Any], section: str, key: str) -> Any:
    """A flag's value when it was given (not None, not empty), else the configured one."""
    if flag is None or (isinstance(flag, (list, tuple)) and not flag):
        return cfg[section][key]
    return flag

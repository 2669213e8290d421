"""Configuration: defaults, then `mboreplay.toml` (or `--config FILE`), then command-line flags.

Each flag overrides exactly one key. Every key's value is checked when the file is read: an
unknown section or key, or a value of the wrong type, is a ConfigError that names the file,
the key and what was found.
"""

from __future__ import annotations

import copy
import math
import tomllib
from collections.abc import Callable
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
    "replay": {
        "preset": "exact",
        "reset": None,  # reset policies; None: all three for legged robots
        "gain": None,  # K_O, 1/s: one value, one per leg joint, one per joint; None: 25
        "window_ms": None,  # swing re-zeroing window; None: 30 ms
        "phases": None,  # plan, measured or inferred; None: the best the log has
        "params": None,  # parameter YAML or "truth"; None: the model's own
    },
    "identify": {
        "method": "geometric",
        "gamma": None,  # None: the discrepancy rule
        "holdout": 0.0,
        "friction": "coulomb-viscous",
        "armature": True,
    },
}
FILENAME = "mboreplay.toml"


class _MismatchError(Exception):
    """A value does not fit its key; the message says what was expected."""


def _is_number(value: Any) -> bool:
    """A finite int or float (TOML's nan and inf are no setting's value)."""
    return (isinstance(value, (int, float)) and not isinstance(value, bool)
            and math.isfinite(value))


def _string(value: Any) -> str:
    if not isinstance(value, str):
        raise _MismatchError("a string")
    return value


def _boolean(value: Any) -> bool:
    if not isinstance(value, bool):
        raise _MismatchError("true or false")
    return value


def _strings(value: Any) -> list[str]:
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise _MismatchError("a list of strings")
    return value


def _numbers_by_name(value: Any) -> dict[str, float]:
    if not isinstance(value, dict) or not all(_is_number(v) for v in value.values()):
        raise _MismatchError("a table of NAME = number")
    return {k: float(v) for k, v in value.items()}


def _number(low: float, high: float | None = None) -> Callable[[Any], Any]:
    """A check for a number in [low, high)."""
    what = f"a number at least {low:g}" + ("" if high is None else f" and below {high:g}")

    def check(value: Any) -> float:
        if not _is_number(value) or value < low or (high is not None and value >= high):
            raise _MismatchError(what)
        return float(value)

    return check


def _gain(value: Any) -> float | list[float] | dict[str, float]:
    what = "a positive number, a list of them, or a table of joint = number"
    if _is_number(value):
        items = [value]
    elif isinstance(value, list) and value:
        items = value
    elif isinstance(value, dict) and value:
        items = list(value.values())
    else:
        raise _MismatchError(what)
    if not all(_is_number(v) and v > 0 for v in items):
        raise _MismatchError(what)
    if isinstance(value, dict):
        return {k: float(v) for k, v in value.items()}
    return float(value) if _is_number(value) else [float(v) for v in value]


def _choice(known: Callable[[], tuple[str, ...]]) -> Callable[[Any], Any]:
    """A check for one of the strings `known()` returns (imported when a value is checked)."""

    def check(value: Any) -> str:
        names = known()
        if not isinstance(value, str) or value not in names:
            raise _MismatchError(f"one of {', '.join(names)}")
        return value

    return check


def _presets() -> tuple[str, ...]:
    from mboreplay.observer import PRESETS

    return PRESETS


def _phase_sources() -> tuple[str, ...]:
    from mboreplay.phases import SOURCES

    return SOURCES


def _methods() -> tuple[str, ...]:
    from identification.options import METHODS

    return (*METHODS, "all")


def _friction_models() -> tuple[str, ...]:
    from identification.options import FRICTION_MODELS

    return FRICTION_MODELS


def _reset(value: Any) -> list[str]:
    from mboreplay.observer import POLICIES

    what = f"a list of (or comma-separated) policies from {', '.join(POLICIES)}"
    if isinstance(value, str):
        value = [p.strip() for p in value.split(",") if p.strip()]
    if not isinstance(value, list) or not value or not all(p in POLICIES for p in value):
        raise _MismatchError(what)
    return value


CHECKS: dict[str, dict[str, Callable[[Any], Any]]] = {
    "ingest": {
        "profile": _string,
        "msg_dirs": _strings,
        "distro": _string,
        "allow_partial": _boolean,
        "cache": _boolean,
    },
    "model": {"name": _string, "lock": _numbers_by_name},
    "replay": {
        "preset": _choice(_presets),
        "reset": _reset,
        "gain": _gain,
        "window_ms": _number(0.0),
        "phases": _choice(_phase_sources),
        "params": _string,
    },
    "identify": {
        "method": _choice(_methods),
        "gamma": _number(0.0),
        "holdout": _number(0.0, 1.0),
        "friction": _choice(_friction_models),
        "armature": _boolean,
    },
}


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
            try:
                cfg[section][key] = CHECKS[section][key](value)
            except _MismatchError as bad:
                raise ConfigError(
                    f"{path}: {section}.{key}: expected {bad}, found {value!r}"
                ) from None
    cfg["source"] = str(path)
    return cfg


def pick(flag: Any, cfg: dict[str, Any], section: str, key: str) -> Any:
    """A flag's value when it was given (not None, not empty), else the configured one."""
    if flag is None or (isinstance(flag, (list, tuple)) and not flag):
        return cfg[section][key]
    return flag

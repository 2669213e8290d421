"""Configuration: defaults, then `mboreplay.toml` (or `--config FILE`), then command-line flags.

Each flag overrides exactly one key. Every key's value is checked when the file is read: an
unknown section or key, or a value of the wrong type, is a ConfigError that names the file,
the key and what was found.

The sections `ingest`, `model`, `replay`, `reaction`, `events` and `regress` are mboreplay's
own. A package built on mboreplay adds its section with `register_section` when it is imported,
and names that module under the entry-point group `mboreplay.config` (identification's
`[identify]`, in pyproject.toml). A file with a section not yet registered loads the group's
plugins first: mboreplay discovers the packages that use it without ever naming them.
`MismatchError`, `check_bool`, `check_number` and `check_choice` are the building blocks of a
section's checks.
"""

from __future__ import annotations

import copy
import math
import tomllib
from collections.abc import Callable, Mapping
from importlib.metadata import entry_points
from pathlib import Path
from typing import Any

from mboreplay.errors import ConfigError

#: Section → key → default, in the order `config show` lists them (see `register_section`).
DEFAULTS: dict[str, dict[str, Any]] = {
    "ingest": {
        "profile": None,  # auto-detect
        "msg_dirs": [],
        "distro": None,  # noetic for ROS 1 logs, humble for ROS 2
        "allow_partial": False,
        "strict": False,  # a log with damaged parts skipped is an error, not a warning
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
    "reaction": {  # the underbrush swing controller's parameters (DOMAIN.md §4)
        "retract_vel": 15.0,  # rad/s
        "tau_push": 2.0,  # Nm
        "tau_contact_start": 2.0,  # Nm
        "tau_contact_end": 2.0,  # Nm
        "min_switch": 0.1,  # s
        "t_down": 0.135,  # s
        "t_up": 0.04,  # s
    },
    "events": {
        "threshold_nm": None,  # trigger threshold on the hip/knee τ̂; None: tau_contact_start
        # a swing is entangled when its raw hip/knee obstacle torque (the bench's truth,
        # obstruction-positive) exceeds this; the one truth of every policy and threshold
        # (why 1 Nm: mboreplay.events.TRUTH_NM)
        "truth_nm": 1.0,
    },
    # What `regress` compares and how closely (README "Regression testing"). The replay is
    # deterministic: the same log and configuration give the same numbers on one machine, so
    # the tolerances only absorb what differs across machines (BLAS, libm, SIMD: ~1e-12
    # relative, ~1e-9 after the observer's scans over thousands of samples) and the
    # baseline's 10 significant digits (5e-10 relative); a parameter change a user makes
    # moves τ̂ by mNm or more and a decision by whole control ticks (2 ms).
    "regress": {
        "quantiles": [0.05, 0.5, 0.95],  # of τ̂ per joint and phase
        # events' triggers and retractions' starts and ends match within this; every grid
        # is 2 ms or coarser, so a move by one tick is a change and round-off is not
        "time_s": 0.001,
        # events round peaks to 1 µNm, and one round-off can flip that last digit
        "peak_abs_nm": 1e-5,
        "peak_rel": 1e-6,
        "tau_abs_nm": 1e-6,  # τ̂ quantiles: far above round-off, far below any change
        "tau_rel": 1e-6,
    },
}
FILENAME = "mboreplay.toml"


Check = Callable[[Any], Any]


class MismatchError(Exception):
    """A value does not fit its key; the message says what was expected.

    A check raises it; `load_config` turns it into a ConfigError naming the file and the key.
    """


def _is_number(value: Any) -> bool:
    """A finite int or float (TOML's nan and inf are no setting's value)."""
    return (isinstance(value, (int, float)) and not isinstance(value, bool)
            and math.isfinite(value))


def _string(value: Any) -> str:
    if not isinstance(value, str):
        raise MismatchError("a string")
    return value


def check_bool(value: Any) -> bool:
    """A check for true or false."""
    if not isinstance(value, bool):
        raise MismatchError("true or false")
    return value


def _strings(value: Any) -> list[str]:
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise MismatchError("a list of strings")
    return value


def _numbers_by_name(value: Any) -> dict[str, float]:
    if not isinstance(value, dict) or not all(_is_number(v) for v in value.values()):
        raise MismatchError("a table of NAME = number")
    return {k: float(v) for k, v in value.items()}


def check_number(low: float, high: float | None = None, *, above: bool = False) -> Check:
    """A check for a finite number in [low, high) (in (low, high) when `above`)."""
    what = (f"a number above {low:g}" if above else f"a number at least {low:g}") + (
        "" if high is None else f" and below {high:g}")

    def check(value: Any) -> float:
        if (not _is_number(value) or value < low or (above and value == low)
                or (high is not None and value >= high)):
            raise MismatchError(what)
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
        raise MismatchError(what)
    if not all(_is_number(v) and v > 0 for v in items):
        raise MismatchError(what)
    if isinstance(value, dict):
        return {k: float(v) for k, v in value.items()}
    return float(value) if _is_number(value) else [float(v) for v in value]


def check_choice(known: tuple[str, ...] | Callable[[], tuple[str, ...]]) -> Check:
    """A check for one of the strings `known` (or `known()`: imported when a value is checked)."""

    def check(value: Any) -> str:
        names = known if isinstance(known, tuple) else known()
        if not isinstance(value, str) or value not in names:
            raise MismatchError(f"one of {', '.join(names)}")
        return value

    return check


def _presets() -> tuple[str, ...]:
    from mboreplay.observer import PRESETS

    return PRESETS


def _phase_sources() -> tuple[str, ...]:
    from mboreplay.phases import SOURCES

    return SOURCES


def _reset(value: Any) -> list[str]:
    from mboreplay.observer import POLICIES

    what = f"a list of (or comma-separated) policies from {', '.join(POLICIES)}"
    if isinstance(value, str):
        value = [p.strip() for p in value.split(",") if p.strip()]
    if not isinstance(value, list) or not value or not all(p in POLICIES for p in value):
        raise MismatchError(what)
    return value


def _fractions(value: Any) -> list[float]:
    if (not isinstance(value, list) or not value
            or not all(_is_number(v) and 0.0 <= v <= 1.0 for v in value)):
        raise MismatchError("a list of numbers from 0 to 1")
    return [float(v) for v in value]


#: Section → key → its check: the value as the configuration holds it, or MismatchError.
CHECKS: dict[str, dict[str, Check]] = {
    "ingest": {
        "profile": _string,
        "msg_dirs": _strings,
        "distro": _string,
        "allow_partial": check_bool,
        "strict": check_bool,
        "cache": check_bool,
    },
    "model": {"name": _string, "lock": _numbers_by_name},
    "replay": {
        "preset": check_choice(_presets),
        "reset": _reset,
        "gain": _gain,
        "window_ms": check_number(0.0),
        "phases": check_choice(_phase_sources),
        "params": _string,
    },
    "reaction": {
        "retract_vel": check_number(0.0),
        "tau_push": check_number(0.0),
        "tau_contact_start": check_number(0.0),
        "tau_contact_end": check_number(0.0),
        "min_switch": check_number(0.0),
        "t_down": check_number(0.0),
        "t_up": check_number(0.0),
    },
    "events": {"threshold_nm": check_number(0.0), "truth_nm": check_number(0.0)},
    "regress": {
        "quantiles": _fractions,
        "time_s": check_number(0.0),
        "peak_abs_nm": check_number(0.0),
        "peak_rel": check_number(0.0),
        "tau_abs_nm": check_number(0.0),
        "tau_rel": check_number(0.0),
    },
}


def register_section(name: str, defaults: Mapping[str, Any], checks: Mapping[str, Check]) -> None:
    """Add a `[name]` section: its keys' defaults and checks (the same keys, in display order).

    Registering the same section again is a no-op; a different one under a taken name is a
    ValueError (a programming error, not a user's).
    """
    if set(defaults) != set(checks):
        raise ValueError(f"section [{name}]: defaults and checks name different keys")
    if name in DEFAULTS:
        if DEFAULTS[name] != dict(defaults) or list(CHECKS[name]) != list(checks):
            raise ValueError(f"section [{name}] is already registered with other keys")
        return
    DEFAULTS[name] = dict(defaults)
    CHECKS[name] = dict(checks)


PLUGIN_GROUP = "mboreplay.config"


def load_section_plugins() -> None:
    """Import every module registered under the entry-point group `mboreplay.config`."""
    for point in entry_points(group=PLUGIN_GROUP):
        point.load()


def load_config(path: str | Path | None = None, cwd: Path | None = None) -> dict[str, Any]:
    """The effective configuration: defaults, then the file (given, or ./mboreplay.toml)."""
    cfg: dict[str, Any] = copy.deepcopy(DEFAULTS)  # the sections, and "source"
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
    if any(section not in DEFAULTS for section in data):
        load_section_plugins()
        cfg.update({k: copy.deepcopy(v) for k, v in DEFAULTS.items() if k not in cfg})
    for section, values in data.items():
        if section not in DEFAULTS or not isinstance(values, dict):
            raise ConfigError(f"{path}: unknown section [{section}]; known: {', '.join(DEFAULTS)}")
        for key, value in values.items():
            if key not in DEFAULTS[section]:
                known = ", ".join(DEFAULTS[section])
                raise ConfigError(f"{path}: unknown key {section}.{key}; known: {known}")
            try:
                cfg[section][key] = CHECKS[section][key](value)
            except MismatchError as bad:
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

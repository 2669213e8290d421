"""Which estimator the bench's robot runs: Quad-SDK's as coded, or a variant of it.

A variant changes one or more of the robot's estimator choices (DOMAIN.md §3a), so that a lab
can see what a change does in closed loop, where the motion itself changes:
- `reset`: `source` (the coded t_up rule: p̂ = r = 0 for a window after the last planned-contact
  tick) or `match` (p̂ = p on the first swing tick, no zeroed window);
- `friction`: `coded` (the source's Coulomb and its viscous terms, positive on abad and hip),
  `no-viscous` (the Coulomb terms only) or a parameter file as `mboreplay identify` writes
  (τ_f = −c·sign(q̇) − d·q̇ per joint, so Coulomb −c and viscous −d);
- `gain` K_O (1/s) and `window_ms` (the `source` rule's window).
The source's sign(0) = −1 and its leg model stay. Each variant has a short `name` saying what it
changes (`as-coded`, `match`, `no-viscous`, `match+no-viscous`, `identified`, `k50`, `w20ms`),
used in file names and tables, and `to_dict` is what `ground_truth/params` records of it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mboreplay.errors import ConfigError

RESETS = ("source", "match")
#: The source's friction terms, per leg joint (abad, hip, knee), observer convention.
CODED_FRICTION_F = (-0.1977, -0.2242, -0.4360)  # Nm, times sign(q̇)
CODED_FRICTION_V = (0.0354, 0.0451, -0.0265)  # Nm·s/rad, times q̇
CODED_GAIN = 25.0  # 1/s
CODED_WINDOW_MS = 30.0


@dataclass(frozen=True)
class EstimatorVariant:
    """The robot estimator's reset rule, friction compensation, gain and window.

    `friction_f` and `friction_v` are 12 per-joint values (leg-major FL, BL, FR, BR; abad, hip,
    knee), observer convention; `friction` names where they come from (coded, no-viscous, or
    the parameter file's path).
    """

    reset: str = "source"
    friction: str = "coded"
    friction_f: tuple[float, ...] = CODED_FRICTION_F * 4
    friction_v: tuple[float, ...] = CODED_FRICTION_V * 4
    gain: float = CODED_GAIN
    window_ms: float = CODED_WINDOW_MS

    @classmethod
    def parse(cls, reset: str = "source", friction: str = "coded", gain: float | None = None,
              window_ms: float | None = None,
              joint_names: tuple[str, ...] = ()) -> EstimatorVariant:
        """A variant from the `simulate --estimator-*` values; ConfigError names a bad one.

        `joint_names` are the robot's 12 joint names (leg-major), by which a parameter file's
        friction is matched.
        """
        if reset not in RESETS:
            raise ConfigError(f"--estimator-reset {reset!r}: expected source or match")
        g = CODED_GAIN if gain is None else float(gain)
        if not (np.isfinite(g) and g > 0):
            raise ConfigError(f"--estimator-gain {gain}: K_O must be a positive number (1/s)")
        w = CODED_WINDOW_MS if window_ms is None else float(window_ms)
        if not (np.isfinite(w) and 0 <= w <= 500):
            raise ConfigError(f"--estimator-window-ms {window_ms}: expected 0 to 500 ms")
        f: tuple[float, ...] | list[float]
        v: tuple[float, ...] | list[float]
        if friction == "coded":
            f, v = CODED_FRICTION_F * 4, CODED_FRICTION_V * 4
        elif friction == "no-viscous":
            f, v = CODED_FRICTION_F * 4, (0.0,) * 12
        else:
            f, v = _friction_file(Path(friction), joint_names)
        return cls(reset, friction, tuple(f), tuple(v), g, w)

    @property
    def name(self) -> str:
        """A short name saying what differs from the source as coded (`as-coded` if nothing)."""
        parts = []
        if self.reset != "source":
            parts.append(self.reset)
        if self.friction == "no-viscous":
            parts.append("no-viscous")
        elif self.friction != "coded":
            parts.append("identified")
        if self.gain != CODED_GAIN:
            parts.append(f"k{self.gain:g}")
        if self.window_ms != CODED_WINDOW_MS and self.reset == "source":
            parts.append(f"w{self.window_ms:g}ms")
        return "+".join(parts) or "as-coded"

    def to_dict(self) -> dict[str, Any]:
        """What the log records of the variant (beside the estimator's other constants)."""
        return {"variant": self.name, "reset": self.reset, "friction_source": self.friction,
                "gain": self.gain, "window_ms": self.window_ms,
                "friction_f": list(self.friction_f), "friction_v": list(self.friction_v)}


def _friction_file(path: Path, joint_names: tuple[str, ...]) -> tuple[list[float], list[float]]:
    """Coulomb −c and viscous −d per joint from a parameter file; every joint must be there."""
    from mboreplay.params import Params

    if not path.exists():
        raise ConfigError(f"--estimator-friction {path}: expected coded, no-viscous or a "
                          "parameter file (as `mboreplay identify` writes); no such file")
    prm = Params.load(path)
    missing = [j for j in joint_names if j not in prm.joints]
    if missing:
        raise ConfigError(f"{path}: no friction for joints {missing} (the file has "
                          f"{sorted(prm.joints)}); the robot's joints are {list(joint_names)}")
    c, d = prm.friction(tuple(joint_names))
    return [float(-x) for x in c], [float(-x) for x in d]


#: The parts a variant's short name is made of, in the order `name` writes them.
NAME_PARTS = ("match", "no-viscous", "identified", "k<K>", "w<W>ms")


def variant_named(name: str, friction_file: str | Path | None = None,
                  joint_names: tuple[str, ...] = ()) -> EstimatorVariant:
    """The variant a short name stands for (`match+no-viscous`, `identified`, `k50`, …).

    `identified` takes its friction from `friction_file`. The name must be the variant's own
    (`variant_named(n).name == n`), so that a name in a file or table means one variant.
    """
    reset, friction, gain, window = "source", "coded", None, None
    parts = [] if name == "as-coded" else name.split("+")
    for part in parts:
        if part == "match":
            reset = "match"
        elif part == "no-viscous":
            friction = "no-viscous"
        elif part == "identified":
            if friction_file is None:
                raise ConfigError(f"estimator variant {name!r}: `identified` needs the "
                                  "parameter file (--friction-file FILE)")
            friction = str(friction_file)
        elif part.startswith("k") and _number(part[1:]) is not None:
            gain = _number(part[1:])
        elif part.startswith("w") and part.endswith("ms") and _number(part[1:-2]) is not None:
            window = _number(part[1:-2])
        else:
            raise ConfigError(f"estimator variant {name!r}: unknown part {part!r}; a name is "
                              f"as-coded or parts of {', '.join(NAME_PARTS)} joined by +")
    variant = EstimatorVariant.parse(reset, friction, gain, window, joint_names)
    if variant.name != name:
        raise ConfigError(f"estimator variant {name!r}: write it as {variant.name!r}")
    return variant


def _number(text: str) -> float | None:
    try:
        return float(text)
    except ValueError:
        return None

"""A CSV's foot-contact columns → contact flags on the model's legs (FL, BL, FR, BR).

Robots name their legs differently: Quad-SDK FL/BL/FR/BR, Unitree FL/RL/FR/RR, ANYmal
LF/LH/RF/RH. Each name maps to the model's leg at the same corner (front or back, left or
right). A column is found as `[csv.contact] <leg> = "column"`, else as `<leg>.contact` under any
of the leg's names.

What the column holds differs too: a 0/1 flag, or a raw foot-force reading (a Go1's foot
sensors count 0–250). A sample is in contact when its value is above `[csv]
contact_threshold` (default 0.5, which splits a 0/1 flag and is the right threshold for
nothing else): set it to the reading that means ground contact for that sensor.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from mboreplay.errors import ProfileError
from mboreplay.quadsdk import LEGS

#: The model's leg → every name a log may give it (the model's own first).
LEG_ALIASES: dict[str, tuple[str, ...]] = {
    "FL": ("FL", "LF"),
    "BL": ("BL", "RL", "LH", "HL"),
    "FR": ("FR", "RF"),
    "BR": ("BR", "RR", "RH", "HR"),
}
#: A 0/1 contact flag's midpoint: the default threshold.
DEFAULT_CONTACT_THRESHOLD = 0.5


def model_leg(name: str) -> str | None:
    """The model's leg a log's leg name means (`RL` → `BL`, `LH` → `BL`), else None."""
    key = name.strip().upper()
    return next((leg for leg, names in LEG_ALIASES.items() if key in names), None)


def contact_flags(names: list[str], data: np.ndarray, opts: dict[str, Any], path: Path,
                  profile_path: Path | str | None) -> dict[str, np.ndarray]:
    """The model's leg → contact flags (value > threshold) from the table's columns.

    `opts` is the profile's `[csv]` table. An unknown leg name under `[csv.contact]`, two names
    for one leg, a column the file does not have, or a threshold that is not a number is a
    ProfileError naming the profile.
    """
    where = profile_path or "the csv profile"
    given = dict(opts.get("contact", {}))
    raw = opts.get("contact_threshold", DEFAULT_CONTACT_THRESHOLD)
    if isinstance(raw, bool) or not isinstance(raw, (int, float)) or not np.isfinite(raw):
        raise ProfileError(f"{where}: csv.contact_threshold {raw!r}: expected a number (the "
                           "reading above which a foot is in contact)")
    columns: dict[str, str] = {}
    for name, column in given.items():
        leg = model_leg(str(name))
        if leg is None:
            known = ", ".join("/".join(v) for v in LEG_ALIASES.values())
            raise ProfileError(f"{where}: csv.contact.{name}: not a leg name; expected one of "
                               f"{known} (mapped to the model's {', '.join(LEGS)})")
        if leg in columns:
            raise ProfileError(f"{where}: csv.contact names two columns for the model's leg "
                               f"{leg} ({columns[leg]!r} and {column!r})")
        if str(column) not in names:
            shown = ", ".join(names[:8]) + (f", ... ({len(names)} in all)"
                                            if len(names) > 8 else "")
            raise ProfileError(f"{where}: csv.contact.{name} = {column!r}: {path} has no such "
                               f"column (its columns: {shown})")
        columns[leg] = str(column)
    for leg in LEGS:
        if leg in columns:
            continue
        found = [f"{n}.contact" for n in LEG_ALIASES[leg] if f"{n}.contact" in names]
        if len(found) > 1:
            raise ProfileError(f"{path}: columns {', '.join(found)} are all the model's leg "
                               f"{leg}; name one under [csv.contact] in a profile")
        if found:
            columns[leg] = found[0]
    return {leg: data[:, names.index(columns[leg])] > float(raw)
            for leg in LEGS if leg in columns}

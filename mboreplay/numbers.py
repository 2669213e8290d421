"""Numbers as a person reads them: one precision per unit, for every table and page.

`cell(value, unit)` formats one value; the page, the CSV-free tables of the CLI and the
report's sections all call it, so a torque is always "3.14" (Nm, 2 decimals) and never
3.1400000000000001, and a mapping is "rigid 36, rope 2", never a Python repr. The data files
(CSV, JSON) keep the values as computed.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

#: unit → format spec (for a float) — the one place that fixes each unit's precision
FORMATS: dict[str, str] = {
    "nm": ".2f",  # torque, Nm (the estimate's noise floor is ~0.1 Nm)
    "nm_s": ".0f",  # torque rate, Nm/s
    "s": ".3f",  # time, s (the 2 ms sample period of the bench)
    "ms": ".1f",  # time, ms
    "w": ".0f",  # power, W
    "mps": ".2f",  # speed, m/s
    "m": ".2f",  # distance, m
    "rad": ".3f",  # angle, rad
    "rad_s": ".2f",  # joint speed, rad/s
    "hz": ".1f",  # rate, Hz
    "ratio": ".3f",  # a fraction: precision, recall, agreement
    "per100": ".1f",  # per 100 swings
    "kg": ".3f",  # mass, kg
    "kgm2": ".5f",  # armature, kg·m²
    "nms_rad": ".4f",  # viscous friction, Nm·s/rad
    "mb": ".2f",  # size, MB
}
EMPTY = "—"


def cell(value: Any, unit: str = "text") -> str:
    """One value as text at its unit's precision.

    None is "—", a bool yes/no, a count an integer ("count"), a sequence joined by ", ", a
    mapping "key value" pairs.
    """
    if value is None:
        return EMPTY
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, Mapping):
        return ", ".join(f"{k} {cell(v, unit)}" for k, v in value.items()) or EMPTY
    if isinstance(value, (list, tuple)) or (isinstance(value, Sequence)
                                              and not isinstance(value, str)):
        return ", ".join(cell(v, unit) for v in value) or EMPTY
    if unit == "count" and isinstance(value, (int, float)):
        return f"{round(value):d}"
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        spec = FORMATS.get(unit)
        if spec is not None:
            return format(float(value), spec)
        return format(value, "g") if isinstance(value, float) else str(value)
    if hasattr(value, "item"):  # a numpy scalar
        return cell(value.item(), unit)
    return str(value)

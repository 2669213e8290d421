"""The paper's published numbers (Yim et al.; DOMAIN.md §5), to print beside a log's own.

Table I: four bungee cords, three trials per strategy. Table II: the underbrush reaction's
success by obstacle type. Keys are the bench's controller and scenario names.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class TableIRow:
    """One strategy's row of Table I: success, cleared, P_f, P_o (W), v_f, v_o (m/s)."""

    label: str
    success: str
    cleared: str
    power_free_w: float
    power_obstacles_w: float
    speed_free_mps: float
    speed_obstacles_mps: float


TABLE_I: dict[str, TableIRow] = {
    "default": TableIRow("Default", "0/3", "0/12", 87, 133, 0.49, 0.0),
    "high-step": TableIRow("High step", "0/3", "2/12", 126, 191, 0.46, 0.0),
    "knee-forward": TableIRow("Knee forward", "0/3", "6/12", 94, 106, 0.43, 0.0),
    "always-retract": TableIRow("Always retract", "3/3", "12/12", 170, 173, 0.41, 0.42),
    "underbrush": TableIRow("Our method", "3/3", "12/12", 87, 157, 0.35, 0.17),
}

#: Table II: obstacle type → success trials of the underbrush reaction.
TABLE_II: dict[str, str] = {"soft": "3/3", "rope": "3/3", "rigid": "3/3", "mixed": "3/3",
                            "net": "2/4"}
TABLE_II_TOTAL = "14/16"
#: The Table I scenario (bungee cords at anchors A–D) and the reaction's controller name.
TABLE_I_SCENARIO = "bungee"
REACTION_CONTROLLER = "underbrush"

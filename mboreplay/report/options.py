"""What a report can be asked to do: the `[report]` configuration section and its options.

Importing this module registers the section (its margins are `mboreplay.performance.Margins`;
the threshold sweep and Fig. 6's length are the report's own).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields
from typing import Any

from mboreplay.config import Check, check_number, register_section
from mboreplay.errors import ConfigError
from mboreplay.performance import Margins

FORMATS = ("png", "svg", "pdf")


@dataclass(frozen=True)
class ReportOptions:
    """The report's settings beyond the margins: the sweep (Nm) and Fig. 6's gait cycles."""

    margins: Margins = field(default_factory=Margins)
    sweep_from_nm: float = 0.5
    sweep_to_nm: float = 4.0
    sweep_step_nm: float = 0.25
    fig6_cycles: float = 3.0

    @property
    def thresholds(self) -> list[float]:
        """The sweep's thresholds, both ends included (Nm)."""
        lo, hi, step = self.sweep_from_nm, self.sweep_to_nm, self.sweep_step_nm
        return [round(lo + k * step, 9) for k in range(int((hi - lo) / step + 1e-9) + 1)]

    @classmethod
    def from_config(cls, section: Mapping[str, Any]) -> ReportOptions:
        """The options a `[report]` section sets."""
        names = {f.name for f in fields(Margins)}
        opts = cls(Margins(**{k: float(v) for k, v in section.items() if k in names}),
                   **{k: float(v) for k, v in section.items() if k not in names})
        if opts.sweep_to_nm < opts.sweep_from_nm:
            raise ConfigError(f"report.sweep_to_nm {opts.sweep_to_nm:g} is below "
                              f"report.sweep_from_nm {opts.sweep_from_nm:g}")
        return opts

    def to_dict(self) -> dict[str, Any]:
        """Plain data: the section's keys."""
        out = asdict(self)
        return {**out.pop("margins"), **out}


#: The `[report]` keys and their defaults, in display order.
CONFIG_DEFAULTS: dict[str, Any] = ReportOptions().to_dict()
CONFIG_CHECKS: dict[str, Check] = {
    **{k: check_number(0.0) for k in CONFIG_DEFAULTS},
    "stall_window_s": check_number(0.0, above=True),
    "sweep_step_nm": check_number(0.0, above=True),
    "fig6_cycles": check_number(0.0, above=True),
    "effort_lag_samples": check_number(0.0, 1.0),
}
register_section("report", CONFIG_DEFAULTS, CONFIG_CHECKS)

"""What every figure shares: its style, a Figure on the Agg canvas, and what a drawing returns.

Figures are `matplotlib.figure.Figure` objects with their own Agg canvas (no pyplot, no global
backend), drawn inside `style()` so that fonts and colours are the same everywhere.
"""

from __future__ import annotations

from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from collections.abc import Iterator

    from matplotlib.figure import Figure

    from mboreplay.report.files import DataTable

RC: dict[str, Any] = {
    "font.size": 10,
    "axes.titlesize": 10.5,
    "axes.labelsize": 10,
    "legend.fontsize": 8.5,
    "xtick.labelsize": 9,
    "ytick.labelsize": 9,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "lines.linewidth": 1.3,
    "svg.hashsalt": "mboreplay",
    "path.simplify": True,
}
JOINT_COLORS = {"hip": "tab:blue", "knee": "tab:orange"}
POLICY_COLORS = {"none": "tab:red", "swing": "tab:green", "match": "tab:purple"}
KIND_COLORS = {"rigid": "tab:red", "rope": "tab:purple", "bungee": "tab:blue",
               "soft": "tab:green", "wire": "tab:olive"}
STANCE_COLOR = "0.88"
THRESHOLD_STYLE: dict[str, Any] = {"color": "0.35", "linestyle": "--", "linewidth": 1.0}
RETRACTION_COLOR = "tab:red"


@dataclass
class Drawn:
    """A figure, the data behind it, and what the page says about it.

    `figure` is None when the logs hold nothing to draw; `missing` then says why.
    """

    name: str  # file stem (figures/NAME.png, data/NAME.csv)
    title: str
    caption: str
    figure: Figure | None = None
    data: dict[str, DataTable] = field(default_factory=dict)  # CSV stem → rows
    info: dict[str, Any] = field(default_factory=dict)  # what was chosen, for report.json
    missing: str | None = None
    panels: list[str] = field(default_factory=list)  # sub-captions, one per panel
    parts: list[str] = field(default_factory=list)  # HTML shown under the figure (page.py)


@contextmanager
def style() -> Iterator[None]:
    """The report's matplotlib settings, for the duration of a drawing."""
    import matplotlib

    with matplotlib.rc_context(RC):  # type: ignore[arg-type]
        yield


def new_figure(width_in: float, height_in: float) -> Figure:
    """A Figure on its own Agg canvas, laid out with constrained layout."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, height_in), layout="constrained")
    FigureCanvasAgg(fig)
    return fig

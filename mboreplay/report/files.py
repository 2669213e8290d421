"""The report's files: CSV tables and figure images, written reproducibly.

Numbers are written with a fixed precision (`cell`), figures without a date or a software
stamp and with a fixed SVG hash salt, so that the same logs give the same files.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from pathlib import Path

    from matplotlib.figure import Figure

#: Significant digits of a float in the CSV files and the page.
DIGITS = 6
METADATA: dict[str, dict[str, Any]] = {
    "png": {"Software": None},
    "svg": {"Date": None, "Creator": None},
    "pdf": {"CreationDate": None, "ModDate": None, "Creator": None, "Producer": None},
}


@dataclass
class DataTable:
    """Rows behind a figure or a table, as written to its CSV file."""

    columns: list[str]
    rows: list[list[Any]] = field(default_factory=list)

    def records(self) -> list[dict[str, Any]]:
        """The rows as column → value mappings."""
        return [dict(zip(self.columns, r, strict=True)) for r in self.rows]


def cell(value: Any) -> str:
    """A value as the CSV holds it: floats to DIGITS significant digits, None empty."""
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        if not math.isfinite(value):
            return ""
        text = f"{value:.{DIGITS}g}"
        return "0" if text == "-0" else text
    if isinstance(value, (list, tuple)):
        return "; ".join(cell(v) for v in value)
    return str(value)


def csv_text(table: DataTable) -> str:
    """The CSV file of a table (header row first)."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(table.columns)
    for row in table.rows:
        writer.writerow([cell(v) for v in row])
    return buf.getvalue()


def save_figure(fig: Figure, directory: Path, name: str, formats: tuple[str, ...]) -> list[str]:
    """Write `name`.png (always) and the other `formats`; the files' names."""
    import matplotlib

    written = []
    with matplotlib.rc_context({"svg.hashsalt": "mboreplay", "pdf.compression": 6}):
        for fmt in ("png", *(f for f in formats if f != "png")):
            path = directory / f"{name}.{fmt}"
            fig.savefig(path, format=fmt, dpi=110, metadata=METADATA[fmt])
            written.append(path.name)
    return written

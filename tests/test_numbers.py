"""One precision per unit: mboreplay.numbers.cell."""

from __future__ import annotations

import numpy as np

from mboreplay.numbers import FORMATS, cell


def test_each_unit_has_its_precision() -> None:
    x = 0.1 + 0.2  # 0.30000000000000004
    assert cell(x, "nm") == "0.30" and cell(x, "s") == "0.300" and cell(x, "w") == "0"
    assert cell(12.3456, "ms") == "12.3" and cell(0.91234, "ratio") == "0.912"
    assert cell(3.0, "count") == "3" and cell(np.float64(1.23456), "nm") == "1.23"
    assert cell(x) == "0.3"  # no unit: 6 significant digits, never 17
    for unit in FORMATS:
        assert len(cell(1 / 3, unit)) <= 8, unit


def test_no_python_reprs() -> None:
    assert cell({"rigid": 36, "rope": 2}, "count") == "rigid 36, rope 2"
    assert cell([0.1 + 0.2, 1.0], "nm") == "0.30, 1.00"
    assert cell(None) == "—" and cell(True) == "yes" and cell([]) == "—"

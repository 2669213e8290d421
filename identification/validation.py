"""Validation figures: torque RMSE and NRMSE per joint of a parameter vector on some rows.

RMSE_j = √(mean over joint j's rows of (τ̂ − τ)²), in Nm. NRMSE_j = RMSE_j / std(τ_j): the
share of the torque's variation that the model misses (0 is perfect, 1 is no better than
the mean). Both are computed on the processed rows (filtered, decimated, selected) that the
model is fitted to, so the noise floor of a data set is the NRMSE of the true parameters on
the same rows.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from identification.regressor import Regression


@dataclass(frozen=True)
class TorqueErrors:
    """Per joint: RMSE (Nm), NRMSE (dimensionless), number of rows."""

    rmse_nm: dict[str, float]
    nrmse: dict[str, float]
    rows: dict[str, int]

    def to_dict(self) -> dict[str, dict[str, float | None]]:
        """JSON: {rmse_nm: {joint}, nrmse: {joint}}, None where a joint has no rows."""

        def clean(d: dict[str, float]) -> dict[str, float | None]:
            return {k: (float(v) if np.isfinite(v) else None) for k, v in d.items()}

        return {"rmse_nm": clean(self.rmse_nm), "nrmse": clean(self.nrmse)}


def torque_errors(reg: Regression, theta: np.ndarray) -> TorqueErrors:
    """RMSE and NRMSE per joint of θ on the rows of `reg`."""
    rmse, nrmse, rows = {}, {}, {}
    for j, blk in reg.blocks.items():
        n = len(blk)
        rows[j] = n
        if n == 0:
            rmse[j] = nrmse[j] = float("nan")
            continue
        err = blk.predict(theta) - blk.tau
        rmse[j] = float(np.sqrt(np.mean(err * err)))
        sd = float(np.std(blk.tau))
        nrmse[j] = rmse[j] / sd if sd > 0 else float("inf")
    return TorqueErrors(rmse, nrmse, rows)

"""Regression testing on a corpus of recorded logs: baselines, tolerances, parallel workers.

- `stages`: what is computed on each log (one replay, events, decisions, check, τ̂ quantiles),
  summed up per leg as plain data (`Stages`, `summarise`);
- `parallel`: the per-log task in this process, a process pool or a Dask cluster;
- `compare`: a summary against the baseline's under the [regress] tolerances (`Change`);
- `baseline`: the human-diffable JSON baseline file (`Baseline`);
- `run`: the whole run, and two baselines compared (`regress`, `compare_baselines`).
"""

from mboreplay.regress.baseline import Baseline, BaselineError
from mboreplay.regress.compare import Change, Tolerances
from mboreplay.regress.run import RegressReport, compare_baselines, regress
from mboreplay.regress.stages import Reading, Stages, summarise

__all__ = ["Baseline", "BaselineError", "Change", "Reading", "RegressReport", "Stages",
           "Tolerances", "compare_baselines", "regress", "summarise"]

"""The protocol's trials, their logs' names, and whether a trial's log is already complete.

A trial is one bench run: scenario, strategy (the bench's controller), estimator variant, seed
and duration. Seed s draws the sensor noise with seed s and the true parameters with s + 1, as
the Table I benchmark does, so each trial is another robot within the truth's spread. Its log is
`<scenario>-<strategy>-<variant>-s<seed>.bag` in the output directory, and beside it
`<same>.json` records the trial, the bench's summary, the cause of a failure and the log's size.
That record is written after the log (both atomically), so a trial whose record matches it and
its log is complete and is not run again.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from mboreplay.errors import ConfigError
from mboreplay.paper import REACTION_CONTROLLER, TABLE_I, TABLE_I_SCENARIO, TABLE_II

#: Table I's strategies, in the paper's order.
STRATEGIES: tuple[str, ...] = tuple(TABLE_I)
#: Table II's obstacle types the bench has (it has no net).
TABLE_II_SCENARIOS: tuple[str, ...] = tuple(k for k in TABLE_II if k != "net")
RECORD_VERSION = 1


@dataclass(frozen=True)
class Trial:
    """One run of the protocol."""

    scenario: str
    strategy: str
    variant: str  # the estimator variant's short name (mboreplay.sim.estimator)
    seed: int
    duration_s: float
    friction_file: str | None = None  # the `identified` variant's parameter file

    @property
    def stem(self) -> str:
        """The log's file name without its suffix."""
        return f"{self.scenario}-{self.strategy}-{self.variant}-s{self.seed}"

    @property
    def truth_seed(self) -> int:
        """The seed of the trial's true parameters."""
        return self.seed + 1

    def log_path(self, out_dir: Path) -> Path:
        """Where the trial's log goes."""
        return out_dir / f"{self.stem}.bag"

    def record_path(self, out_dir: Path) -> Path:
        """Where the trial's record goes."""
        return out_dir / f"{self.stem}.json"

    def to_dict(self) -> dict[str, Any]:
        """Plain data for JSON."""
        return asdict(self)


def plan_trials(strategies: list[str], variants: list[str], seeds: int, duration_s: float,
                table_ii: bool = False, friction_file: str | None = None) -> list[Trial]:
    """Every trial: strategies × variants × seeds on the cords (and Table II's, if asked).

    With `table_ii`, also the underbrush reaction × variants × seeds on each of Table II's
    obstacle types.
    """
    unknown = [s for s in strategies if s not in STRATEGIES]
    if unknown:
        raise ConfigError(f"--strategies: unknown {unknown}; known: {', '.join(STRATEGIES)}")
    if seeds < 1:
        raise ConfigError(f"--seeds {seeds}: at least 1")
    if not 0 < duration_s <= 600:
        raise ConfigError(f"--duration {duration_s}: expected 0 < S ≤ 600 seconds")
    if not variants:
        raise ConfigError("--variants: at least one estimator variant")
    ff = None if friction_file is None else str(friction_file)
    trials = []
    for seed in range(seeds):
        trials += [Trial(TABLE_I_SCENARIO, s, v, seed, duration_s,
                         ff if "identified" in v else None)
                   for v in variants for s in strategies]
        if table_ii:
            trials += [Trial(sc, REACTION_CONTROLLER, v, seed, duration_s,
                             ff if "identified" in v else None)
                       for v in variants for sc in TABLE_II_SCENARIOS]
    # The runs whose motion the estimator steers (the reaction's) first, then seeds outermost:
    # a protocol stopped part way has the variants' effect on every seed it reached, and only
    # the other strategies' runs, whose motion no variant changes, left to do.
    return sorted(trials, key=lambda t: (t.strategy != REACTION_CONTROLLER, t.seed))


def complete_record(trial: Trial, out_dir: Path, variant: dict[str, Any]) -> dict[str, Any] | None:
    """The trial's record if its log is complete (record and log match), else None.

    `variant` is the variant's `to_dict()`: a log made with other numbers under the same name
    (another parameter file) is not complete.
    """
    rec_path, log_path = trial.record_path(out_dir), trial.log_path(out_dir)
    try:
        rec = json.loads(rec_path.read_text(encoding="utf-8"))
        size = log_path.stat().st_size
    except (OSError, ValueError):
        return None
    if not isinstance(rec, dict) or rec.get("version") != RECORD_VERSION:
        return None
    def key(d: Any) -> Any:  # the file's path may be written another way: its numbers count
        return {k: v for k, v in d.items() if k != "friction_file"} if isinstance(d, dict) else d

    same = (key(rec.get("trial")) == key(trial.to_dict()) and rec.get("variant") == variant
            and rec.get("log_bytes") == size and isinstance(rec.get("summary"), dict))
    return rec if same else None

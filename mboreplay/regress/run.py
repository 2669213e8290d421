"""`regress`: a corpus against its baseline, and two baselines against each other.

`regress(logs, stages, baseline, ...)` summarises every log (mboreplay.regress.parallel),
compares the summaries with the baseline's (mboreplay.regress.compare) and, with `update`,
rewrites the baseline atomically. `compare_baselines(a, b)` compares two saved baselines, as
`evo_res` puts two results side by side. Both return a RegressReport: the changes, the logs
that failed, the configuration keys that differ, and the exit code.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mboreplay import __version__
from mboreplay.regress.baseline import Baseline, BaselineSchemaError, NoBaselineError
from mboreplay.regress.compare import (
    SECTION_ORDER,
    Change,
    Tolerances,
    compare_logs,
    section_of,
)
from mboreplay.regress.parallel import run_tasks

if TYPE_CHECKING:
    from collections.abc import Callable, Mapping, Sequence

    from mboreplay.regress.stages import Stages

#: Exit codes (DESIGN.md "Conventions").
UNCHANGED, CHANGED, BAD_INPUT = 0, 1, 2


@dataclass
class RegressReport:
    """What a regression run (or a comparison of two baselines) found."""

    baseline: str
    baseline_version: str | None  # the tool version that wrote the baseline (None: none yet)
    now: str  # "this run", or the second baseline's path (--compare)
    logs: list[str]
    changes: list[Change]
    errors: list[dict[str, str]]  # {"log", "error"}: logs that could not be summarised
    config_changes: list[dict[str, Any]]  # {"key", "baseline", "now"}
    tolerances: Tolerances
    updated: bool = False
    notes: list[str] = field(default_factory=list)
    estimates: str | None = None  # the τ̂ the check's agreement uses (agreement_estimates)

    @property
    def exit_code(self) -> int:
        """2 when a log failed (bad input), else 1 on a change (0 once updated), else 0."""
        if self.errors:
            return BAD_INPUT
        return CHANGED if self.changes and not self.updated else UNCHANGED

    def counts(self) -> dict[str, int]:
        """The number of changes per part of the summaries (decisions, check, ...)."""
        found = [section_of(c.metric) for c in self.changes]
        return {s: found.count(s) for s in SECTION_ORDER if s in found}

    def to_dict(self) -> dict[str, Any]:
        """The stable JSON record of `mboreplay regress`."""
        status = ("error" if self.errors else "updated" if self.updated
                  else "changed" if self.changes else "unchanged")
        return {
            "baseline": self.baseline, "baseline_version": self.baseline_version,
            "now": self.now, "version": __version__, "status": status,
            "exit_code": self.exit_code, "logs": list(self.logs),
            "changed_logs": sorted({c.log for c in self.changes}), "counts": self.counts(),
            "changes": [c.to_dict() for c in self.changes], "errors": list(self.errors),
            "config_changes": list(self.config_changes),
            "tolerances": asdict(self.tolerances), "updated": self.updated,
            "notes": list(self.notes), "agreement_estimates": self.estimates,
        }


def effective(cfg: Mapping[str, Any], section: str, key: str) -> Any:
    """The value a recorded setting takes effect as: its default where it is unset (None).

    `replay.window_ms = None` runs with 30 ms, `events.threshold_nm = None` with the reaction's
    `tau_contact_start`; a setting without a single default (phases, model, profile) says
    what is used instead.
    """
    from mboreplay.observer.config import DEFAULT_GAIN, DEFAULT_WINDOW_S
    from mboreplay.regress.stages import DEFAULT_POLICIES

    value = (cfg.get(section) or {}).get(key)
    if value is not None and value != []:
        return value
    defaults: dict[tuple[str, str], Any] = {
        ("replay", "window_ms"): DEFAULT_WINDOW_S * 1e3,
        ("replay", "gain"): DEFAULT_GAIN,
        ("replay", "reset"): list(DEFAULT_POLICIES),
        ("replay", "phases"): "the best the log has",
        ("replay", "params"): "the model's own",
        ("model", "name"): "detected from the log",
        ("ingest", "profile"): "detected from the log",
        ("events", "threshold_nm"): (cfg.get("reaction") or {}).get("tau_contact_start"),
    }
    return defaults.get((section, key), value)


def config_changes(base: Mapping[str, Any], now: Mapping[str, Any]) -> list[dict[str, Any]]:
    """The `section.key` settings that differ between two recorded configurations.

    Each with its recorded value and its effective one on both sides (`baseline_effective`,
    `now_effective`): an unset value shows the default it ran with.
    """
    out = []
    for section in sorted(set(base) | set(now)):
        b, n = base.get(section) or {}, now.get(section) or {}
        for key in sorted(set(b) | set(n)):
            if b.get(key) != n.get(key):
                out.append({"key": f"{section}.{key}", "baseline": b.get(key), "now": n.get(key),
                            "baseline_effective": effective(base, section, key),
                            "now_effective": effective(now, section, key)})
    return out


def agreement_estimates(cfg: Mapping[str, Any]) -> str:
    """Which τ̂ a run's `check.agreement` comes from (as recorded in its configuration).

    regress replays the observer on every log (the configured preset, policy swing) and
    checks the reaction on that replay; `mboreplay check` uses the robot's logged estimates by
    default, so the two agreements differ where the replay differs from the robot's estimator.
    """
    preset = (cfg.get("replay") or {}).get("preset") or "exact"
    return (f"replayed with preset {preset} (policy swing), not the logged "
            "body_force/joint_torques that `mboreplay check` uses by default")


def log_key(log: Path, baseline: Path) -> str:
    """The baseline's key for a log, the same from any working directory.

    Its path relative to the baseline file's directory when it lies inside it (a CI job and a
    developer's subfolder find the same keys), else its absolute path; both resolved.
    """
    path = log.resolve()
    try:
        return path.relative_to(baseline.resolve().parent).as_posix()
    except ValueError:
        return path.as_posix()


def regress(logs: Sequence[Path], stages: Stages, baseline: Path, config: Mapping[str, Any],
            tolerances: Tolerances, *, update: bool = False, workers: int = 1,
            scheduler: str | None = None, done: Callable[[], None] | None = None,
            debug: bool = False) -> RegressReport:
    """Summarise `logs` and compare them with `baseline` (see the module docstring).

    `config` is the configuration the run records in the baseline. Without `update`, a
    missing or unreadable baseline is a BaselineError. With it, the baseline is rewritten
    with every log of this run, unless a log failed (then it is left as it was).
    """
    old: Baseline | None = None
    notes: list[str] = []
    try:
        old = Baseline.read(baseline)
    except (NoBaselineError, BaselineSchemaError) as err:
        if not update:
            raise
        if isinstance(err, BaselineSchemaError):
            notes.append(f"{' '.join(str(err).split())}; replaced")
    outcomes = run_tasks(logs, stages, workers=workers, scheduler=scheduler, done=done,
                         debug=debug, names=[log_key(p, baseline) for p in logs])
    now = {o.log: o.summary for o in outcomes if o.summary is not None}
    errors = [{"log": o.log, "error": o.error} for o in outcomes if o.error is not None]
    failed = {e["log"] for e in errors}
    # every log of the run and of the baseline (one not run is "gone"), but the failed ones
    names = [n for n in dict.fromkeys([o.log for o in outcomes] + sorted(old.logs if old else {}))
             if n not in failed]
    changes = compare_logs(old.logs, now, tolerances, only=names) if old else []
    if old is not None and old.version != __version__:
        notes.append(f"the baseline was written by mboreplay {old.version} (this is "
                     f"{__version__}); its schema {old.schema} is read as it is")
    report = RegressReport(str(baseline), old.version if old else None, "this run",
                           [o.log for o in outcomes], changes, errors,
                           config_changes(old.config, config) if old else [], tolerances,
                           notes=notes, estimates=agreement_estimates(config))
    if update and not errors:
        Baseline(now, dict(config)).write(baseline)
        report.updated = True
    elif update:
        report.notes.append(f"the baseline was not updated: {len(errors)} log(s) failed")
    return report


def compare_baselines(a: Path, b: Path, tolerances: Tolerances) -> RegressReport:
    """Baseline `b` against baseline `a`: the same changes as a run that wrote `b`."""
    first, second = Baseline.read(a), Baseline.read(b)
    changes = compare_logs(first.logs, second.logs, tolerances)
    return RegressReport(str(a), first.version, str(b), sorted(set(first.logs) | set(second.logs)),
                         changes, [], config_changes(first.config, second.config), tolerances,
                         estimates=agreement_estimates(second.config))

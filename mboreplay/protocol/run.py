"""Running the protocol's trials: here, on a process pool or on a Dask cluster; resumable.

Each trial (`run_trial`) runs the bench with its strategy, seed and estimator variant, writes
its log into the output directory, reads the log back and, if the run failed, says why
(mboreplay.protocol.cause), then writes its record beside the log. A trial whose log and record
are already there and match (mboreplay.protocol.trials.complete_record) is not run again. The
parallel plumbing is `regress`'s (mboreplay.regress.parallel.map_tasks): on a Dask cluster the
output directory must be at the same path on the workers.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mboreplay import __version__
from mboreplay.atomic import write_atomically
from mboreplay.protocol.table import protocol_tables
from mboreplay.protocol.trials import RECORD_VERSION, Trial, complete_record

if TYPE_CHECKING:
    from collections.abc import Callable, Sequence

#: Imported before the pool forks, so a worker starts with them.
TASK_MODULES = ("mboreplay.sim.run", "mboreplay.protocol.cause", "mujoco")


def _variant(trial: Trial) -> Any:
    from mboreplay.quadsdk import JOINT_NAMES
    from mboreplay.sim.estimator import variant_named

    return variant_named(trial.variant, trial.friction_file, JOINT_NAMES)


def run_trial(job: tuple[dict[str, Any], str, dict[str, Any] | None],
              ) -> tuple[dict[str, Any] | None, str | None]:
    """One trial: (its record, None), or (None, the error that stopped it).

    With a record (the third item), the trial's log is complete and only its analysis (cause
    and detection timing, mboreplay.protocol.cause) is worked out again (a record of another
    CAUSE_VERSION).
    """
    from mboreplay.errors import MboreplayError
    from mboreplay.ingest import ingest
    from mboreplay.protocol.cause import CAUSE_VERSION, failure_cause, swing_detection
    from mboreplay.sim.run import RunOptions, simulate

    spec, out, old = job
    trial = Trial(**spec)
    out_dir = Path(out)
    log_path = trial.log_path(out_dir)
    try:
        variant = _variant(trial)
        if old is None:
            opts = RunOptions(trial.scenario, trial.strategy, trial.duration_s, trial.seed,
                              trial.truth_seed, estimator=variant)
            summary = simulate(opts, log_path)
        else:
            summary = old["summary"]
        log = ingest(log_path, use_cache=False)
        cause = None if summary["success"] else failure_cause(log, summary)
        detection = swing_detection(log)
    except MboreplayError as err:
        return None, str(err)
    record = {"version": RECORD_VERSION, "tool": f"mboreplay {__version__}",
              "trial": trial.to_dict(), "variant": variant.to_dict(), "log": log_path.name,
              "log_bytes": log_path.stat().st_size, "summary": summary, "cause": cause,
              "detection": detection, "cause_version": CAUSE_VERSION}
    text = json.dumps(record, indent=1)
    write_atomically(trial.record_path(out_dir),
                     lambda tmp: tmp.write_text(text + "\n", encoding="utf-8"))
    return record, None


@dataclass
class ProtocolResult:
    """The protocol's records (in the trials' order), its failures and Table I per variant."""

    out_dir: str
    trials: list[Trial]
    records: list[dict[str, Any] | None]
    errors: list[dict[str, str]]
    resumed: int
    wall_s: float
    variants: list[str] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        """The stable JSON record of `mboreplay protocol`."""
        done = [r for r in self.records if r is not None]
        ran = [r["summary"]["wall_s"] for r in done if not r.get("resumed")]
        return {
            "out": self.out_dir,
            "trials": len(self.trials),
            "ran": len(ran),
            "causes_redone": sum(bool(r.get("cause_redone")) for r in done),
            "resumed": self.resumed,
            "errors": self.errors,
            "wall_s": round(self.wall_s, 3),
            "run_wall_s": {"mean": round(sum(ran) / len(ran), 3) if ran else None,
                           "total": round(sum(ran), 3)},
            "simulated_s": round(sum(t.duration_s for t in self.trials), 3),
            **protocol_tables(done, self.variants),
            "runs": [{"log": r["log"], **r["trial"], "success": r["summary"]["success"],
                      "why": (r["cause"] or {}).get("why") or r["summary"]["why"]}
                     for r in done],
        }


def run_protocol(trials: Sequence[Trial], out_dir: Path, *, workers: int = 1,
                 scheduler: str | None = None, resume: bool = True,
                 done: Callable[[Trial, dict[str, Any] | None, str | None], None] | None = None,
                 debug: bool = False) -> ProtocolResult:
    """Run every trial not already complete in `out_dir`; `done` is told of each as it ends."""
    from mboreplay.protocol.cause import CAUSE_VERSION
    from mboreplay.regress.parallel import map_tasks

    t0 = time.perf_counter()
    out_dir.mkdir(parents=True, exist_ok=True)
    records: list[dict[str, Any] | None] = [None] * len(trials)
    todo: list[int] = []
    stale: dict[int, dict[str, Any]] = {}  # complete logs whose cause is of another version
    for i, trial in enumerate(trials):
        rec = complete_record(trial, out_dir, _variant(trial).to_dict()) if resume else None
        if rec is not None and rec.get("cause_version") != CAUSE_VERSION:
            stale[i] = rec
            todo.append(i)
        elif rec is not None:
            records[i] = {**rec, "resumed": True}
            if done is not None:
                done(trial, records[i], None)
        else:
            todo.append(i)
    jobs = [(trials[i].to_dict(), str(out_dir.absolute()), stale.get(i)) for i in todo]
    errors: list[dict[str, str]] = []

    def finished(k: int, result: tuple[dict[str, Any] | None, str | None]) -> None:
        rec = result[0]
        if rec is not None and todo[k] in stale:
            rec = {**rec, "resumed": True, "cause_redone": True}
        if done is not None:
            done(trials[todo[k]], rec, result[1])

    # the longest runs first (a run's work is its duration; a cause alone is little), so the
    # workers end together
    order = sorted(range(len(jobs)),
                   key=lambda k: -trials[todo[k]].duration_s * (todo[k] not in stale))
    results = map_tasks(run_trial, jobs, workers=workers, scheduler=scheduler, done=finished,
                        debug=debug, order=order, modules=TASK_MODULES)
    for k, (rec, err) in enumerate(results):
        records[todo[k]] = (rec if rec is None or todo[k] not in stale
                            else {**rec, "resumed": True, "cause_redone": True})
        if err is not None:
            errors.append({"log": trials[todo[k]].log_path(out_dir).name, "error": err})
    variants = list(dict.fromkeys(t.variant for t in trials))
    resumed = sum(bool(r and r.get("resumed")) for r in records)
    return ProtocolResult(str(out_dir), list(trials), records, errors, resumed,
                          time.perf_counter() - t0, variants)

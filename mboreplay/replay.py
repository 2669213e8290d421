"""Observer replay of a log: the library function behind `mboreplay replay`.

`replay(log, ...)` resolves the model (Spirit for Quad-SDK logs), applies parameters (a file, or
the true ones a bench log records), finds the gait phases, runs the observer for every reset
policy (mboreplay.observer) and scores the result (mboreplay.metrics): `vs_logged` against the
robot's own observer, `vs_truth` against the simulator's external torque, `early_swing_bias`.
The ReplayResult it returns is what mboreplay.outputs writes (`write_output`: a table or MCAP).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from mboreplay.errors import ModelMismatchError, ReplayError
from mboreplay.metrics import compare_logged, compare_truth, early_swing_bias
from mboreplay.observer import Estimate, Friction, make_config, observe
from mboreplay.phases import Phases, detect_phases

if TYPE_CHECKING:
    from collections.abc import Mapping, Sequence

    from mboreplay.log import JointLog
    from mboreplay.params import Params
    from mboreplay.robot import RobotModel

__all__ = [
    "ReplayError",
    "ReplayResult",
    "replay",
    "resolve_params",
]


@dataclass
class ReplayResult:
    """An observer replay and its scores."""

    log_path: str | None
    model: str
    params: str | None
    estimate: Estimate
    phases: Phases | None
    legs: dict[str, list[str]]
    vs_logged: dict[str, Any] | None
    vs_truth: dict[str, Any] | None
    early_swing_bias: dict[str, Any] | None
    start_ns: int
    torque_factor_source: str
    warnings: list[str]

    def table(self) -> dict[str, np.ndarray]:
        """Columns: `time` (s from the log start), then `tau_ext.<policy>.<joint>` (Nm)."""
        est = self.estimate
        cols: dict[str, np.ndarray] = {"time": est.t}
        for pol, values in est.tau_ext.items():
            for j, name in enumerate(est.joints):
                cols[f"tau_ext.{pol}.{name}"] = values[:, j]
        return cols

    def to_dict(self, out: str | Path | None = None) -> dict[str, Any]:
        """The stable JSON record of `mboreplay replay`."""
        est = self.estimate
        cfg = est.config
        end = float(est.t[-1]) if len(est.t) else 0.0
        return {
            "path": self.log_path,
            "model": self.model,
            "params": self.params,
            "joints": list(est.joints),
            "legs": self.legs,
            "preset": cfg.preset,
            "policies": list(cfg.policies),
            "samples": len(est.t),
            "rate_hz": round(est.rate_hz, 3),
            "grid": est.grid,
            "phase_source": self.phases.source if self.phases else None,
            "phases": self.phases.summary(end) if self.phases else None,
            "gaps": [[round(a, 9), round(b, 9)] for a, b in est.gaps],
            "restarts": len(est.restarts),
            "observer": {**cfg.to_dict(), "torque_factor_source": self.torque_factor_source},
            "out": None if out is None else str(out),
            "vs_logged": self.vs_logged,
            "vs_truth": self.vs_truth,
            "early_swing_bias": self.early_swing_bias,
            "warnings": list(self.warnings),
        }


# ------------------------------------------------------------------------------ inputs
def resolve_params(
    spec: str | Path | Params | None, log: JointLog
) -> tuple[Params | None, str | None]:
    """Parameters from a YAML file, or "truth": those a bench log records; with a label."""
    from mboreplay.params import Params

    if spec is None:
        return None, None
    if isinstance(spec, Params):
        return spec, str(spec.provenance.get("source", "given"))
    if str(spec) == "truth":
        where = (log.meta.path or "the log")
        truth = log.meta.truth_params
        if not isinstance(truth, dict) or not isinstance(truth.get("params"), dict):
            found = (
                "none"
                if truth is None
                else (
                    f"keys {sorted(truth)}" if isinstance(truth, dict) else "text that is not JSON"
                )
            )
            raise ReplayError(
                f"{where}: --params truth needs the true parameters a bench log "
                f"records (ground_truth/params JSON with a 'params' entry); "
                f"found {found}"
            )
        return Params.from_dict(truth["params"], f"{where}: truth_params"), "truth"
    return Params.load(spec), str(spec)


def _model(
    spec: str | Path | RobotModel | None, log: JointLog, lock: Mapping[str, float] | None
) -> RobotModel:
    from mboreplay.robot import RobotModel, model_for_log

    if isinstance(spec, RobotModel):
        if set(spec.joint_names) != set(log.joints):
            raise ModelMismatchError(
                f"{(log.meta.path or 'the log')}: model {spec.name!r} moves joints "
                f"{sorted(spec.joint_names)}, the log has {sorted(log.joints)}"
            )
        return spec
    return model_for_log(spec, log, lock=lock)


def _logged_torque_factor(log: JointLog) -> Any:
    truth = log.meta.truth_params
    if isinstance(truth, dict) and isinstance(truth.get("observer"), dict):
        return truth["observer"].get("torque_factor")
    return None


def replay(
    log: JointLog,
    model: str | Path | RobotModel | None = None,
    *,
    params: str | Path | Params | None = None,
    preset: str = "exact",
    policies: Sequence[str] | None = None,
    gain: Any = None,
    window_ms: float | None = None,
    phases: str | None = None,
    signs: Any = None,
    torque_factor: Any = None,
    lock: Mapping[str, float] | None = None,
    ticks: str = "auto",
) -> ReplayResult:
    """Replay the observer on a log for a set of reset policies, and score it.

    `gain` (K_O, 1/s), `signs` and `torque_factor` take a scalar, one value per leg joint
    (abad, hip, knee), one per joint (the log's order) or a joint → value mapping. `phases` is
    plan, measured or inferred (default: the best the log has). `params` is a YAML file,
    "truth" or a Params; its inertias and armature change the model, and with the exact preset
    its friction is compensated.
    """
    warnings: list[str] = []
    robot = _model(model, log, lock)
    warnings.extend(robot.warnings)
    prm, prm_label = resolve_params(params, log)
    friction = None
    if prm is not None:
        robot = prm.apply(robot)
        if preset == "exact":
            c, d = prm.friction(tuple(log.joints))
            friction = Friction(-c, -d, "params")
        else:
            warnings.append(
                "--params changes the model only; preset quad-sdk keeps the "
                "robot's friction compensation"
            )
    legs = {k: list(v) for k, v in robot.legs.items()}
    factor_source = "option" if torque_factor is not None else "preset default"
    if preset == "quad-sdk" and torque_factor is None:
        logged = _logged_torque_factor(log)
        if logged is not None:
            torque_factor, factor_source = logged, "log (truth_params.observer)"
        else:
            factor_source = "Quad-SDK default"
    wanted = None if policies is None else list(policies)
    ph = None
    if robot.is_legged or phases is not None:
        ph = detect_phases(log, robot, phases)
    if wanted is None:
        wanted = ["none", "swing", "match"] if ph is not None else ["none"]
    cfg = make_config(
        preset,
        log.joints,
        robot.legs,
        gain=gain,
        signs=signs,
        torque_factor=torque_factor,
        friction=friction,
        policies=wanted,
        window_s=None if window_ms is None else window_ms * 1e-3,
        quad_sdk_signs=log.meta.profile == "quad-sdk",
    )
    est = observe(log, robot, cfg, ph, ticks=ticks)
    if est.restarts.size > 1:
        warnings.append(
            f"{len(est.gaps)} gaps in the joint samples: the observer restarted "
            f"after each (longest {max(b - a for a, b in est.gaps):.3f} s)"
        )
    return ReplayResult(
        log_path=log.meta.path,
        model=robot.name,
        params=prm_label,
        estimate=est,
        phases=ph,
        legs=legs,
        vs_logged=compare_logged(est, log, robot.legs),
        vs_truth=compare_truth(est, log, ph),
        early_swing_bias=early_swing_bias(est, ph, log),
        start_ns=int(log.start_ns),
        torque_factor_source=factor_source,
        warnings=warnings,
    )

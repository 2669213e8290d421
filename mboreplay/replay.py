"""Observer replay of a log: the library function behind `mboreplay replay`.

`replay(log, ...)` resolves the model (Spirit for Quad-SDK logs), applies parameters (a file, or
the true ones a bench log records), finds the gait phases, runs the observer for every reset
policy (mboreplay.observer) and scores the result (mboreplay.metrics): `vs_logged` against the
robot's own observer, `vs_truth` against the simulator's external torque, `early_swing_bias`.
The ReplayResult it returns is what mboreplay.outputs writes (`write_output`: a table or MCAP).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from mboreplay.errors import ModelMismatchError, ReplayError
from mboreplay.logged_estimator import logged_estimator
from mboreplay.metrics import compare_logged, compare_toe_forces, compare_truth, early_swing_bias
from mboreplay.observer import (
    QUAD_SDK_FRICTION_F,
    QUAD_SDK_FRICTION_V,
    Estimate,
    Friction,
    make_config,
    observe,
    per_joint,
)
from mboreplay.phases import Phases, detect_phases
from mboreplay.quadsdk_leg import LEG_ORDER, estimator_toe_forces
from mboreplay.results import Provenance, SavedResult
from mboreplay.torque_factor import fit_torque_factor

if TYPE_CHECKING:
    from collections.abc import Mapping, Sequence

    from mboreplay.log import JointLog
    from mboreplay.observer.config import ObserverConfig
    from mboreplay.params import Params
    from mboreplay.robot import RobotModel

#: Above this residual (Nm RMS), a fitted torque factor does not explain the logged estimates:
#: the faithful replay reproduces the source to ~1e-7 Nm, so anything near 1e-3 is a difference.
AUTO_RESIDUAL_NM = 1e-3

__all__ = [
    "ReplayError",
    "ReplayResult",
    "replay",
    "resolve_params",
]


@dataclass
class ReplayResult(SavedResult):
    """An observer replay and its scores; `save`/`load` write and read it (mboreplay.results).

    The scores (`vs_logged`, `vs_truth`, `early_swing_bias`, ...) are the JSON records of
    mboreplay.metrics, kept as they are printed.
    """

    KIND = "replay"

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
    torque_factor_fit: dict[str, Any] | None = None
    # policy → (M, legs, 3) toe forces (N) from the estimator's J_MO (quad-sdk preset only)
    toe_forces: dict[str, np.ndarray] | None = None
    vs_logged_toe_forces: dict[str, Any] | None = None
    provenance: Provenance | None = None  # set by whoever saves it (the CLI: --save)

    def table(self) -> dict[str, np.ndarray]:
        """The output table's columns, each one value per grid point.

        `time` (s from the log start), `tau_ext.<policy>.<joint>` (Nm), the planned contact
        the replay used, `contact.<leg>` (1 stance, 0 swing), and with the quad-sdk preset's
        estimator model the toe forces `toe_force.<policy>.<leg>.<x|y|z>` (N, leg base frame).
        """
        est = self.estimate
        cols: dict[str, np.ndarray] = {"time": est.t}
        for pol, values in est.tau_ext.items():
            for j, name in enumerate(est.joints):
                cols[f"tau_ext.{pol}.{name}"] = values[:, j]
        for leg, stance in est.stance.items():
            cols[f"contact.{leg}"] = stance.astype(np.int8)
        for pol, forces in (self.toe_forces or {}).items():
            for li, leg in enumerate(LEG_ORDER):
                for ai, axis in enumerate("xyz"):
                    cols[f"toe_force.{pol}.{leg}.{axis}"] = forces[:, li, ai]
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
            "observer": {**cfg.to_dict(), "torque_factor_source": self.torque_factor_source,
                         "torque_factor_fit": self.torque_factor_fit},
            "out": None if out is None else str(out),
            "vs_logged": self.vs_logged,
            "vs_logged_toe_forces": self.vs_logged_toe_forces,
            "vs_truth": self.vs_truth,
            "early_swing_bias": self.early_swing_bias,
            "estimated": self.estimated(),
            "warnings": list(self.warnings),
        }

    def estimated(self) -> dict[str, dict[str, dict[str, float | None]]]:
        """Per policy and joint, what was estimated: RMS and peak |τ̂| (Nm), and when (s).

        Points inside gaps (NaN) are skipped; a joint with none left gets None.
        """
        est = self.estimate
        out: dict[str, dict[str, dict[str, float | None]]] = {}
        for pol, values in est.tau_ext.items():
            out[pol] = {}
            for j, name in enumerate(est.joints):
                col = values[:, j]
                ok = np.isfinite(col)
                if not ok.any():
                    out[pol][name] = {"rms": None, "peak_abs": None, "peak_t_s": None}
                    continue
                k = int(np.flatnonzero(ok)[np.argmax(np.abs(col[ok]))])
                out[pol][name] = {"rms": round(float(np.sqrt(np.mean(col[ok] ** 2))), 9),
                                  "peak_abs": round(float(abs(col[k])), 9),
                                  "peak_t_s": round(float(est.t[k]), 6)}
        return out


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


#: The observer's output is a first-order lag of the true torque, time constant 1/K_O: it
#: reaches 95 % of a step after 3/K_O (e^-3 = 0.05), 120 ms at the default K_O = 25 1/s.
SETTLE_TIME_CONSTANTS = 3.0


def coverage_warnings(log: JointLog, cfg: ObserverConfig, phases: Phases | None) -> list[str]:
    """What makes a replay's figures meaningless though it ran: too short, or never in stance.

    A log shorter than the observer's settling time 3/K_O (slowest joint) holds only its
    start-up transient; phases with no stance on any leg (a robot held in the air, a wrong
    contact threshold) make every sample swing, so the stance figures are empty and the swing
    resets never happen after the first.
    """
    name = log.meta.path or "the log"
    out = []
    duration_s = float(log.t[-1] - log.t[0]) if len(log.t) > 1 else 0.0
    k_min = float(np.min(cfg.gain)) if len(cfg.gain) else 0.0
    settle_s = SETTLE_TIME_CONSTANTS / k_min if k_min > 0 else 0.0
    if duration_s < settle_s:
        out.append(f"{name}: {duration_s * 1e3:.0f} ms of log, shorter than the observer's "
                   f"settling time 3/K_O = {settle_s * 1e3:.0f} ms (K_O = {k_min:g} 1/s): the "
                   "estimates are still rising from their start at 0, so the figures describe "
                   "that transient, not the torque")
    if phases is not None and phases.legs and len(log.t):
        stance = phases.stance(np.asarray(log.t))
        if not any(bool(np.any(v)) for v in stance.values()):
            out.append(f"{name}: no leg is ever in stance in the {phases.source} phases "
                       f"({', '.join(phases.legs)} swing throughout): there are no stance "
                       "figures and no lift-off to reset at; check the contact source "
                       "(--phases, a CSV profile's contact threshold)")
    return out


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
    friction_viscous: bool = True,
) -> ReplayResult:
    """Replay the observer on a log for a set of reset policies, and score it.

    `gain` (K_O, 1/s), `signs` and `torque_factor` take a scalar, one value per leg joint
    (abad, hip, knee), one per joint (the log's order) or a joint → value mapping. `phases` is
    plan, measured or inferred (default: the best the log has). `params` is a YAML file,
    "truth" or a Params; its inertias and armature change the model, and with the exact preset
    its friction is compensated. `friction_viscous=False` drops the viscous term of the
    quad-sdk preset's friction compensation (a what-if: the robot's is anti-physical on abad and
    hip, DOMAIN §3a).
    """
    from mboreplay.plausibility import mask_implausible

    log.require_effort("replay")
    warnings: list[str] = list(log.meta.warnings)  # reading's: repairs, holes, gaps
    robot = _model(model, log, lock)
    warnings.extend(robot.warnings)
    log, implausible = mask_implausible(log, robot)
    warnings.extend(implausible)  # (also in the masked log's meta)
    prm, prm_label = resolve_params(params, log)
    friction = None
    logged = logged_estimator(log, robot.legs) if preset == "quad-sdk" else None
    if logged is not None:
        # the robot ran this variant: the preset's defaults become the variant's (options win)
        gain = logged.gain if gain is None else gain
        window_ms = logged.window_ms if window_ms is None else window_ms
        if logged.coulomb_nm is not None and logged.viscous_nms is not None:
            coded = (np.allclose(logged.coulomb_nm, per_joint(QUAD_SDK_FRICTION_F, log.joints,
                                                              robot.legs, "friction"))
                     and np.allclose(logged.viscous_nms, per_joint(
                         QUAD_SDK_FRICTION_V, log.joints, robot.legs, "friction")))
            if not coded:
                friction = Friction(logged.coulomb_nm, logged.viscous_nms,
                                    f"the log's estimator variant ({logged.variant})",
                                    sign_at_zero=-1.0)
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
    if not friction_viscous:
        if preset != "quad-sdk" or (friction is not None and friction.source == "params"):
            raise ReplayError("dropping the viscous friction term is a what-if of the quad-sdk "
                              "preset's friction compensation (without --params)")
        coulomb = (friction.coulomb if friction is not None else
                   per_joint(QUAD_SDK_FRICTION_F, log.joints, robot.legs, "friction"))
        friction = Friction(coulomb, np.zeros(len(log.joints)),
                            "quad-sdk without its viscous term", sign_at_zero=-1.0)
    legs = {k: list(v) for k, v in robot.legs.items()}
    logged_stream = log.stream("observer_logged")
    has_logged = logged_stream is not None and len(logged_stream) > 0
    auto = preset == "quad-sdk" and (
        (isinstance(torque_factor, str) and torque_factor == "auto")
        or (torque_factor is None and bool(has_logged))
    )
    if isinstance(torque_factor, str) and torque_factor == "auto" and not auto:
        raise ReplayError("--torque-factor auto needs --preset quad-sdk and a log with the "
                          "robot's logged estimates (body_force/joint_torques)")
    if auto:
        torque_factor, factor_source = None, "auto"
    elif torque_factor is not None:
        factor_source = "option"
    else:
        factor_source = "Quad-SDK default" if preset == "quad-sdk" else "preset default"
    # the robot's own estimator model, unless a model or parameters are given (what-if runs)
    dynamics = ("quad-sdk-estimator"
                if preset == "quad-sdk" and model is None and prm is None else "model")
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
        dynamics=dynamics,
    )
    fit = None
    if auto:
        fit = fit_torque_factor(log, robot, cfg, ph,
                                **({"policy": logged.policy} if logged is not None else {}))
        if fit is not None:
            cfg = replace(cfg, torque_factor=fit.factor.copy())
            worst = float(np.max(fit.residual_rms_nm)) if fit.ticks else float("nan")
            factor_source = (f"auto: fitted to the logged estimates on {fit.ticks} ticks "
                             f"(residual ≤ {worst:.3g} Nm RMS per joint)")
            if not worst <= AUTO_RESIDUAL_NM:
                warnings.append(
                    f"--torque-factor auto: no factor reproduces the logged estimates (residual "
                    f"up to {worst:.3g} Nm RMS): the estimator that logged them is not the one "
                    "replayed (its model, plan timing or rules differ)"
                )
    est = observe(log, robot, cfg, ph, ticks=ticks)
    warnings.extend(coverage_warnings(log, cfg, ph))
    toes = estimator_toe_forces(est, log) if cfg.dynamics == "quad-sdk-estimator" else None
    if est.restarts.size > 1:
        warnings.append(
            f"{len(est.gaps)} gaps in the joint samples: the observer restarted "
            f"after each (longest {max(b - a for a, b in est.gaps):.3f} s)"
        )
    vs_logged = compare_logged(est, log, robot.legs)
    if vs_logged is not None:
        # the policy whose estimates are the robot's own: the log's variant says, else swing
        vs_logged["robot_policy"] = logged.policy if logged is not None else "swing"
        vs_logged["robot_variant"] = logged.variant if logged is not None else None
    return ReplayResult(
        log_path=log.meta.path,
        model=robot.name,
        params=prm_label,
        estimate=est,
        phases=ph,
        legs=legs,
        vs_logged=vs_logged,
        vs_truth=compare_truth(est, log, ph),
        early_swing_bias=early_swing_bias(est, ph, log),
        start_ns=int(log.start_ns),
        torque_factor_source=factor_source,
        torque_factor_fit=None if fit is None else fit.to_dict(),
        toe_forces=toes,
        vs_logged_toe_forces=None if toes is None else compare_toe_forces(est, toes, log),
        warnings=warnings,
    )

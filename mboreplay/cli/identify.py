"""`mboreplay identify`: physically consistent inertial, friction and armature identification.

A thin layer over identification.identify: logs in; a summary, validation, a parameter file
and a URDF out. Importing it registers the `[identify]` configuration section (identification's
options module does, on import), so that every command, `config show` too, knows that section.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import typer
from rich.table import Table

from identification.options import IdentifyOptions
from mboreplay.cli.common import (
    ALLOW_PARTIAL,
    AS_JSON,
    DISTRO,
    LOCK,
    MSG_DIR,
    NO_CACHE,
    PROFILE,
    STATE,
    STRICT,
    err_console,
    print_json,
    read_choices,
)
from mboreplay.cli.progress import status

if TYPE_CHECKING:
    from mboreplay.params import Params


def _fmt(v: float | None, spec: str = ".4g") -> str:
    return "-" if v is None or not np.isfinite(v) else format(v, spec)


def leg_order(names: list[str], legs: dict[str, list[str]]) -> list[str]:
    """`names` in leg order (FL, BL, FR, BR) and joint order (abad, hip, knee), the rest after.

    The identification runs in the model's tree order (`10, 4, 5, 11, …` on Spirit); its
    tables and parameter file follow the replay's order and names instead.
    """
    by_leg = [j for joints in legs.values() for j in joints if j in names]
    return by_leg + [j for j in names if j not in by_leg]


def _ordered_params(params: Params, order: list[str]) -> Params:
    """The same parameters with bodies and joints in `order` (for the YAML file)."""
    from mboreplay.params import Params

    def sort(d: dict[str, Any]) -> dict[str, Any]:
        return {k: d[k] for k in [*[j for j in order if j in d], *[j for j in d if j not in order]]}

    return Params(sort(params.bodies), sort(params.joints), sort(params.links),
                  params.provenance)


def _tables(rec: dict[str, Any], legs: dict[str, list[str]]) -> None:
    """Human-readable summary on stderr, joints and bodies in leg order, named as replay does."""
    from mboreplay.cli.replay import joint_labels

    solver = rec["solver"]
    err_console.print(
        f"[bold]{rec['method']}[/]  model {rec['model']}  samples {rec['samples']['train']} train"
        f" / {rec['samples']['test']} test  rank {rec['rank']} of {rec['parameters']}  "
        f"cond {rec['cond']:.3g}  γ {_fmt(rec['gamma'], '.3g')}  {solver['name']} "
        f"({solver.get('settings', 'default')}, {len(solver.get('attempts') or [1])} "
        f"attempt(s)) {solver['status']} {solver['seconds']:.2f} s  "
        f"{'consistent' if rec['consistent'] else '[red]NOT consistent[/]'}"
    )
    joints = Table(
        "joint",
        "σ Nm",
        "RMSE",
        "NRMSE",
        "test RMSE",
        "test NRMSE",
        "c Nm",
        "d Nms/rad",
        "arm kgm²",
        title="joints (RMSE in Nm; train, then test)",
        title_justify="left",
    )
    test = rec["test"] or {"rmse_nm": {}, "nrmse": {}}
    labels = joint_labels([*rec["noise_nm"], *rec["bodies"]], legs)
    for j in leg_order(list(rec["noise_nm"]), legs):
        sigma = rec["noise_nm"][j]
        fr = rec["friction"].get(j, {})
        joints.add_row(
            labels[j],
            _fmt(sigma, ".3f"),
            _fmt(rec["train"]["rmse_nm"][j], ".3f"),
            _fmt(rec["train"]["nrmse"][j], ".3f"),
            _fmt(test["rmse_nm"].get(j), ".3f"),
            _fmt(test["nrmse"].get(j), ".3f"),
            _fmt(fr.get("c"), ".3f"),
            _fmt(fr.get("d"), ".3f"),
            _fmt(rec["armature"].get(j), ".2e"),
        )
    err_console.print(joints)
    bodies = Table(
        "body",
        "link",
        "m kg",
        "COM m",
        "λmin J",
        "identifiable",
        title="bodies (by joint; COM in the joint frame)",
        title_justify="left",
    )
    for b in leg_order(list(rec["bodies"]), legs):
        body = rec["bodies"][b]
        com = " ".join(f"{v:+.3f}" for v in body["com"])
        bad = b in rec["inconsistent_bodies"]
        bodies.add_row(
            labels[b],
            body["link"],
            _fmt(body["mass"], ".3f"),
            com,
            ("[red]" if bad else "") + _fmt(rec["min_eig"][b], ".1e"),
            f"{len(rec['identifiable'][b])}/10",
        )
    err_console.print(bodies)
    if len(rec["methods"]) > 1:
        cmp = Table(
            "method",
            "γ",
            "consistent",
            "test NRMSE",
            "train NRMSE",
            "s",
            title="methods (mean NRMSE over joints)",
            title_justify="left",
        )
        for m, r in rec["methods"].items():
            if "error" in r:
                cmp.add_row(m, "-", f"[red]failed: {r['error']}[/]", "-", "-", "-")
                continue
            te = [v for v in (r["test"] or {"nrmse": {}})["nrmse"].values() if v is not None]
            tr = [v for v in r["train"]["nrmse"].values() if v is not None]
            bad = r["inconsistent_bodies"]
            cmp.add_row(
                m,
                _fmt(r["gamma"], ".2g"),
                "yes" if r["consistent"] else f"[red]no: {', '.join(bad)}[/]",
                _fmt(float(np.mean(te)) if te else None, ".4f"),
                _fmt(float(np.mean(tr)), ".4f"),
                f"{r['solver']['seconds']:.2f}",
            )
        err_console.print(cmp)
    for w in rec["warnings"]:
        err_console.print(f"[yellow]warning:[/] {w}")


def identify(
    logs: list[Path] = typer.Argument(..., help="Logs to identify from."),
    model: str = typer.Option(None, "--model", help="Robot model name or URDF path."),
    method: str = typer.Option(
        None,
        "--method",
        help="geometric, lmi, euclidean, ols, or all (compares them) (default: geometric).",
    ),
    validate: list[Path] = typer.Option([], "--validate", help="A validation log (repeat)."),
    holdout: float = typer.Option(
        None, "--holdout", help="Test on the last fraction F of logs (default 0)."
    ),
    friction: str = typer.Option(
        None,
        "--friction",
        help="coulomb-viscous (default), coulomb-viscous-offset or none.",
    ),
    armature: bool = typer.Option(
        None,
        "--armature/--no-armature",
        help="Identify the armature (default), else use the model's.",
    ),
    tie: bool = typer.Option(
        None, "--tie/--no-tie", help="One friction and armature per joint type across legs."
    ),
    gamma: float = typer.Option(None, "--gamma", help="Fixed γ (default: the discrepancy rule)."),
    filter_kind: str = typer.Option(None, "--filter", help="butter (default) or savgol."),
    cutoff: float = typer.Option(None, "--cutoff", help="Low-pass cutoff, Hz (butter; 10)."),
    window: float = typer.Option(None, "--window", help="Savitzky-Golay window, s (0.1)."),
    decimate: float = typer.Option(
        None, "--decimate", help="Rate kept after filtering, Hz (50)."
    ),
    v_min: float = typer.Option(None, "--v-min", help="Drop rows slower than this, rad/s (0.05)."),
    ellipsoids: bool = typer.Option(
        None, "--ellipsoids/--no-ellipsoids",
        help="Bounding ellipsoids from the URDF geometry (default: off).",
    ),
    solver: str = typer.Option(None, "--solver", help="CLARABEL (default) or SCS."),
    allow_inaccurate: bool = typer.Option(
        False, "--allow-inaccurate", help="Accept optimal_inaccurate solves (with a warning)."
    ),
    out: Path = typer.Option(None, "--out", help="Write the parameters (YAML)."),
    urdf_out: Path = typer.Option(None, "--urdf-out", help="Write a URDF with them."),
    profile: str = PROFILE,
    lock: list[str] = LOCK,
    msg_dir: list[Path] = MSG_DIR,
    distro: str = DISTRO,
    allow_partial: bool = ALLOW_PARTIAL,
    strict: bool = STRICT,
    no_cache: bool = NO_CACHE,
    as_json: bool = AS_JSON,
) -> None:
    """Identify inertial, friction and armature parameters (physically consistent)."""
    from mboreplay.atomic import check_output_dir
    from mboreplay.config import pick

    check_output_dir(out)
    check_output_dir(urdf_out, "--urdf-out")
    ch = read_choices(profile, msg_dir, distro, allow_partial, no_cache, model, lock,
                      strict=strict)
    cfg = STATE.config
    flags = {
        "method": method, "friction": friction, "armature": armature, "tie": tie,
        "gamma": gamma, "holdout": holdout, "v_min": v_min, "ellipsoids": ellipsoids,
        "solver": solver.upper() if solver is not None else None,
        "allow_inaccurate": allow_inaccurate or None, "filter": filter_kind,
        "cutoff_hz": cutoff, "window_s": window, "decimate_hz": decimate,
    }
    section = {key: pick(flag, cfg, "identify", key) for key, flag in flags.items()}
    if validate and holdout is None:  # --validate takes the place of a configured holdout
        section["holdout"] = 0.0  # (with --holdout too, it is an error)
    options = IdentifyOptions.from_config(section)
    from identification.identify import identify as run_identification
    from identification.urdf_out import write_urdf
    from mboreplay.plausibility import mask_implausible
    from mboreplay.robot import model_for_log

    train = [ch.read(path) for path in logs]
    tests = [ch.read(path) for path in validate]
    robot = model_for_log(ch.model, train[0], lock=ch.locks)
    masked = [mask_implausible(log, robot) for log in [*train, *tests]]
    train, tests = [m[0] for m in masked[: len(train)]], [m[0] for m in masked[len(train) :]]
    with status(f"identifying from {len(train)} log(s) ({options.method})"):
        result = run_identification(train, robot, options, validate=tests)
    rec = result.to_dict()
    # reading's warnings (repairs, holes) and the masked implausible samples come first
    rec["warnings"] = [w for log in [*train, *tests] for w in log.meta.warnings] + list(
        rec.get("warnings", []))
    legs = {leg: list(joints) for leg, joints in robot.legs.items()}
    params = result.params()
    params = _ordered_params(params, leg_order([*params.joints, *params.bodies], legs))
    if out is not None:
        rec["out"] = str(params.save(out))
    if urdf_out is not None:
        written = write_urdf(robot, params, urdf_out)
        rec["urdf_out"] = {
            "path": str(written.path),
            "bodies": written.bodies,
            "attached": written.attached,
            "max_error": written.max_error,
            "warnings": written.warnings,
        }
        rec["warnings"] += written.warnings
    if as_json:
        print_json(rec)
    else:
        _tables(rec, legs)
    if out is not None:
        err_console.print(f"wrote {rec['out']} ({len(params.bodies)} bodies' inertias, "
                          f"{len(params.joints)} joints' friction and armature)", markup=False)
    if urdf_out is not None:
        err_console.print(f"wrote {rec['urdf_out']['path']} (URDF with "
                          f"{len(rec['urdf_out']['bodies'])} bodies' identified inertias)",
                          markup=False)

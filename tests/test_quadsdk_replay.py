"""`--preset quad-sdk` is Quad-SDK's estimator as its code runs, on its own known answer.

`thirdparty/quad-sdk/estimator_reference_free.csv` is what the source's estimator computes, tick
by tick, on `estimator_input_free.bag` (DOMAIN.md §3a). The bounds are issue 10's: 1e-6 Nm RMS
and 1e-5 Nm at worst per joint (measured 7.3e-8 and 2.4e-7: the source's own float noise and
its generated closed forms against pinocchio); the planned contact must be equal exactly.
"""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from mboreplay.errors import ConfigError
from mboreplay.ingest import ingest
from mboreplay.observer import make_config
from mboreplay.replay import replay

NAMES = ["8", "0", "1", "9", "2", "3", "10", "4", "5", "11", "6", "7"]
LEGS = ("FL", "BL", "FR", "BR")
SOURCE_K = (0.546, 0.546, 1.092)


@pytest.fixture(scope="module")
def known(thirdparty: Path) -> tuple[Path, list[dict[str, str]]]:
    bag = thirdparty / "quad-sdk" / "estimator_input_free.bag"
    ref = thirdparty / "quad-sdk" / "estimator_reference_free.csv"
    if not bag.is_file() or not ref.is_file():
        pytest.skip(f"{bag} or {ref} is absent")
    with ref.open() as f:
        return bag, list(csv.DictReader(f))


def test_the_preset_equals_the_source_end_to_end(known: tuple[Path, list[dict[str, str]]],
                                                 tmp_path: Path) -> None:
    bag, rows = known
    out = tmp_path / "r.csv"
    proc = subprocess.run(
        [sys.executable, "-m", "mboreplay", "replay", str(bag), "--preset", "quad-sdk",
         "--reset", "swing", "--torque-factor", ",".join(map(str, SOURCE_K)), "--out",
         str(out), "--json"],
        capture_output=True, text=True, check=False,
    )
    assert proc.returncode == 0, proc.stderr
    rec = json.loads(proc.stdout)
    assert rec["observer"]["dynamics"] == "quad-sdk-estimator"
    assert rec["observer"]["window_from"] == "last_stance_tick"
    with out.open() as f:
        got = list(csv.DictReader(f))
    assert len(got) == len(rows)
    start = int(rows[0]["stamp_ns"])
    stamps = np.array([int(r["stamp_ns"]) - start for r in rows]) * 1e-9
    np.testing.assert_allclose([float(r["time"]) for r in got], stamps, rtol=0, atol=1e-12)
    ours = np.array([[float(r[f"tau_ext.swing.{n}"]) for n in NAMES] for r in got])
    theirs = np.array([[float(r[f"r.{n}"]) for n in NAMES] for r in rows])
    err = ours - theirs
    assert np.sqrt(np.mean(err**2, axis=0)).max() < 1e-6
    assert np.abs(err).max() < 1e-5
    for leg in LEGS:
        assert [int(r[f"contact.{leg}"]) for r in got] == [int(r[f"contact.{leg}"]) for r in rows]


def test_auto_recovers_the_sources_factor(known: tuple[Path, list[dict[str, str]]]) -> None:
    """With the source's own estimates as the logged ones, auto finds MO_ktau to 1e-6."""
    bag, rows = known
    log = ingest(bag, use_cache=False)
    logged = log.streams["observer_logged"]
    start = log.start_ns
    ticks = np.array([int(r["stamp_ns"]) - start for r in rows]) * 1e-9
    np.testing.assert_allclose(logged.t, ticks, rtol=0, atol=1e-12)
    cols = [logged.columns.index(n) for n in NAMES]
    tau = np.empty((len(rows), len(logged.columns)))
    tau[:, cols] = [[float(r[f"r.{n}"]) for n in NAMES] for r in rows]
    log.streams["observer_logged"] = replace(logged, fields={"tau": tau})
    res = replay(log, preset="quad-sdk", policies=["swing"])
    fit = res.torque_factor_fit
    assert fit is not None and fit["ticks"] == len(rows)
    expected = dict(zip(NAMES, np.tile(SOURCE_K, 4).tolist(), strict=True))
    for name, k in fit["factor"].items():
        assert abs(k - expected[name]) < 1e-6, (name, k)
    assert max(fit["residual_rms_nm"].values()) < 1e-6
    assert res.torque_factor_source.startswith("auto")
    assert not [w for w in res.warnings if "auto" in w]
    # and the bag's own logged estimates are not the source's: auto says so
    other = replay(ingest(bag, use_cache=False), preset="quad-sdk", policies=["swing"])
    assert any("no factor reproduces the logged estimates" in w for w in other.warnings)


def test_exact_has_no_quirk_and_the_estimator_model_is_quad_sdk_only() -> None:
    with pytest.raises(ConfigError, match="quad-sdk-estimator"):
        make_config("exact", ("a",), {}, dynamics="quad-sdk-estimator")
    legs = {leg: (f"{leg}0", f"{leg}1", f"{leg}2") for leg in LEGS}
    joints = [j for leg in LEGS for j in legs[leg]]
    cfg = make_config("exact", joints, legs)
    assert cfg.dynamics == "model" and cfg.window_from == "lift_off" and not cfg.wait_for_plan
    assert cfg.friction.sign_at_zero == 0.0
    quad = make_config("quad-sdk", joints, legs)
    assert quad.friction.sign_at_zero == -1.0 and quad.window_from == "last_stance_tick"


def test_toe_forces_solve_the_toe_jacobian(known: tuple[Path, list[dict[str, str]]],
                                           tmp_path: Path) -> None:
    """toe_force columns are f with J_MOᵀ·f = r, J_MO from pinocchio on the estimator's leg."""
    from mboreplay.outputs import write_output
    from mboreplay.quadsdk_leg import TOE_FRAME, estimator_leg, mirror_sign

    bag, rows = known
    log = ingest(bag, use_cache=False)
    res = replay(log, preset="quad-sdk", policies=["swing"], torque_factor=list(SOURCE_K))
    assert res.toe_forces is not None and res.toe_forces["swing"].shape == (len(rows), 4, 3)
    table = res.table()
    est = res.estimate
    rng = np.random.default_rng(0)
    checked = 0
    for k in rng.choice(len(est.t), 40, replace=False):
        for leg in LEGS:
            cols = [est.joints.index(j) for j in est.legs[leg]]
            q_obs = log.q[est.sample[k], cols] * est.config.signs[cols]
            jac = estimator_leg(mirror_sign(leg)).point_jacobian(q_obs, TOE_FRAME)
            r = est.tau_ext["swing"][k, cols]
            if np.linalg.cond(jac) > 1e6:
                continue
            want = np.linalg.solve(jac.T, r)
            got = [table[f"toe_force.swing.{leg}.{a}"][k] for a in "xyz"]
            np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9)
            checked += 1
    assert checked > 100
    with np.load(write_output(res, tmp_path / "r.npz")) as npz:
        assert "toe_force.swing.BR.z" in npz.files

"""What identification writes: the parameter file, the URDF with identified inertials, and the
`mboreplay identify` command (JSON on stdout, exit codes)."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from identification.consistency import check_body
from identification.excitation import fourier_excitation
from identification.identify import IdentifyOptions, identify
from identification.inertia import phi_from_urdf_inertial, transform_phi
from identification.synthetic import SensorModel, measure, perturbed_truth
from identification.urdf_out import write_urdf
from mboreplay.log import JointLog
from mboreplay.params import JointParams, Params
from mboreplay.robot import RobotModel

# 17-digit floats written and parsed back, and a few transform compositions: ~1e-15
# relative; the writer itself checks to 1e-9.
RELOAD = 1e-12


@pytest.fixture(scope="module")
def spirit() -> RobotModel:
    return RobotModel.load("spirit")


@pytest.fixture(scope="module")
def short_log(spirit: RobotModel) -> tuple[JointLog, Params]:
    truth = perturbed_truth(spirit, 3, friction=dict.fromkeys(spirit.joint_names, (0.3, 0.03)))
    ex = fourier_excitation(
        spirit,
        12.0,
        500.0,
        base_hz=0.25,
        seed=4,
        amplitude_rad=0.6,
        center={j: 1.0 for j in spirit.joint_names if j in "13570246"},
    )
    return measure(spirit, truth, ex, SensorModel(), seed=5), truth


def _inertials(path: Path) -> dict[str, np.ndarray]:
    """Each link's <inertial> as φ in its own frame, parsed independently of the writer."""
    out = {}
    for link in ET.parse(path).getroot().iter("link"):
        el = link.find("inertial")
        if el is None:
            continue
        o, i = el.find("origin"), el.find("inertia")
        v = {k: float(i.get(k)) for k in ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")}
        inertia = np.array(
            [
                [v["ixx"], v["ixy"], v["ixz"]],
                [v["ixy"], v["iyy"], v["iyz"]],
                [v["ixz"], v["iyz"], v["izz"]],
            ]
        )
        out[link.get("name")] = phi_from_urdf_inertial(
            float(el.find("mass").get("value")),
            [float(x) for x in o.get("xyz").split()],
            inertia,
            [float(x) for x in o.get("rpy", "0 0 0").split()],
        )
    return out


def test_urdf_out_keeps_the_toe_and_reloads_exactly(spirit, short_log, tmp_path) -> None:
    log, _ = short_log
    result = identify([log], spirit, IdentifyOptions())
    params = result.params()
    written = write_urdf(spirit, params, tmp_path / "spirit_id.urdf")
    assert written.max_error < 1e-9 and written.bodies["1"] == "kept"
    assert written.attached["1"] == ["toe0"]
    # pinocchio (not RobotModel) reads back the identified composite bodies
    model = pin.buildModelFromUrdf(str(written.path))
    for j, phi in params.bodies.items():
        got = model.inertias[model.getJointId(j)].toDynamicParameters()
        np.testing.assert_allclose(got, phi, rtol=RELOAD, atol=RELOAD * np.abs(phi).max())
    # the toe keeps its URDF inertial; the lower leg carries the rest of the composite
    before, after = _inertials(spirit.path), _inertials(written.path)
    np.testing.assert_allclose(after["toe0"], before["toe0"], atol=1e-15)
    toe_in_lower = transform_phi(before["toe0"], np.eye(3), np.array([0.206, 0, 0]))
    np.testing.assert_allclose(after["lower0"] + toe_in_lower, params.bodies["1"], atol=1e-12)
    assert check_body(after["lower0"]).consistent
    # armature goes into the transmissions: RobotModel reads it back
    back = RobotModel.load(written.path)
    for j in spirit.joint_names:
        assert back.armature[j] == pytest.approx(params.joints[j].armature, rel=1e-12)
    # the parameter file round-trips and names where it came from
    loaded = Params.load(params.save(tmp_path / "p.yaml"))
    np.testing.assert_array_equal(loaded.bodies["1"], params.bodies["1"])
    prov = loaded.provenance
    assert prov["method"] == "geometric" and prov["gamma"] > 0
    assert prov["filter"]["kind"] == "butter"
    assert prov["tool"].startswith("mboreplay ") and prov["logs"] == [log.meta.path]
    assert loaded.links["1"] == "lower0"


def test_urdf_out_lumps_when_the_rest_would_be_unphysical(spirit, tmp_path) -> None:
    # A composite lighter than the toe alone: composite − toe has negative mass, so the whole
    # composite goes on the lower leg and the toe loses its inertial.
    phi = spirit.dynamic_parameters()["1"].copy()
    light = phi * 0.1
    params = Params({"1": light}, {"1": JointParams(0.0, 0.0, None)})
    written = write_urdf(spirit, params, tmp_path / "lumped.urdf")
    assert written.bodies["1"] == "lumped" and written.warnings
    after = _inertials(written.path)
    assert "toe0" not in after
    np.testing.assert_allclose(after["lower0"], light, atol=1e-14)
    model = pin.buildModelFromUrdf(str(written.path))
    np.testing.assert_allclose(
        model.inertias[model.getJointId("1")].toDynamicParameters(), light, atol=1e-14
    )


def _write_csv(log: JointLog, path: Path) -> Path:
    """The csv profile's default layout: time, <joint>.position/.velocity/.effort."""
    header = ["time"] + [f"{j}.{k}" for j in log.joints for k in ("position", "velocity", "effort")]
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(header)
        for k in range(len(log.t)):
            row = [repr(float(log.t[k]))]
            for i in range(len(log.joints)):
                row += [
                    repr(float(log.q[k, i])),
                    repr(float(log.qd[k, i])),
                    repr(float(log.tau[k, i])),
                ]
            w.writerow(row)
    return path


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "mboreplay", *args], capture_output=True, text=True, check=False
    )


def _in_process(monkeypatch, capsys, *args: str) -> tuple[int, str, str]:
    """The console script's own error policy (common.run), without a new interpreter."""
    from mboreplay.cli import app, common

    monkeypatch.setattr(sys, "argv", ["mboreplay", *args])
    try:
        code = common.run(app)
    except SystemExit as done:
        code = int(done.code or 0)
    out = capsys.readouterr()
    return code, out.out, out.err


def test_cli_identify_json_outputs_and_errors(short_log, tmp_path, monkeypatch, capsys) -> None:
    log, _ = short_log
    path = _write_csv(log, tmp_path / "excite.csv")
    out, urdf = tmp_path / "params.yaml", tmp_path / "id.urdf"
    # end to end through the console entry point, once
    proc = _cli(
        "identify",
        str(path),
        "--model",
        "spirit",
        "--holdout",
        "0.3",
        "--method",
        "all",
        "--json",
        "--out",
        str(out),
        "--urdf-out",
        str(urdf),
    )
    assert proc.returncode == 0, proc.stderr
    rec = json.loads(proc.stdout)
    assert rec["method"] == "geometric" and rec["consistent"] is True
    assert set(rec["methods"]) == {"ols", "lmi", "euclidean", "geometric"}
    assert set(rec["test"]["nrmse"]) == set(log.joints)
    assert rec["out"] == str(out) and rec["urdf_out"]["bodies"]["1"] == "kept"
    params = Params.load(out)
    assert params.provenance["method"] == "geometric"
    assert set(params.bodies) == set(log.joints)
    RobotModel.load(urdf)  # loads
    # human output goes to stderr, nothing to stdout
    code, stdout, stderr = _in_process(
        monkeypatch,
        capsys,
        "identify",
        str(path),
        "--model",
        "spirit",
        "--method",
        "ols",
        "--no-cache",
    )
    assert code == 0 and stdout == "" and "ols" in stderr and "NRMSE" in stderr
    # bad input: exit 2 with one line, before any log is read
    for args in (
        ["--method", "magic"],
        ["--holdout", "1.5"],
        ["--friction", "dry"],
        ["--filter", "kalman"],
    ):
        code, stdout, stderr = _in_process(
            monkeypatch, capsys, "identify", str(path), "--model", "spirit", *args
        )
        assert code == 2, (args, stderr)
        assert stderr.strip().count("\n") == 0 and stderr.startswith("mboreplay:"), stderr
    code, _, stderr = _in_process(monkeypatch, capsys, "identify", str(path))  # CSV: no robot
    assert code == 2 and "--model" in stderr

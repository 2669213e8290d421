"""Identification on the simulation bench's excitation log (issue 5, "simulated recovery").

`logs/excitation.bag`: Spirit on a stand, feet in the air, every joint on a multi-sine; the
plant is MuJoCo with the true parameters (link masses and COMs up to ±20 % off the URDF, joint
friction as MuJoCo friction loss and damping, armature), the sensors noisy (ground_truth/params
records all of it). Nothing here shares code with the bench but the URDF.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from identification.identify import identify
from identification.options import IdentifyOptions
from mboreplay.ingest import ingest
from mboreplay.params import Params
from mboreplay.robot import RobotModel

LOG = Path(__file__).resolve().parents[1] / "logs" / "excitation.bag"
KNEES = ("1", "3", "5", "7")


@pytest.fixture(scope="module")
def bench():
    log = ingest(LOG)
    robot = RobotModel.load("spirit")
    truth = Params.from_dict(log.meta.truth_params["params"])
    result = identify([log], robot, IdentifyOptions(method="geometric", holdout=0.3))
    return log, robot, truth, result


def test_geometric_is_consistent_and_at_the_noise_floor(bench) -> None:
    _, robot, truth, result = bench
    geo = result.best
    assert result.method == "geometric" and geo.consistent
    assert geo.solution.solver.status == "optimal"
    # The floor: the true parameters' own test NRMSE on the same held-out rows (sensor noise
    # and what the rigid-body + Coulomb/viscous model cannot hold of MuJoCo's soft friction
    # loss). The identified set must come within 1.2× of it on every joint.
    _, floor = result.evaluate(truth)
    for j in robot.joint_names:
        assert geo.test.nrmse[j] <= 1.2 * floor.nrmse[j], (j, geo.test.nrmse[j], floor.nrmse[j])
        assert geo.test.nrmse[j] < 0.2  # and the fit explains the torque


def test_knee_coulomb_friction_within_ten_percent(bench) -> None:
    _, _, truth, result = bench
    params = result.params()
    # MuJoCo's friction loss is a soft constraint: below ~0.1 rad/s it acts partly like
    # damping, so the Coulomb + viscous fit puts a few % of c into d (measured −6 to −8 %).
    for j in KNEES:
        rel = params.joints[j].c / truth.joints[j].c - 1.0
        assert abs(rel) < 0.10, (j, rel)


def test_the_dynamics_of_the_masses_are_recovered(bench) -> None:
    # Per-link masses of a fixed-base revolute leg are not identifiable from joint torques
    # (tests/test_identification.py proves it); what they produce is. At the log's held-out
    # poses: gravity torques and the mass matrix (armature included) within 5 % RMS, and
    # closer than the URDF prior (measured: G 1.3 % against the prior's 11 %, M 3.8 % against 7 %).
    log, robot, truth, result = bench
    model, true_model = result.params().apply(robot), truth.apply(robot)
    rows = np.arange(int(0.7 * len(log.t)), len(log.t), 50)
    idx = [robot.v_index[n] for n in log.joints]

    def pose(k: int) -> np.ndarray:
        q = np.zeros(robot.model.nq)
        q[idx] = log.q[k]
        return q

    def rel(a: RobotModel, fn: str) -> float:
        err = [getattr(a, fn)(pose(k)) - getattr(true_model, fn)(pose(k)) for k in rows]
        ref = [getattr(true_model, fn)(pose(k)) for k in rows]
        return float(np.sqrt(np.sum(np.square(err)) / np.sum(np.square(ref))))

    for fn in ("gravity", "mass_matrix"):
        assert rel(model, fn) < 0.05, (fn, rel(model, fn))
        assert rel(model, fn) < rel(robot, fn), (fn, rel(model, fn), rel(robot, fn))

"""Identification on real robot logs (../shared/thirdparty; skipped when absent).

Franka Emika Panda: an excitation run of 21 s at ~1 kHz (Gaz et al. 2019), with the
example-robot-data URDF as prior. Its torques come from link-side joint torque sensors,
after the gearbox, so the rotor inertia is not in them: armature is not identified
(--no-armature). Trained on the first 70 %, tested on the last 30 %.

Kinova Gen3: a 2 s run with continuous joints (cos/sin in pinocchio's q); only that it runs
end to end and gives a consistent model is required.
"""

from __future__ import annotations

from pathlib import Path

from identification.consistency import triangle_inequalities_hold
from identification.identify import IdentifyOptions, identify
from mboreplay.ingest import ingest
from mboreplay.robot import RobotModel


def test_panda_geometric_is_consistent_and_predicts_like_ols(thirdparty: Path) -> None:
    log = ingest(thirdparty / "franka_panda", "franka-text")
    robot = RobotModel.load("panda", joints=log.joints)  # the finger joints get locked
    assert len(robot.joint_names) == 7 and set(robot.locked) == {
        "panda_finger_joint1",
        "panda_finger_joint2",
    }
    res = identify([log], robot, IdentifyOptions(method="all", holdout=0.3, armature=False))
    geo, ols = res.results["geometric"], res.results["ols"]
    assert geo.consistent
    assert all(c.min_eig > 0 for c in geo.checks.values())
    # held-out torque prediction no worse than 1.1× the unconstrained least squares, per joint
    for j in robot.joint_names:
        assert geo.test.nrmse[j] <= 1.1 * ols.test.nrmse[j], (j, geo.test.nrmse, ols.test.nrmse)
    # ols is physically impossible here; the report names the bodies, as the independent
    # triangle-inequality test does
    theta = ols.solution.theta
    impossible = [
        b
        for b in res.layout.bodies
        if not triangle_inequalities_hold(theta[res.layout.body_slice(b)])
    ]
    assert ols.inconsistent_bodies == impossible and impossible
    assert res.to_dict()["methods"]["ols"]["inconsistent_bodies"] == impossible


def test_kinova_gen3_runs_end_to_end(thirdparty: Path) -> None:
    log = ingest(thirdparty / "kinova_gen3" / "RunTrajectory1.csv", "kinova-gen3")
    robot = RobotModel.load(thirdparty / "kinova_gen3" / "kinovaGen3.urdf", joints=log.joints)
    assert len(robot.joint_names) == 7 and robot.nq == 11  # four continuous joints
    res = identify([log], robot, IdentifyOptions(holdout=0.3))
    rec = res.to_dict()
    assert rec["consistent"] and rec["solver"]["status"] == "optimal"
    assert set(rec["train"]["nrmse"]) == set(log.joints)
    # the URDF's shoulder inertia breaks a triangle inequality: the prior is repaired, and said
    assert any("joint_1" in w and "not strictly physical" in w for w in rec["warnings"])

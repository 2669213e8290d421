"""The replay against the simulation bench's truth, on the shipped sample logs (issue 4).

The bench (mboreplay.sim) records the robot's topics from noisy sensors and, beside them, the
truth: the obstacle and floor joint torques from MuJoCo's contact forces, and the true
parameters. The replay shares no observer code with the bench's online estimator.
"""

from __future__ import annotations

from functools import cache
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

from mboreplay.ingest import ingest
from mboreplay.metrics import filtered_truth, held_truth
from mboreplay.quadsdk import JOINT_NAMES
from mboreplay.replay import replay
from mboreplay.robot import RobotModel

LOGS = Path(__file__).resolve().parents[1] / "logs"
WALKING = ("free.bag", "bungee.bag", "bungee_default.bag", "wire.bag", "mixed_rosbag2")
TRUE_BOUND_NM = 0.3  # the bound (test_exact_is_true works out a tighter budget)


@cache
def _replays(name: str) -> tuple:
    log = ingest(LOGS / name)
    return log, replay(log, params="truth"), replay(log)


def _swing_filtered(res, policy: str) -> np.ndarray:
    rec = res.vs_truth["policies"][policy]
    return np.array([rec[j]["swing_rms_filtered"] for j in JOINT_NAMES])


@pytest.mark.parametrize("name", (*WALKING, "excitation.bag"))
def test_quad_sdk_preset_reproduces_the_logged_estimator(name: str) -> None:
    # The bench's estimator and the replay compute the same recursion from the same logged
    # numbers in a different order (tick loop vs batch): only round-off may differ.
    # The replay's preset and the bench's estimator (mboreplay.sim.online_mbo) share only the
    # leg model, which the known answers test on its own.
    log = ingest(LOGS / name)
    res = replay(log, preset="quad-sdk")
    rms = [v["rms"] for v in res.vs_logged["policies"]["swing"].values()]
    assert max(rms) < 1e-6, rms  # issue 10's bound
    assert res.vs_logged["aligned"] == "same ticks"
    assert res.estimate.config.dynamics == "quad-sdk-estimator"
    # `auto` (the default here) finds the bench's factor, 1 (its effort is the motor torque)
    assert res.torque_factor_source.startswith("auto")
    bench = log.meta.truth_params["observer"]["torque_factor"]
    assert np.allclose(bench, 1.0)
    np.testing.assert_allclose(res.estimate.config.torque_factor, 1.0, rtol=0, atol=1e-6)
    # and the toe forces equal the bench's body_force/toe_forces
    toes = res.vs_logged_toe_forces
    assert toes is not None and toes["samples"] == len(log.stream("observer_logged"))
    assert max(v["rms"] for v in toes["policies"]["swing"].values()) < 1e-6  # N


@pytest.mark.parametrize("controller", ["high-step", "knee-forward", "always-retract"])
def test_quad_sdk_preset_on_the_other_controllers(controller: str, tmp_path: Path) -> None:
    pytest.importorskip("mujoco")
    from mboreplay.sim.run import RunOptions, simulate

    path = tmp_path / f"{controller}.bag"
    simulate(RunOptions("bungee", controller, duration_s=2.5), path, "bag")
    res = replay(ingest(path), preset="quad-sdk")
    rms = [v["rms"] for v in res.vs_logged["policies"]["swing"].values()]
    assert max(rms) < 1e-6, (controller, rms)


def _white_noise_floor_nm(log) -> np.ndarray:
    """The swing RMS that the injected sensor noise alone leaves in τ̂, per joint.

    r = K(p − p̂) passes K·M(q)·δq̇ straight through (σ_q̇ per joint, white), and the filter
    passes σ_τ²·K·Δt/2 of the white effort noise (σ_τ = kt·σ_current). M comes from pinocchio
    with the true parameters at the log's swing samples, independently of the replay.
    """
    from mboreplay.params import Params
    from mboreplay.sim.sensors import KT

    truth = log.meta.truth_params
    sensors = truth["sensors"]
    robot = Params.from_dict(truth["params"]).apply(RobotModel.load("spirit"))
    model, data = robot.model, robot.model.createData()
    vi = np.array([robot.v_index[n] for n in JOINT_NAMES])
    gain, dt = 25.0, float(np.median(np.diff(log.t)))
    m2 = np.zeros(12)
    rows = np.arange(0, len(log.t), 25)
    for k in rows:
        qp = np.zeros(model.nq)
        qp[vi] = log.q[k]
        mass = pin.crba(model, data, qp)
        mass = (np.triu(mass) + np.triu(mass, 1).T)[np.ix_(vi, vi)]
        m2 += (mass**2).sum(axis=1)
    m2 /= len(rows)
    sigma_tau = KT * sensors["current_std"]
    return np.sqrt(gain**2 * m2 * sensors["velocity_std"] ** 2 + sigma_tau**2 * gain * dt / 2)


@pytest.mark.parametrize("name", WALKING)
def test_exact_is_true(name: str) -> None:
    """`--preset exact` with the true parameters, against the whole contact truth (obstacles
    and floor) through the observer's own filter with the policy's resets."""
    log, true, prior = _replays(name)
    assert true.vs_truth["reference"].endswith("ground_truth/ground_joint_torques")
    floor = _white_noise_floor_nm(log)
    # The budget, per joint in swing: the white sensor noise computed above (0.02–0.03 Nm);
    # the Coulomb term of the noisy velocity, c·(sign(q̇ + δ) − sign(q̇)), which the filter
    # smooths (c ≤ 0.45 Nm on the knee, and it flips only near velocity reversals: ≲ 0.1 Nm);
    # the first-order hold of the tick-averaged effort and truth against the PD torque's
    # variation inside the 2 ms tick (a few 0.01 Nm); the fixed-base assumption against the
    # torso's acceleration on the gantry (≈ 0.05 Nm, from MuJoCo's mass matrix). In
    # quadrature ≲ 0.15 Nm: the test holds 0.2, the issue asks 0.3 (measured 0.04–0.13).
    for policy in ("none", "match"):
        err = _swing_filtered(true, policy)
        assert np.all(err <= 0.2), (name, policy, err)
        assert np.all(err >= 0.8 * floor), (name, policy, err, floor)  # the noise is there
        # With the URDF prior (lighter shanks, none of the true friction) the error is larger
        # on every joint, and the JSON reports it.
        assert np.all(_swing_filtered(prior, policy) > err), (name, policy)


@pytest.mark.parametrize("name", WALKING)
def test_exact_is_true_in_stance_against_the_floor_truth(name: str) -> None:
    # In stance the external torque is the floor's, 1–11 Nm RMS per joint; the observer with
    # the true parameters follows its filtered value to 1–3 % (measured 0.13–0.16 Nm at
    # worst): the swing budget above, with the torso's acceleration larger under load. The
    # bound, 0.3 Nm, is 3 % of the knee's 10 Nm.
    log, true, _ = _replays(name)
    for policy in ("none", "swing", "match"):
        rec = true.vs_truth["policies"][policy]
        err = np.array([rec[j]["stance_rms_filtered"] for j in JOINT_NAMES])
        assert np.all(err < 0.3), (name, policy, err)
    # The floor's share is what the estimate follows there: against the obstacles alone the
    # stance error would be the whole stance torque.
    est = true.estimate
    obstacles, _ = held_truth(est, log.stream("truth_tau_ext"), "truth_tau_ext")
    off = est.tau_ext["none"] - filtered_truth(est, obstacles, true.phases, "none")
    stance = np.column_stack([np.repeat(est.stance[leg][:, None], 3, axis=1) for leg in est.legs])
    stance &= (est.t > 0.5)[:, None]
    assert all(np.sqrt(np.mean(off[stance[:, j], j] ** 2)) > 1.0 for j in range(12))


@pytest.mark.parametrize("name", ["free.bag", "bungee_default.bag", "wire.bag"])
def test_exact_is_true_with_swing_rezeroing_in_plain_walking(name: str) -> None:
    # `swing` restarts with p̂ = 0 at the window's end (DOMAIN.md §3), so r starts at K·p there:
    # a designed transient that the policy-aware reference does not hold. In plain swings it
    # is small; the underbrush controller's carry-over retraction (the hip at 15 rad/s when
    # the window ends) makes it K·M·q̇ ≈ 25·0.01·15 ≈ 4 Nm, see test_fig6_underbrush below
    # (measured 0.71 Nm swing RMS on the hips of the underbrush logs).
    _, true, _ = _replays(name)
    err = _swing_filtered(true, "swing")
    assert np.all(err <= TRUE_BOUND_NM), (name, err)


@pytest.mark.parametrize("name", ["free.bag", "bungee_default.bag", "wire.bag"])
def test_fig6_swing_rezeroing_cuts_the_early_swing_bias(name: str) -> None:
    _, true, _ = _replays(name)
    bias = true.early_swing_bias
    assert bias["basis"].endswith("truth_tau_ground is zero in the window")
    assert bias["swings"] >= 20
    b = bias["policies"]
    assert b["none"] > 0.8  # the stance torque leaking into early swing, Nm
    assert b["none"] >= 5 * b["swing"], (name, b)
    assert b["none"] >= 5 * b["match"], (name, b)


@pytest.mark.parametrize("name", ["bungee.bag", "mixed_rosbag2"])
def test_fig6_underbrush(name: str) -> None:
    # On the underbrush controller's logs many contact-free swings start with the carry-over
    # retraction (the leg was forced down "stuck" the swing before): with the reaction run as
    # Quad-SDK's code runs it (DOMAIN §4: rule 2 then rule 3 in one tick, the positive viscous
    # friction terms of its estimator) that is 27 of 50 on bungee.bag and 11 of 46 on
    # mixed_rosbag2. The leg is fast when the re-zeroing window ends, so `swing` restarts at
    # r = K·p ≈ 4 Nm there, and the cut over all swings is the mix of the two kinds: 2.5× and
    # 4.8×. The JSON splits the swings by how they start (the command signature): the normal
    # ones are cut > 10× (Fig. 6's claim); `match` (p̂ = p, no transient) cuts both.
    _, true, _ = _replays(name)
    bias = true.early_swing_bias
    assert bias["swings"] >= 20
    b = bias["policies"]
    assert b["none"] >= 2 * b["swing"], b
    assert b["none"] >= 5 * b["match"], b
    normal, retracting = bias["by_start"]["normal"], bias["by_start"]["retracting"]
    assert normal["swings"] + retracting["swings"] == bias["swings"]
    assert retracting["swings"] >= 5 and normal["swings"] >= 20
    assert normal["policies"]["none"] >= 10 * normal["policies"]["swing"], normal
    assert retracting["policies"]["swing"] > 0.5  # Nm: the K·p transient, decaying
    assert retracting["policies"]["none"] >= 5 * retracting["policies"]["match"], retracting


def test_contacts_are_detectable_by_a_threshold_after_rezeroing() -> None:
    # Fig. 6's claim: with re-zeroing, a fixed threshold on the positive hip/knee estimate
    # separates the swings that hit an obstacle from the contact-free ones. The bungee log of
    # the default controller (no reaction) has 20 swings with obstacle contact.
    log, true, _ = _replays("bungee_default.bag")
    est, contact = true.estimate, log.stream("truth_contact")
    held, _ = held_truth(est, log.stream("truth_tau_ext"), "truth_tau_ext")
    ideal = filtered_truth(est, held, true.phases, "none")  # obstacle torque through the filter
    free_peaks, hit_peaks = [], []
    for leg, joints in est.legs.items():
        cols = [est.joints.index(n) for n in joints[1:]]  # hip and knee: pushed positive
        touched = np.asarray(contact.fields["contact"])[:, contact.columns.index(leg)]
        for lo, td in true.phases.legs[leg].swings():
            if np.isnan(td):
                continue
            a, b = np.searchsorted(est.t, [lo + 0.030, td])
            ca, cb = np.searchsorted(contact.t, [lo, td])
            peak = float(est.tau_ext["swing"][a:b][:, cols].max())
            truth_peak = float(ideal[a:b][:, cols].max())
            if not touched[ca:cb].any():
                free_peaks.append(peak)
            elif truth_peak > 1.0:  # a contact worth detecting
                hit_peaks.append(peak)
                # the estimate's peak is the filtered truth's, within noise and model error
                assert abs(peak - truth_peak) < 0.4, (leg, lo, peak, truth_peak)
    assert len(hit_peaks) >= 15 and len(free_peaks) >= 30
    threshold = 1.0  # Nm: half of the paper's 2 Nm trigger
    assert max(free_peaks) < threshold < min(hit_peaks), (max(free_peaks), min(hit_peaks))

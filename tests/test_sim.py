"""The simulation bench: its truth is right, its runs are deterministic, its logs ingest."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest

from mboreplay.ingest import ingest
from mboreplay.sim.legs import LegGeometry, fk, ik
from mboreplay.sim.obstacles import Obstacle
from mboreplay.sim.plant import build_plant
from mboreplay.sim.run import RunOptions, simulate
from mboreplay.sim.truth import draw_truth

#: What every bench log carries (tests/test_logs.py checks the shipped samples against it).
ALL_STREAMS = {
    "body",
    "contact_plan",
    "observer_logged",
    "command",
    "truth_tau_ext",
    "truth_tau_ground",
    "truth_contact",
    "mode",
}


def test_obstacle_torques_equal_constraint_forces() -> None:
    """Jᵀ·F from the contact forces equals MuJoCo's own constraint torque on the legs.

    With no joint friction loss and no active joint limit, qfrc_constraint on the leg joints
    is exactly the contacts' torque; with the legs off the ground (a stand), only the bar
    touches them. Agreement to 1e-12 Nm is float round-off.
    """
    bar = Obstacle("bar", "bungee", 0.15, 0.40)  # across both front shins
    plant = build_plant(draw_truth(3), (bar,), stand=True, friction=False)
    m, d = plant.model, plant.data
    q = np.tile([0.0, 0.76, 1.52], 4)
    d.qpos[plant.leg_qpos] = q
    for _ in range(400):
        d.qfrc_applied[plant.leg_dof] = 30 * (q - d.qpos[plant.leg_qpos]) - d.qvel[plant.leg_dof]
        plant.step()
    mujoco.mj_forward(m, d)
    tau, contact, force, floor = plant.contact_truth()
    assert contact.tolist() == [True, False, True, False]
    assert np.abs(tau).max() > 0.05  # the bar really pushes
    np.testing.assert_allclose(tau, d.qfrc_constraint[plant.leg_dof], rtol=0, atol=1e-12)
    # In the observer convention (hip sign −1) an obstacle ahead gives positive hip and knee
    # torques (DOMAIN.md §3), and the bar pushes the shin backwards.
    assert -tau[1] > 0 and tau[2] > 0 and force[0, 0] < 0
    assert not floor.any()  # on the stand no foot reaches the floor


def test_floor_and_obstacle_torques_make_the_whole_contact_torque() -> None:
    """On the gantry the feet stand on the floor and a bar leans on the front shins: the
    obstacle and floor shares together are qfrc_constraint (no friction loss, no limits)."""
    bar = Obstacle("bar", "bungee", 0.15, 0.12)
    plant = build_plant(draw_truth(3), (bar,), friction=False)
    m, d = plant.model, plant.data
    q = np.tile([0.0, 0.76, 1.52], 4)
    d.qpos[plant.leg_qpos] = q
    d.qpos[plant.torso_qpos[1]] = 0.30
    for _ in range(600):
        d.qfrc_applied[plant.leg_dof] = 60 * (q - d.qpos[plant.leg_qpos]) - d.qvel[plant.leg_dof]
        plant.step()
    mujoco.mj_forward(m, d)
    tau, _, _, floor = plant.contact_truth()
    assert np.abs(floor).max() > 1.0  # the feet carry the torso
    np.testing.assert_allclose(tau + floor, d.qfrc_constraint[plant.leg_dof], rtol=0, atol=1e-12)


def test_leg_kinematics_match_pinocchio() -> None:
    from mboreplay.robot import RobotModel

    robot = RobotModel.load("spirit")
    rng = np.random.default_rng(0)
    for i, leg in enumerate(("FL", "BL", "FR", "BR")):
        geom = LegGeometry(i)
        for _ in range(20):
            qs = np.array([rng.uniform(-0.5, 0.5), rng.uniform(0.2, 1.5), rng.uniform(0.4, 2.5)])
            q = np.zeros(robot.nq)
            for name, v in zip(robot.legs[leg], qs, strict=True):
                q[robot.q_index[name]] = v
            np.testing.assert_allclose(
                fk(geom, qs), robot.foot_position(q, leg) - geom.abad_pos, atol=1e-12
            )
            np.testing.assert_allclose(ik(geom, fk(geom, qs)), qs, atol=1e-9)
            back = ik(geom, fk(geom, qs), knee_forward=True)
            assert back[2] < 0
            np.testing.assert_allclose(fk(geom, back), fk(geom, qs), atol=1e-9)


@pytest.fixture(scope="module")
def free_runs(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, dict]:
    base = tmp_path_factory.mktemp("sim")
    opts = RunOptions("free", duration_s=1.5, seed=4, truth_seed=2)
    a, b = base / "a.bag", base / "b.bag"
    summary = simulate(opts, a)
    simulate(opts, b)
    return a, b, summary


def test_free_run_truth_is_zero_and_streams_present(free_runs) -> None:
    a, _, summary = free_runs
    log = ingest(a, use_cache=False)
    assert set(log.streams) >= ALL_STREAMS
    assert not log.streams["truth_tau_ext"].fields["tau"].any()
    assert not log.streams["truth_contact"].fields["contact"].any()
    assert log.rate_hz == pytest.approx(500.0, rel=1e-6)
    assert log.streams["observer_logged"].rate_hz == pytest.approx(250.0, rel=1e-6)
    params = log.meta.truth_params
    assert params["truth_seed"] == 2 and params["observer"]["gain"] == 25.0
    assert summary["obstacles"] == {"total": 0, "cleared": 0}


def test_runs_are_deterministic(free_runs) -> None:
    a, b, _ = free_runs
    la, lb = ingest(a, use_cache=False), ingest(b, use_cache=False)
    for name in ("q", "qd", "tau"):
        np.testing.assert_array_equal(getattr(la, name), getattr(lb, name))
    np.testing.assert_array_equal(
        la.streams["observer_logged"].fields["tau"], lb.streams["observer_logged"].fields["tau"]
    )


def test_simulate_cli_json_and_bad_names(tmp_path: Path) -> None:
    out = tmp_path / "x.mcap"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "mboreplay",
            "simulate",
            "free",
            "--duration",
            "0.3",
            "--format",
            "mcap",
            "--out",
            str(out),
            "--json",
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    summary = json.loads(proc.stdout)
    assert {
        "distance_m",
        "obstacles",
        "success",
        "stuck_at_s",
        "power_free_w",
        "power_obstacles_w",
        "speed_free_mps",
        "speed_obstacles_mps",
        "retractions_per_leg",
        "wall_s",
    } <= set(summary)
    # issue 14 item 2: `--format mcap --out x.mcap` is one standalone MCAP file (it was a
    # rosbag2 directory named x.mcap); a rosbag2 directory is `--format rosbag2`
    assert out.is_file()
    assert ingest(out, use_cache=False).meta.format == "mcap-ros2"
    bad = subprocess.run(
        [sys.executable, "-m", "mboreplay", "simulate", "swamp", "--out", str(tmp_path / "y.bag")],
        capture_output=True,
        text=True,
        check=False,
    )
    assert bad.returncode == 2 and "swamp" in bad.stderr and "bungee" in bad.stderr


def _filtered_truth(log, gait_period_s: float = 0.54) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The obstacle truth (observer convention) at the observer's ticks, passed through the
    observer's own first-order filter (K_O = 25 at 250 Hz, zeroed in the 30 ms re-zero window),
    so the comparison measures estimation error, not the filter's known lag."""
    from mboreplay.sim.gait import Gait

    gait = Gait(period_s=gait_period_s)
    ob, tr = log.streams["observer_logged"], log.streams["truth_tau_ext"]
    truth = tr.fields["tau"][np.searchsorted(tr.t, ob.t)] * np.tile([1, -1, 1], 4)
    prog = np.array([gait.swing_progress(t) for t in ob.t])
    lift = np.array([gait.last_liftoff(t) for t in ob.t])
    lp = np.zeros_like(truth)
    for k in range(1, len(ob.t)):
        lp[k] = lp[k - 1] + 25.0 / 250.0 * (truth[k - 1] - lp[k - 1])
        window = ~np.isnan(prog[k]) & (ob.t[k] - np.nan_to_num(lift[k], nan=-1.0) < 0.03)
        lp[k, np.repeat(window, 3)] = 0.0
    return truth, lp, prog


@pytest.mark.slow
def test_online_mbo_tracks_the_truth_on_a_cord(tmp_path: Path) -> None:
    """The robot's own estimator, fed noisy sensors and Quad-SDK's identified leg model (not
    the bench's true parameters), follows the obstacle torque in swing. Free-swing error on
    this bench is 0.1–0.3 Nm RMS (sensor noise, model error, torso motion); 0.5 Nm bounds it
    while the cord gives > 1 Nm RMS. The filter's window here counts 30 ms from the gait's
    lift-off, within a tick of the estimator's t_up rule; only mid-swing is compared."""
    path = tmp_path / "cord.bag"
    simulate(RunOptions("bungee", "default", duration_s=5.0, seed=1, truth_seed=1), path)
    log = ingest(path, use_cache=False)
    truth, lp, prog = _filtered_truth(log)
    est = log.streams["observer_logged"].fields["tau"]
    t = log.streams["observer_logged"].t
    checked = 0
    for leg in range(4):
        cols = slice(3 * leg + 1, 3 * leg + 3)  # hip and knee
        # Mid-swing: after the re-zero window has settled, before touchdown.
        swing = (t > 1.5) & (prog[:, leg] > 0.15) & (prog[:, leg] < 0.9)
        touching = swing & (np.abs(truth[:, 3 * leg + 1]) > 0.5)
        if touching.sum() < 50:
            continue
        checked += 1
        signal = np.sqrt((truth[touching, cols] ** 2).mean(axis=0))
        error = np.sqrt(((est[touching, cols] - lp[touching, cols]) ** 2).mean(axis=0))
        assert (signal > 1.0).all(), signal
        assert (error < 0.5).all(), (leg, error, signal)
    assert checked >= 1  # a front leg met the cord


@pytest.mark.parametrize("fmt", ["bag", "mcap-ros2"])
def test_recorder_templates_equal_real_serialization(tmp_path: Path, fmt: str) -> None:
    """Every templated message is byte-identical to rosbags' serialization of the same values."""
    from mboreplay.quadsdk import JOINT_NAMES
    from mboreplay.record import LogWriter
    from mboreplay.sim.recorder import Recorder

    rng = np.random.default_rng(5)
    q, qd, eff, kp, kd, pos, vel, ff, tau = rng.normal(size=(9, 12))
    contact = np.array([True, False, False, True])
    force = rng.normal(size=(4, 3))
    body = rng.normal(size=4)
    stamp = 1_700_000_123_456_789_012
    with LogWriter(tmp_path / ("x.bag" if fmt == "bag" else "x.mcap"), fmt) as w:
        rec, b = Recorder(w, "/robot_1"), None
        from mboreplay.quadsdk import Builders

        b = Builders(w.store)
        cases = [
            (
                rec.templates["quad_msgs/msg/RobotState"].fill(
                    {
                        "joints.position": q,
                        "joints.velocity": qd,
                        "joints.effort": eff,
                        "body.pose.position.x": body[0],
                        "body.pose.position.z": body[1],
                        "body.pose.orientation.w": 1.0,
                        "body.twist.linear.x": body[2],
                        "body.twist.linear.z": body[3],
                        "feet.feet.*.contact": contact,
                    },
                    stamp,
                ),
                b.robot_state(
                    stamp,
                    JOINT_NAMES,
                    q,
                    qd,
                    eff,
                    contact=contact,
                    pose=(body[0], 0, body[1], 0, 0, 0, 1),
                    twist=(body[2], 0, body[3], 0, 0, 0),
                ),
                "quad_msgs/msg/RobotState",
            ),
            (
                rec.templates["quad_msgs/msg/LegCommandArray"].fill(
                    {
                        f"leg_commands.*.motor_commands.*.{k}": v
                        for k, v in (
                            ("kp", kp),
                            ("kd", kd),
                            ("pos_setpoint", pos),
                            ("vel_setpoint", vel),
                            ("torque_ff", ff),
                        )
                    },
                    stamp,
                ),
                b.leg_command_array(
                    stamp, kp=kp, kd=kd, pos_setpoint=pos, vel_setpoint=vel, torque_ff=ff
                ),
                "quad_msgs/msg/LegCommandArray",
            ),
            (
                rec.templates["quad_msgs/msg/GRFArray"].fill(
                    {"contact_states": contact, "vectors.*.*": force}, stamp
                ),
                b.grf_array(stamp, contact, forces=force),
                "quad_msgs/msg/GRFArray",
            ),
            (
                rec.templates["sensor_msgs/msg/JointState"].fill({"effort": tau}, stamp),
                b.joint_state(stamp, JOINT_NAMES, np.zeros(12), np.zeros(12), tau),
                "sensor_msgs/msg/JointState",
            ),
        ]
        for raw, msg, msgtype in cases:
            # kp and kd are float32 in MotorCommand: both paths round them the same way.
            assert raw == w.serialize(msg, msgtype), msgtype


def test_vectorised_support_forces_match_the_obstacle_laws() -> None:
    """Plant.support_forces (all bars at once) equals Obstacle.force (one bar) for each kind."""
    from mboreplay.sim.obstacles import SCENARIOS

    bars = (
        *SCENARIOS["bungee"][:2],
        *SCENARIOS["rope"],
        *SCENARIOS["soft"][:1],
        *SCENARIOS["wire"][:1],
    )
    plant = build_plant(draw_truth(None), bars)
    rng = np.random.default_rng(2)
    m, d = plant.model, plant.data
    for _ in range(20):
        for dof in plant.bar_dof:
            d.qpos[m.jnt_qposadr[m.dof_jntid[dof]]] = rng.normal(0, 0.1, 2)
        got = plant.support_forces()
        for j, ob in enumerate(bars):
            want = ob.force(d.qpos[m.jnt_qposadr[m.dof_jntid[plant.bar_dof[j]]]])
            np.testing.assert_array_equal(got[j], want)  # bit for bit: logs must not change


def test_the_command_signature_gives_back_every_retraction(tmp_path) -> None:
    """mboreplay.decisions reads retraction from control/joint_command alone; the bench's
    controller counts its own retractions. The two must agree, leg by leg."""
    from mboreplay.decisions import retracting
    from mboreplay.ingest import ingest
    from mboreplay.quadsdk import legs_of
    from mboreplay.sim.run import RunOptions, simulate

    for controller, scenario in (("always-retract", "free"), ("underbrush", "bungee"),
                                 ("default", "bungee")):
        path = tmp_path / f"{controller}.bag"
        summary = simulate(RunOptions(scenario, controller, duration_s=4.0), path, "bag")
        log = ingest(path, use_cache=False)
        flags = retracting(log, legs_of(log.joints))
        onsets = {leg: int(np.sum(f[1:] & ~f[:-1]) + f[0]) for leg, f in flags.items()}
        assert onsets == summary["retractions_per_leg"], (controller, onsets)
        if controller == "default":
            assert not any(onsets.values())
        elif controller == "always-retract":
            assert all(onsets.values())  # every swing of every leg
        else:
            assert onsets["FL"] and onsets["FR"]  # the front legs reach the first cord by 4 s


def test_bench_estimator_reproduces_the_source_on_its_reference_log(thirdparty: Path) -> None:
    """The bench's OnlineMBO, fed Quad-SDK's reference log message by message, equals what the
    source's estimator computed on it (issue 10's bound: 1e-6 Nm RMS per joint, 1e-5 at worst).

    The log is read with rosbags directly, and the plans with the bench's own LocalPlan: no
    code of the replay's preset is involved. k = MO_ktau here, as the source applies it.
    """
    import csv

    from rosbags.highlevel import AnyReader

    from mboreplay.quadsdk import JOINT_NAMES
    from mboreplay.sim.local_plan import LocalPlan
    from mboreplay.sim.online_mbo import SOURCE_TORQUE_FACTOR, OnlineMBO

    bag = thirdparty / "quad-sdk" / "estimator_input_free.bag"
    ref = thirdparty / "quad-sdk" / "estimator_reference_free.csv"
    if not bag.is_file() or not ref.is_file():
        pytest.skip(f"{bag} or {ref} is absent")

    def ns(stamp) -> int:
        return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)

    events: list[tuple[int, str, object]] = []  # (arrival ns, kind, payload), in bag order
    with AnyReader([bag]) as reader:
        for conn, t_ns, raw in reader.messages():
            if conn.topic.endswith("/state/ground_truth"):
                msg = reader.deserialize(raw, conn.msgtype)
                idx = [list(msg.joints.name).index(n) for n in JOINT_NAMES]
                joints = [np.asarray(getattr(msg.joints, f))[idx]
                          for f in ("position", "velocity", "effort")]
                events.append((t_ns, "state", joints))
            elif conn.topic.endswith("/local_plan"):
                msg = reader.deserialize(raw, conn.msgtype)
                plan = LocalPlan(
                    ns(msg.state_timestamp),
                    np.array([ns(s.header.stamp) for s in msg.states], dtype=np.int64),
                    np.array([[f.contact for f in s.feet.feet] for s in msg.states], dtype=bool),
                )
                events.append((t_ns, "plan", plan))
    events.sort(key=lambda e: e[0])
    with ref.open() as f:
        rows = list(csv.DictReader(f))
    ticks = [int(r["stamp_ns"]) for r in rows]
    expected = np.array([[float(r[f"r.{n}"]) for n in JOINT_NAMES] for r in rows])
    mbo = OnlineMBO(torque_factor=np.array(SOURCE_TORQUE_FACTOR))
    state, plan, k = None, None, 0
    got = np.zeros_like(expected)
    for n, tick in enumerate(ticks):
        while k < len(events) and events[k][0] <= tick:  # a message at the tick counts
            if events[k][1] == "state":
                state = events[k][2]
            else:
                plan = events[k][2]
            k += 1
        assert state is not None
        got[n] = mbo.update(tick, *state, plan)
    err = got - expected
    assert np.sqrt(np.mean(err**2, axis=0)).max() < 1e-6  # Nm RMS per joint
    assert np.abs(err).max() < 1e-5  # Nm at worst


@pytest.mark.parametrize("fmt", ["bag", "mcap-ros2"])
def test_plan_template_equals_real_serialization(tmp_path: Path, fmt: str) -> None:
    """The templated local_plan is byte-identical to Builders.robot_plan's serialization."""
    from mboreplay.quadsdk import Builders
    from mboreplay.record import LogWriter
    from mboreplay.sim.gait import Gait
    from mboreplay.sim.local_plan import LocalPlan
    from mboreplay.sim.recorder import ROBOT_PLAN, Recorder

    start = 1_700_000_000_000_000_000
    with LogWriter(tmp_path / ("x.bag" if fmt == "bag" else "x.mcap"), fmt) as w:
        rec, b = Recorder(w, "/robot_1"), Builders(w.store)
        for stamp in (start, start + 1_234_000_000, start + 2_999_000_000):
            plan = LocalPlan.from_gait(Gait(), stamp, start, 12)
            sent: list[bytes] = []
            rec.w.write_raw = lambda _conn, _t, raw, sent=sent: sent.append(raw)  # type: ignore[method-assign]
            rec.plan(stamp, plan.state_ns, plan.contact)
            want = w.serialize(b.robot_plan(stamp, plan.state_ns, plan.contact), ROBOT_PLAN)
            assert sent == [want]
            assert plan.contact.all() == (stamp == start)  # all stand before the gait starts


def test_plan_reading_takes_the_earlier_state_and_publishes_at_333_hz() -> None:
    """LocalPlan.index: t_now on a state's offset takes that state, just before it the one
    before; the planner publishes on 2 of every 3 control ticks (a 3 ms clock at 500 Hz)."""
    from mboreplay.sim.local_plan import LocalPlan, publishes

    plan = LocalPlan(100, np.array([100, 130, 160]), np.array([[True], [False], [True]]))
    assert [plan.index(t) for t in (99, 100, 129, 130, 159, 160, 10_000)] == [0, 0, 0, 1, 1, 2, 2]
    ticks = [k for k in range(30) if publishes(k, 500)]
    assert len(ticks) == 20 and ticks[:6] == [0, 2, 3, 5, 6, 8]


def test_underbrush_rules_run_in_the_sources_order_on_the_plans_times() -> None:
    """DOMAIN.md §4 on FL, with the plan's t_LO = 0.77 s and t_TD = 1.04 s, then 1.31 / 1.58.

    A knee estimate of 3 Nm over [0.80, 0.92) s enters retraction at 0.80 (rule 2); rule 1
    cannot leave it (knee above 2 Nm) before t_TD − now < t_down forces extension after
    0.905 (rule 3, remembered as stuck). With no estimate at all, the next swing retracts from
    its lift-off (rule 4, t_switch = t_LO) until rule 1 clears it just after t_LO + 0.1 s.
    """
    from mboreplay.sim.controller import ControllerConfig, TrotController
    from mboreplay.sim.gait import Gait
    from mboreplay.sim.local_plan import LocalPlan, horizon_states, publishes

    gait, start = Gait(), 1_700_000_000_000_000_000
    ctrl = TrotController(ControllerConfig.named("underbrush"), gait, start)
    q, body = ctrl.stand_pose(), np.array([0.0, 0.27, 0.0, 0.0])
    retracting, plan = [], None
    for tick in range(250, 730):  # 0.5 s to 1.46 s
        t, stamp = tick / 500, start + tick * 2_000_000
        if publishes(tick, 500) or plan is None:
            plan = LocalPlan.from_gait(gait, stamp, start, horizon_states(gait))
        tau_hat = np.zeros(12)
        tau_hat[2] = 3.0 if 0.80 <= t < 0.92 else 0.0
        cmd, _ = ctrl.command(t, q, np.zeros(12), body, plan, tau_hat)
        if cmd.kp[1] == 0 and cmd.vel_setpoint[1] == -15.0 and cmd.torque_ff[2] == -2.0:
            retracting.append(round(t, 3))
    first = [t for t in retracting if t < 1.2]
    second = [t for t in retracting if t > 1.2]
    assert first[0] == 0.8 and first[-1] == 0.904 and len(first) == 53
    assert second[0] == 1.31 and 1.41 <= second[-1] <= 1.412
    assert len(second) == round((second[-1] - 1.31) * 500) + 1  # one unbroken retraction
    assert ctrl.retractions()[0] == 2

"""The report's Table I numbers against values computed independently.

Two bench runs are simulated here (the rigid beam with the underbrush reaction, and the bungee
cords with the default controller, which gets stuck). Their power and speed are recomputed
from the raw bags, read with rosbags directly (its ROS 1 reader and a type store built from
the bag's own message definitions) with this file's own arithmetic; success and obstacles
cleared come from the bench's own summary, which `simulate` returns from the simulator's state.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest

# DOMAIN.md §1, by joint name: (abad, hip, knee) of FL, BL, FR, BR
KT = {"8": 0.546, "0": 0.546, "1": 1.092, "9": 0.546, "2": 0.546, "3": 1.092,
      "10": 0.546, "4": 0.546, "5": 1.092, "11": 0.546, "6": 0.546, "7": 1.092}
R_OHM = 0.174
#: the always-retract run is the one that tells power conventions apart (its fast retractions
#: make τ and q̇ move together within a tick); it ends before cord C: "not judged"
RUNS = {"rigid.bag": ("rigid", "underbrush", 6.5), "stuck.bag": ("bungee", "default", 5.0),
        "retract.bag": ("bungee", "always-retract", 5.0)}


@pytest.fixture(scope="module")
def bench(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """The two runs, their summaries, and the report over them (its --json record)."""
    pytest.importorskip("mujoco")
    from mboreplay.sim.run import RunOptions, simulate

    base = tmp_path_factory.mktemp("bench")
    logs = base / "logs"
    logs.mkdir()
    summaries = {}
    for name, (scenario, controller, duration) in RUNS.items():
        summaries[name] = simulate(RunOptions(scenario, controller, duration_s=duration),
                                   logs / name, "bag")
    env = {**os.environ, "MBOREPLAY_CACHE_DIR": str(base / "cache")}
    done = subprocess.run([sys.executable, "-m", "mboreplay", "report", str(logs), "--out",
                           str(base / "report"), "--json"], capture_output=True, text=True,
                          env=env, check=False)
    assert done.returncode == 0, done.stderr
    return {"logs": logs, "summaries": summaries, "record": json.loads(done.stdout),
            "out": base / "report"}


def _raw(path: Path) -> dict[str, np.ndarray]:
    """Joint efforts and velocities, the body's x velocity, the obstacle contact and the
    planned contact, from the bag itself (times in s from the first state message)."""
    from rosbags.rosbag1 import Reader
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.EMPTY)
    out: dict[str, list[Any]] = {k: [] for k in ("t", "effort", "velocity", "kt", "vx",
                                                 "t_contact", "contact", "t_plan", "plan")}
    with Reader(path) as reader:
        types: dict[str, Any] = {}
        for c in reader.connections:
            types.update(get_types_from_msg(c.msgdef.data, c.msgtype))
        store.register(types)
        wanted = {"/robot_1/state/ground_truth", "/robot_1/ground_truth/obstacle_contact",
                  "/robot_1/control/grfs"}
        for conn, _, raw in reader.messages([c for c in reader.connections
                                            if c.topic in wanted]):
            msg = store.deserialize_ros1(raw, conn.msgtype)
            stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
            if conn.topic.endswith("state/ground_truth"):
                out["t"].append(stamp)
                out["effort"].append(np.asarray(msg.joints.effort))
                out["velocity"].append(np.asarray(msg.joints.velocity))
                out["kt"].append(np.array([KT[n] for n in msg.joints.name]))
                out["vx"].append(msg.body.twist.linear.x)
            elif conn.topic.endswith("obstacle_contact"):
                out["t_contact"].append(stamp)
                out["contact"].append(np.asarray(msg.contact_states, dtype=bool))
            else:
                out["t_plan"].append(stamp)
                out["plan"].append(np.asarray(msg.contact_states, dtype=bool))
    t0 = min(out["t"])
    arrays = {k: np.asarray(v) for k, v in out.items()}
    for k in ("t", "t_contact", "t_plan"):
        arrays[k] = (arrays[k] - t0) * 1e-9
    return arrays


def _near(t: np.ndarray, t_flags: np.ndarray, flags: np.ndarray, margin: float) -> np.ndarray:
    """Whether each time is within `margin` of a flagged sample (a direct O(N·M) test)."""
    hits = t_flags[flags]
    if not len(hits):
        return np.zeros(len(t), dtype=bool)
    return np.min(np.abs(t[:, None] - hits[None, :]), axis=1) <= margin + 1e-9


def _independent(raw: dict[str, np.ndarray]) -> dict[str, Any]:
    """Table I's measures of one run, by the report's stated definitions, recomputed."""
    tau, qd, kt = raw["effort"], raw["velocity"], raw["kt"]
    qd_mid = qd.copy()  # the effort is the tick's mean torque: the tick's mean velocity
    qd_mid[1:] = 0.5 * (qd[1:] + qd[:-1])
    power = np.sum(tau * qd_mid + (tau / kt) ** 2 * R_OHM, axis=1)
    lift = raw["t_plan"][np.argmax(~raw["plan"].all(axis=1))]
    walking = raw["t"] > lift + 1.0  # 1 s after the first planned lift-off
    among = _near(raw["t"], raw["t_contact"], raw["contact"].any(axis=1), 0.5)
    free, obst = walking & ~among, walking & among
    return {"power_free_w": power[free].mean(), "power_obstacles_w": power[obst].mean(),
            "speed_free_mps": raw["vx"][free].mean(), "speed_obstacles_mps": raw["vx"][obst].mean(),
            "n_free": int(free.sum()), "n_obst": int(obst.sum()), "power": power}


def test_table_i_numbers_match_the_raw_logs(bench: dict[str, Any]) -> None:
    runs = {r["log"]: r for r in bench["record"]["tables"]["runs"]}
    for name in RUNS:
        mine = _independent(_raw(bench["logs"] / name))  # (all three runs)
        row = runs[f"logs/{name}"]
        assert mine["n_free"] > 200 and mine["n_obst"] > 200  # both splits are populated
        for key in ("power_free_w", "power_obstacles_w"):
            # the same definition on the same samples: equal up to the table's rounding
            # (2 decimals, W)
            assert row[key] == pytest.approx(mine[key], abs=0.005 + 1e-9), (name, key)
        for key in ("speed_free_mps", "speed_obstacles_mps"):
            assert row[key] == pytest.approx(mine[key], abs=0.00005 + 1e-9), (name, key)


def test_success_and_cleared_match_the_bench_summary(bench: dict[str, Any]) -> None:
    runs = {r["log"]: r for r in bench["record"]["tables"]["runs"]}
    for name, summary in bench["summaries"].items():
        row = runs[f"logs/{name}"]
        if summary["why"].startswith("not a failure"):  # the bench ran out of log too
            assert row["success"] is None, (name, row["why"])
        else:
            assert row["success"] is summary["success"], (name, row["why"], summary["why"])
        obstacles = summary["obstacles"]
        assert row["cleared"] == f"{obstacles['cleared']}/{obstacles['total']}"
    # the stuck default run is a failure, not "not judged": it stopped in front of cord A
    assert runs["logs/stuck.bag"]["stopped"] is True
    assert "in front of the obstacle at 0.90 m" in runs["logs/stuck.bag"]["why"]
    table = {r["strategy"]: r for r in bench["record"]["tables"]["table1"]}
    assert table["default"]["success"] == "0/1" and table["default"]["cleared"] == "0/4"
    assert table["default"]["paper"]["success"] == "0/3"
    rigid = {r["obstacle"]: r for r in bench["record"]["tables"]["table2"]}["rigid"]
    assert rigid["success"] == "1/1" and rigid["paper"] == "3/3"


def test_power_and_speed_agree_with_the_bench_summary(bench: dict[str, Any]) -> None:
    """The bench's summary is a second truth for P and v, from the true torque and velocity.

    Its power is exact at the physics' resolution (each 0.5 ms step's torque times the step's
    mean true velocity, plus I²R), averaged per 2 ms tick. The log has each tick's mean torque
    and the noisy velocity at the tick's ends, so the report's midpoint pairing misses the
    within-tick covariance of τ and q̇ (and τ's variation in the I²R term): a discretisation
    error that grows with the joints' accelerations; 2 % bounds it with margin (measured
    0.3–0.8 % on underbrush and always-retract runs through the cords, 0.1 % on the default
    run). What remains is sensor noise (q̇ ± 0.05 rad/s, current ± 0.08 A, both white): a
    bias of 12·σ_I²·R = 0.013 W from the copper term and a random part whose standard error
    over N samples is s/√N with s² = mean Σ_j (τ_j·σ_q̇)² + (k_t·q̇_j·σ_I)² (halved by the
    midpoint's averaging, not counted), bounded at 5 standard errors; plus the masks' one-tick
    offset: the summary's tick k is the log's sample k + 1 (its effort and contact truth are
    stamped at the tick's end), and it splits with its own masks (walking after 1.5 s, within
    250 ticks of a contact); those masks, mapped onto the log's samples, differ from the
    report's in d samples (a handful at the edges), whose effect on the mean is computed here
    exactly and taken out. The speed is the body's velocity at the tick's start (the log's
    sample k), with the body-velocity noise (0.01 m/s); its mask edges are taken out alike.
    """
    from mboreplay.sim.sensors import SensorNoise

    noise = SensorNoise()
    runs = {r["log"]: r for r in bench["record"]["tables"]["runs"]}
    for name, summary in bench["summaries"].items():
        raw = _raw(bench["logs"] / name)
        mine = _independent(raw)
        tau, qd, kt = raw["effort"], raw["velocity"], raw["kt"]
        lift = raw["t_plan"][np.argmax(~raw["plan"].all(axis=1))]
        walking = raw["t"] > lift + 1.0
        among = _near(raw["t"], raw["t_contact"], raw["contact"].any(axis=1), 0.5)
        # the summary's masks per tick k, then on the log's sample k + 1
        touching = raw["contact"].any(axis=1)[np.searchsorted(raw["t_contact"], raw["t"])]
        ticks = np.arange(len(raw["t"]) - 1)
        near_s = np.convolve(touching[1:].astype(float), np.ones(501), mode="same") > 0
        walking_s = ticks * 0.002 > 1.5
        for split, mask, mask_s, n in (
            ("free", walking & ~among, walking_s & ~near_s, mine["n_free"]),
            ("obstacles", walking & among, walking_s & near_s, mine["n_obst"]),
        ):
            # power: the summary's tick k is the log's sample k + 1; speed: the body velocity
            # at the tick's start, the log's sample k
            for key, values, first in ((f"power_{split}_w", mine["power"], 1),
                                       (f"speed_{split}_mps", raw["vx"], 0)):
                on_ticks = mask[first:first + len(mask_s)]
                d = int(np.sum(on_ticks != mask_s))
                assert d <= 6, (name, key, d)  # the masks agree but at their edges
                # what those d samples move: the log's per-sample values over either mask
                aligned = values[first:first + len(mask_s)]
                shift = float(np.mean(aligned[on_ticks]) - np.mean(aligned[mask_s]))
                if key.startswith("power"):
                    s2 = np.mean(np.sum((tau[mask] * noise.velocity_std) ** 2
                                        + (kt[mask] * qd[mask] * noise.current_std) ** 2,
                                        axis=1))
                    bound = (0.02 * abs(summary[key]) + 12 * noise.current_std**2 * R_OHM
                             + 5 * np.sqrt(s2 / n) + 0.005)
                else:  # the body-velocity noise, and the table's rounding
                    bound = 5 * noise.body_vel_std / np.sqrt(n) + 0.00005
                assert abs(runs[f"logs/{name}"][key] - shift - summary[key]) <= bound, (
                    name, key)


@pytest.mark.parametrize("lag", [0.0, 0.5, 0.25])
def test_effort_lag_pairs_the_effort_with_the_velocity_before_its_stamp(lag: float) -> None:
    """`[report] effort_lag_samples`: 0 pairs each effort with the velocity at its own stamp
    (an instantaneous sample), 0.5 with the interval's mean (the bench's tick-mean torque);
    recomputed from the raw bag, sample by sample."""
    from mboreplay.ingest import ingest
    from mboreplay.performance import electrical_power

    path = Path(__file__).resolve().parents[1] / "logs" / "free.bag"
    raw = _raw(path)
    tau, qd, kt = raw["effort"], raw["velocity"], raw["kt"]
    paired = qd.copy()
    paired[1:] = (1 - lag) * qd[1:] + lag * qd[:-1]
    expected = np.sum(tau * paired + (tau / kt) ** 2 * R_OHM, axis=1)
    power = electrical_power(ingest(path), lag)
    assert power is not None
    # the same arithmetic on the same float64 values, summed in another order
    np.testing.assert_allclose(power, expected, rtol=1e-12, atol=1e-9)

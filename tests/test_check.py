"""The offline reaction and `check` against the decisions the bench's controller logged.

The bench (mboreplay.sim) plays the robot: its underbrush controller runs DOMAIN §4 on the
plan and its own estimates, and logs only the command signature. The offline reaction
(mboreplay.reaction) shares no code with it, so agreement tick for tick is a real test of both.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from mboreplay.check import check, logged_estimates, replayed_estimates
from mboreplay.ingest import ingest
from mboreplay.plan import PlanMessages
from mboreplay.quadsdk import JOINT_NAMES, legs_of
from mboreplay.reaction import CARRY_OVER, ENTER, FORCED, LEAVE, ReactionParams, react

LOGS = Path(__file__).resolve().parents[1] / "logs"
LEGS = legs_of(JOINT_NAMES)
TICK_MS = 2.0  # one 500 Hz control tick


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "mboreplay", *args], capture_output=True,
                          text=True, check=False)


def test_logged_estimates_agree_on_every_swing(underbrush_runs: list[Path]) -> None:
    retractions = 0
    for path in underbrush_runs:
        log = ingest(path)
        rec = check(log, LEGS, logged_estimates(log, LEGS))
        assert rec["agreement"] == 1.0, (path.name, rec["mismatches"][:2])
        assert rec["entry_dt_ms"]["max"] is None or rec["entry_dt_ms"]["max"] <= TICK_MS
        assert rec["exit_dt_ms"]["max"] is None or rec["exit_dt_ms"]["max"] <= TICK_MS
        retractions += rec["kinds"]["both"]
    assert retractions > 50  # the logs do retract: agreement is not "neither" everywhere


def test_replayed_estimates_agree(underbrush_runs: list[Path]) -> None:
    for path in underbrush_runs:
        log = ingest(path)
        rec = check(log, LEGS, replayed_estimates(log, LEGS))
        assert rec["agreement"] >= 0.995, (path.name, rec["mismatches"][:2])


def test_rule_order_on_a_made_up_swing() -> None:
    """One leg, one plan: swing 100–400 ms, touchdown at 400 ms, then stance, then a swing.

    The knee estimate crosses 2 Nm at 152 ms (the first 250 Hz message at or after 150 ms;
    rule 2), drops at 300 ms, but t_TD − now < t_down from
    265 ms on, so rule 3 forces extension there and remembers "stuck"; the next swing starts
    retracting by rule 4 for t_up with t_switch = t_LO; rule 1 never fires before the switch.
    """
    ms = 1_000_000
    starts = np.array([0, 100, 400, 600, 900, 1200]) * ms  # the schedule, absolute
    stance = np.array([True, False, True, False, True, True])
    arrival = np.arange(0, 900, 10) * ms  # a fresh plan every 10 ms (stale after 100 ms)
    width = len(starts)
    offsets = np.zeros((len(arrival), width), dtype=np.int64)
    contact = np.zeros((len(arrival), width, 1), dtype=bool)
    n_states = np.zeros(len(arrival), dtype=np.int64)
    for p, a in enumerate(arrival):
        now = int(np.searchsorted(starts, a, side="right")) - 1
        later = starts[now + 1:]
        stamps = np.concatenate([[a], later])
        n_states[p] = len(stamps)
        offsets[p, : len(stamps)] = stamps - a
        offsets[p, len(stamps):] = stamps[-1] - a
        contact[p, : len(stamps), 0] = stance[now:]
    plans = PlanMessages(arrival, arrival.copy(), offsets, n_states, contact, ("FL",))
    ticks = np.arange(0, 900, 2) * ms
    tau_t = np.arange(0, 900, 4) * ms
    knee = np.where((tau_t >= 150 * ms) & (tau_t < 300 * ms), 3.0, 0.0)
    rx = react(ticks, plans, tau_t, {"FL": np.column_stack([np.zeros_like(knee), knee])},
               ReactionParams())
    leg = rx.legs["FL"]
    at = {int(t // ms): k for k, t in enumerate(ticks)}
    assert not leg.retracting[at[150]] and leg.retracting[at[152]]
    assert leg.rule[at[152]] & ENTER
    assert leg.retracting[at[264]] and not leg.retracting[at[266]]  # 400 − 135 = 265 ms
    assert leg.rule[at[266]] & FORCED and leg.stuck[at[266]]
    assert not leg.retracting[at[500]]  # stance: no retraction commanded
    assert leg.retracting[at[600]] and leg.retracting[at[638]] and leg.rule[at[600]] & CARRY_OVER
    assert not leg.rule[at[640]] & CARRY_OVER  # t_up = 40 ms after t_LO = 600 ms
    # rule 1 only after min_switch from t_switch = t_LO, with the knee below 2 Nm
    leave = np.flatnonzero(leg.rule & LEAVE)
    assert len(leave) and ticks[leave[0]] > 700 * ms and not leg.stuck[leave[0]]


def test_a_changed_threshold_lists_mismatches_and_exits_1(tmp_path: Path) -> None:
    proc = _cli("check", str(LOGS / "bungee.bag"), "--tau-contact-start", "3.0", "--json")
    assert proc.returncode == 1, proc.stderr
    rec = json.loads(proc.stdout)
    assert rec["agreement"] < 0.995 and rec["mismatches"]
    why = rec["mismatches"][0]["why"]
    assert {"tick_s", "offline_rule", "hip_nm", "knee_nm", "conditions"} <= set(why)
    same = _cli("check", str(LOGS / "bungee.bag"), "--json")
    assert same.returncode == 0, same.stderr
    assert json.loads(same.stdout)["agreement"] == 1.0
    cfg = tmp_path / "mboreplay.toml"
    cfg.write_text("[reaction]\ntau_contact_start = 3.0\n")
    from_file = _cli("--config", str(cfg), "check", str(LOGS / "bungee.bag"), "--json")
    assert from_file.returncode == 1
    assert json.loads(from_file.stdout)["params"]["tau_contact_start"] == 3.0


def test_the_unexplained_retraction_loop_is_found_and_attributed() -> None:
    """bungee.bag: retractions with no obstacle contact behind them, driven by the fast
    extension times the robot's positive hip viscous coefficient (DOMAIN §3a)."""
    proc = _cli("check", str(LOGS / "bungee.bag"), "--json", "--max-unexplained", "0")
    assert proc.returncode == 1  # there are unexplained ones
    rec = json.loads(proc.stdout)
    ex = rec["explained"]
    assert ex["explained"] > 0 and ex["unexplained"] > 0
    triggers = [u["trigger"] for u in ex["unexplained_retractions"] if u["trigger"]]
    assert triggers
    # at the trigger τ̂ crossed 2 Nm; mostly the hip, extending fast, where the robot's
    # positive viscous coefficient (+0.0451 Nm·s/rad) lifts τ̂_hip by > 0.5 Nm
    for t in triggers:
        assert max(t["tau_hat_nm"].values()) > 2.0
    viscous = [t for t in triggers if t["hip"]["viscous_share_nm"] > 0.5]
    assert len(viscous) >= 0.75 * len(triggers)
    whatif = _cli("check", str(LOGS / "bungee.bag"), "--estimates", "replayed",
                  "--no-viscous", "--json")
    assert whatif.returncode in (0, 1), whatif.stderr
    alt = json.loads(whatif.stdout)
    assert alt["estimates"].endswith("no viscous friction term)")
    assert alt["explained_offline"] is not None

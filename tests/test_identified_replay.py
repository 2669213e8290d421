"""Acceptance: the replay with identified parameters beats the URDF prior against the truth.

The shipped bench logs share one true robot (truth seed 1): `logs/excitation.bag` (legs in the
air, multi-sine) to identify from, and `logs/bungee_default.bag` (trotting through bungee cords,
with the simulator's `ground_truth/obstacle_joint_torques`) to replay on. Everything goes
through the real command line: `mboreplay identify`, then `mboreplay replay` with the
identified parameters, with none (the URDF prior) and with `--params truth`. The errors
compared are `vs_truth.policies.swing.<joint>.swing_rms[_filtered]` (policy `swing`, the
default re-zeroing).

Measured on the logs of this writing (Nm; FL 8 0 1, BL 9 2 3, FR 10 4 5, BR 11 6 7; the truth
is the obstacles' torque plus the floor's):

    swing_rms_filtered  8     0     1     9     2     3     10    4     5     11    6     7
    prior              .185  .137  .381  .130  .138  .387  .159  .128  .373  .130  .164  .346
    identified         .057  .081  .120  .052  .060  .115  .063  .091  .128  .059  .067  .120
    truth              .063  .087  .105  .055  .066  .100  .063  .089  .102  .052  .070  .111

RMS over the joints: prior .246, identified .089 (0.36 of the prior), truth .083.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXCITATION = ROOT / "logs" / "excitation.bag"
BUNGEE = ROOT / "logs" / "bungee_default.bag"
POLICY = "swing"

#: Identified / prior, per joint, on swing_rms_filtered: at most this (measured 0.30–0.71; the
#: worst is the FR hip, 4, the joint the cords load most).
PER_JOINT_RATIO = 0.85
#: Identified / prior, RMS over the joints of swing_rms_filtered (measured 0.36).
AGGREGATE_RATIO = 0.50
#: Identified / prior on the raw swing_rms, RMS over joints: no worse than this (measured 1.01).
RAW_AGGREGATE_RATIO = 1.05


def _cli(*args: str, cwd: Path, cache: Path) -> dict[str, Any]:
    """`python -m mboreplay ARGS --json` in a clean directory (no mboreplay.toml); its JSON."""
    env = {**os.environ, "MBOREPLAY_CACHE_DIR": str(cache)}
    proc = subprocess.run(
        [sys.executable, "-m", "mboreplay", *args, "--json"],
        capture_output=True,
        text=True,
        check=False,
        cwd=cwd,
        env=env,
    )
    assert proc.returncode == 0, f"mboreplay {' '.join(args)}: {proc.stderr.strip()}"
    return json.loads(proc.stdout)


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, dict[str, Any]]:
    """identify on the excitation log, then the three replays on the bungee log (once)."""
    work = tmp_path_factory.mktemp("identified_replay")
    cache = work / "cache"
    params = work / "params.yaml"
    ident = _cli(
        "identify", str(EXCITATION), "--method", "geometric", "--out", str(params),
        cwd=work, cache=cache,
    )
    return {
        "identify": ident,
        "prior": _cli("replay", str(BUNGEE), cwd=work, cache=cache),
        "identified": _cli("replay", str(BUNGEE), "--params", str(params), cwd=work, cache=cache),
        "truth": _cli("replay", str(BUNGEE), "--params", "truth", cwd=work, cache=cache),
    }


def _swing(rec: dict[str, Any], key: str) -> dict[str, float]:
    """Per joint, vs_truth.policies.swing.<joint>.<key>."""
    assert rec["vs_truth"] is not None, "the bungee log carries no truth"
    return {j: v[key] for j, v in rec["vs_truth"]["policies"][POLICY].items()}


def _rms(values: dict[str, float]) -> float:
    return math.sqrt(sum(v * v for v in values.values()) / len(values))


def test_identification_ran(runs: dict[str, dict[str, Any]]) -> None:
    ident = runs["identify"]
    assert ident["method"] == "geometric" and ident["consistent"]
    assert Path(ident["out"]).is_file()
    assert runs["identified"]["params"] == ident["out"]
    assert runs["prior"]["params"] is None and runs["truth"]["params"] == "truth"


def test_identified_beats_prior_in_swing(runs: dict[str, dict[str, Any]]) -> None:
    # swing_rms_filtered (the error beyond the designed 1/K_O lag and re-zeroing) is where the model
    # shows: the identified parameters beat the prior on every joint. Part of the gain is the
    # friction the parameters bring: with no --params the exact preset compensates none.
    prior = _swing(runs["prior"], "swing_rms_filtered")
    ident = _swing(runs["identified"], "swing_rms_filtered")
    assert prior.keys() == ident.keys() and len(prior) == 12
    worse = {j: (ident[j], prior[j]) for j in prior if ident[j] > PER_JOINT_RATIO * prior[j]}
    assert not worse, f"identified vs prior (Nm) above {PER_JOINT_RATIO} of the prior: {worse}"
    assert _rms(ident) <= AGGREGATE_RATIO * _rms(prior)
    # The raw swing_rms is not a per-joint win: it is dominated by the observer's designed lag
    # (and the swing re-zeroing) behind the cords' and the floor's torques, which the prior's
    # model error happens to offset a little (prior .695, identified .702, truth .700 over the
    # joints; on the FL/FR hips and knees the prior is lower than both). So only "no worse".
    raw_prior = _swing(runs["prior"], "swing_rms")
    raw_ident = _swing(runs["identified"], "swing_rms")
    assert _rms(raw_ident) <= RAW_AGGREGATE_RATIO * _rms(raw_prior)


def test_truth_is_as_good_as_identified_within_noise(runs: dict[str, dict[str, Any]]) -> None:
    # The truth is best over the joints (.083 vs .089) but not on every joint: the identified
    # parameters were fitted to this bench's noisy torques, with the replay's own friction
    # model (c·sign(q̇) on the noisy q̇, where the bench has MuJoCo's soft frictionloss), so
    # they may edge out the truth by about the noise. Measured: by at most 0.006 Nm (FL abad
    # and hip, BL hip), against identify's own torque-noise estimate per joint (noise_nm,
    # 0.019–0.045 Nm), the tolerance here.
    noise = runs["identify"]["noise_nm"]
    ident = _swing(runs["identified"], "swing_rms_filtered")
    truth = _swing(runs["truth"], "swing_rms_filtered")
    worse = {j: (truth[j], ident[j], noise[j]) for j in truth if truth[j] > ident[j] + noise[j]}
    assert not worse, f"truth vs identified beyond one noise σ (Nm: truth, identified, σ): {worse}"
    assert _rms(truth) <= _rms(ident) + _rms(noise)
    # and the truth, too, beats the prior
    prior = _swing(runs["prior"], "swing_rms_filtered")
    assert _rms(truth) <= AGGREGATE_RATIO * _rms(prior)

"""Shared fixtures: an isolated cache, the third-party data folder, synthetic logs."""

from __future__ import annotations

import multiprocessing
import os
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import pytest

from mboreplay.record import FORMATS
from mboreplay.sim.synthetic import Written, write_synthetic_log

ROOT = Path(__file__).resolve().parents[1]
THIRDPARTY = ROOT.parent / "shared" / "thirdparty"
SUFFIX = {"bag": ".bag", "mcap-ros1": ".mcap", "mcap-ros2": ".mcap"}


@pytest.fixture(autouse=True)
def _isolated_cache(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch):
    """Every test gets its own empty cache directory, never the user's."""
    monkeypatch.setenv("MBOREPLAY_CACHE_DIR", str(tmp_path_factory.mktemp("cache")))


@pytest.fixture(scope="session")
def thirdparty() -> Path:
    """../shared/thirdparty, or skip: a user's clone does not have it."""
    if not THIRDPARTY.is_dir():
        pytest.skip("../shared/thirdparty is absent (only CI and developers have it)")
    return THIRDPARTY


def log_path(directory: Path, fmt: str, stem: str = "log") -> Path:
    """A path of the right shape for a format (a directory for rosbag2)."""
    return directory / f"{stem}{SUFFIX.get(fmt, '')}"


@pytest.fixture(scope="session")
def synthetic_logs(
    tmp_path_factory: pytest.TempPathFactory,
) -> dict[tuple[str, bool], tuple[Path, Written]]:
    """A 1 s synthetic Quad-SDK log in each format, with both BodyForceEstimate schemas."""
    base = tmp_path_factory.mktemp("synthetic")
    logs = {}
    for fmt in FORMATS:
        for legacy in (False, True):
            path = log_path(base, fmt, f"{fmt}-{'legacy' if legacy else 'current'}")
            logs[(fmt, legacy)] = (
                path,
                write_synthetic_log(path, fmt, duration_s=1.0, legacy_body_force=legacy),
            )
    return logs


def _simulate_underbrush(job: tuple[str, int, Path]) -> Path:
    from mboreplay.sim.run import RunOptions, simulate

    scenario, seed, path = job
    simulate(RunOptions(scenario, "underbrush", duration_s=4.0, seed=seed, truth_seed=seed + 1),
             path, "bag")
    return path


@pytest.fixture(scope="session")
def underbrush_runs(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    """3 seeds of each underbrush scenario (4 s), plus the shipped underbrush logs.

    The 15 runs are independent and deterministic, so they run on every core (2 on CI).
    """
    pytest.importorskip("mujoco")
    base = tmp_path_factory.mktemp("underbrush")
    logs = ROOT / "logs"
    jobs = [(scenario, seed, base / f"{scenario}-{seed}.bag")
            for scenario in ("bungee", "mixed", "rope", "rigid", "soft") for seed in range(3)]
    workers = max(1, min(2, os.cpu_count() or 1))
    with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        simulated = list(pool.map(_simulate_underbrush, jobs))
    return [logs / "bungee.bag", logs / "mixed_rosbag2", *simulated]

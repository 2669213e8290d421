"""Shared fixtures: an isolated cache, the third-party data folder, synthetic logs."""

from __future__ import annotations

import fcntl
import multiprocessing
import os
import shutil
from collections.abc import Callable, Iterator
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import pytest

from mboreplay.record import FORMATS
from mboreplay.sim.synthetic import Written, write_synthetic_log

ROOT = Path(__file__).resolve().parents[1]
THIRDPARTY = ROOT.parent / "shared" / "thirdparty"
SUFFIX = {"bag": ".bag", "mcap-ros1": ".mcap", "mcap-ros2": ".mcap"}


@pytest.fixture(scope="session")
def _shipped_cache(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Path]]:
    """A session's decoded entries of the shipped sample logs, and those logs by hash prefix."""
    from mboreplay.cache import content_hash

    logs = [p for p in (ROOT / "logs").iterdir() if p.suffix == ".bag" or p.is_dir()]
    return tmp_path_factory.mktemp("shipped-cache"), {
        content_hash(p).partition(":")[2][:32]: p for p in logs}


@pytest.fixture(autouse=True)
def _isolated_cache(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch,
                    _shipped_cache: tuple[Path, dict[str, Path]]) -> Iterator[None]:
    """Every test gets its own cache directory, never the user's.

    It is empty but for the shipped sample logs' entries that earlier tests decoded (bz2
    decoding costs 0.24 s per second of log, and dozens of tests read the same 13 read-only
    logs): those are hard links into the session's store, safe because the cache only ever
    replaces a file by renaming a new one over it. Entries of any other file never carry over,
    so a test of a cache miss on its own log still sees one.
    """
    from mboreplay import cache

    shared, prefixes = _shipped_cache
    mine = tmp_path_factory.mktemp("cache")
    for entry in shared.iterdir():
        os.link(entry, mine / entry.name)
    monkeypatch.setenv("MBOREPLAY_CACHE_DIR", str(mine))
    for prefix in {e.name[:32] for e in shared.iterdir()} & prefixes.keys():
        cache.remember(prefixes[prefix])  # hashed before decoding: their entries are found
    yield
    for entry in mine.glob("*.npz") if mine.is_dir() else ():
        if entry.name[:32] in prefixes and not (shared / entry.name).exists():
            os.link(entry, shared / entry.name)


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


def shared_once(factory: pytest.TempPathFactory, name: str,
                make: Callable[[Path], None]) -> Path:
    """A directory `make` fills once per test session, even across pytest-xdist's workers.

    Each worker would otherwise build a session fixture's files itself, at the same time as
    the others, each slowing the rest: the first worker to ask builds them, under a file lock,
    and the others wait for them, then read the same (read-only) files.
    """
    if "PYTEST_XDIST_WORKER" not in os.environ:
        path = factory.mktemp(name)
        make(path)
        return path
    root = factory.getbasetemp().parent / name  # the session's, shared by its workers
    with (root.parent / f"{name}.lock").open("w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not (root / ".done").exists():
            shutil.rmtree(root, ignore_errors=True)
            root.mkdir()
            make(root)
            (root / ".done").touch()
    return root


def _underbrush_jobs(base: Path) -> list[tuple[str, int, Path]]:
    return [(scenario, seed, base / f"{scenario}-{seed}.bag")
            for scenario in ("bungee", "mixed", "rope", "rigid", "soft") for seed in range(3)]


def _simulate_all_underbrush(base: Path) -> None:
    workers = max(1, min(2, os.cpu_count() or 1))
    with ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn")) as pool:
        list(pool.map(_simulate_underbrush, _underbrush_jobs(base)))


@pytest.fixture(scope="session")
def underbrush_runs(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    """3 seeds of each underbrush scenario (4 s), plus the shipped underbrush logs.

    The 15 runs are independent and deterministic, so they run on every core (2 on CI), once
    per session (`shared_once`).
    """
    pytest.importorskip("mujoco")
    base = shared_once(tmp_path_factory, "underbrush", _simulate_all_underbrush)
    logs = ROOT / "logs"
    return [logs / "bungee.bag", logs / "mixed_rosbag2",
            *(path for _, _, path in _underbrush_jobs(base))]

"""Damaged logs (issue 15): a fast subset of the mutation corpus, chunk recovery, plausibility.

The full corpus is `tests/benchmarks/bench_damage.py`; here one seed per format × damage runs
`info`, a few run `replay`, and every outcome must keep the contract (never `broken`).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from tests import mutations as mut

REPLAY_CASES = (("bag-lz4", "zeroed-span"), ("mcap-zstd", "bit-flips"),
                ("mcap-zstd", "swapped-chunks"), ("csv", "bit-flips"), ("bag", "huge-length"))


@pytest.fixture(scope="module")
def work(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("damage")


def _clean(work: Path, fmt: str) -> Path:
    found = [p for p in work.glob(f"clean-{fmt}*") if "source" not in p.name]
    exact = [p for p in found if p.name in (f"clean-{fmt}", f"clean-{fmt}{mut.FORMATS[fmt][2]}")]
    return exact[0] if exact else mut.write_clean(work, fmt)


def test_fast_corpus_keeps_the_contract(work: Path) -> None:
    """info on seed 0 of every format × damage, replay on a few: 0 broken.

    The ~70 commands are independent processes, each with its own output folder, so they run
    two at a time (the CI machine has 2 cores; the shared cache writes atomically).
    """
    broken: list[str] = []
    kinds: dict[str, int] = {}
    damaged = work / "damaged"
    damaged.mkdir(exist_ok=True)
    jobs: list[tuple[str, str, str, Path, mut.Outcome]] = []
    for fmt in mut.FORMATS:
        clean = _clean(work, fmt)
        clean_info = mut.run("info", clean, work)
        assert clean_info.code == 0, clean_info.stderr
        replays = [d for f, d in REPLAY_CASES if f == fmt]
        clean_replay = mut.run("replay", clean, work) if replays else None
        for damage in mut.DAMAGE:
            path = mut.damaged_copy(clean, damaged, damage, 0)
            if path is None:
                continue
            jobs.append((fmt, damage.name, "info", path, clean_info))
            if damage.name in replays and clean_replay is not None:
                jobs.append((fmt, damage.name, "replay", path, clean_replay))

    def outcome(job: tuple[str, str, str, Path, mut.Outcome]) -> mut.Outcome:
        return mut.run(job[2], job[3], work)

    with ThreadPoolExecutor(max_workers=max(1, min(2, os.cpu_count() or 1))) as pool:
        outcomes = list(pool.map(outcome, jobs))
    for (fmt, damage_name, cmd, _, ref), result in zip(jobs, outcomes, strict=True):
        kind = mut.classify(result, ref)
        kinds[kind] = kinds.get(kind, 0) + 1
        if kind == "broken":
            broken.append(f"{fmt} {damage_name} {cmd}: exit {result.code}: "
                          f"{result.stderr.strip()[-300:]}")
    assert not broken, "\n".join(broken)
    assert sum(kinds.values()) >= 60
    assert kinds.get("warned", 0) > 0 and kinds.get("refused", 0) > 0


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "mboreplay", *args], check=False,
                          capture_output=True,
                          text=True, timeout=120)


def _damage_middle_chunk(clean: Path, out: Path) -> tuple[int, int]:
    """A copy of `clean` with its middle chunk's data zeroed; (chunk number, its start)."""
    data = clean.read_bytes()
    spans = mut._chunk_spans(data, clean.name)
    assert len(spans) >= 3
    k = len(spans) // 2
    a, b = spans[k]
    mid = (a + b) // 2
    out.write_bytes(data[:mid] + bytes(64) + data[mid + 64 :])
    return k + 1, a


def _messages_read(info: dict[str, object]) -> int:
    return sum(int(t["count"]) for t in info["topics"])  # type: ignore[attr-defined,index]


@pytest.mark.parametrize("fmt", ["bag-lz4", "bag-bz2"])
def test_ros1_damaged_chunk_costs_only_its_messages(work: Path, fmt: str) -> None:
    from rosbags.rosbag1 import Reader

    clean = _clean(work, fmt)
    bad = work / f"middle-chunk-{fmt}.bag"
    number, start = _damage_middle_chunk(clean, bad)
    with Reader(clean) as reader:  # counted independently, from the clean bag's index
        total = reader.message_count
        lost = sum(sum(c.connection_counts.values()) for c in reader.chunk_infos
                   if c.pos == start)
        n_chunks = len(reader.chunk_infos)
    assert 0 < lost < total
    r = _cli("info", str(bad), "--json", "--no-cache")
    assert r.returncode == 0, r.stderr
    info = json.loads(r.stdout)
    assert _messages_read(info) == total - lost
    hole = [w for w in info["warnings"] if "is corrupt" in w]
    assert len(hole) == 1
    assert f"chunk {number} of {n_chunks}" in hole[0] and f"{lost:,} messages" in hole[0]
    strict = _cli("info", str(bad), "--json", "--no-cache", "--strict")
    assert strict.returncode == 2
    assert "--strict" in strict.stderr and len(strict.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("fmt", ["mcap-zstd", "mcap"])
def test_mcap_damaged_chunk_costs_only_its_messages(work: Path, fmt: str) -> None:
    from mcap.reader import breakup_chunk, make_reader
    from mcap.records import Chunk, Message
    from mcap.stream_reader import StreamReader

    clean = _clean(work, fmt)
    bad = work / f"middle-chunk-{fmt}.mcap"
    number, _ = _damage_middle_chunk(clean, bad)
    per_chunk = []  # counted independently, with the mcap library, from the clean file
    with clean.open("rb") as f:
        for record in StreamReader(f, skip_magic=False, emit_chunks=True).records:
            if isinstance(record, Chunk):
                per_chunk.append(sum(isinstance(r, Message) for r in breakup_chunk(record)))
    with clean.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None
    assert sum(per_chunk) == summary.statistics.message_count
    lost = per_chunk[number - 1]
    r = _cli("info", str(bad), "--json", "--no-cache")
    assert r.returncode == 0, r.stderr
    info = json.loads(r.stdout)
    assert _messages_read(info) == sum(per_chunk) - lost
    hole = [w for w in info["warnings"] if "is corrupt" in w]
    assert len(hole) == 1
    assert f"chunk {number} of {len(per_chunk)}" in hole[0] and f"{lost:,} messages" in hole[0]
    assert _cli("info", str(bad), "--no-cache", "--strict").returncode == 2
    # the topic survey (no profile) names the hole too, and --strict refuses it as well
    topics = _cli("info", str(bad), "--topics", "--json", "--no-cache")
    assert topics.returncode == 0, topics.stderr
    assert json.loads(topics.stdout)["warnings"] == hole
    assert _cli("info", str(bad), "--topics", "--no-cache", "--strict").returncode == 2


def test_damaged_chunk_is_a_gap_for_the_observer(work: Path) -> None:
    """The skipped chunk's span is among the log's gaps."""
    from mboreplay.ingest import ingest

    clean = _clean(work, "bag-lz4")
    bad = work / "gap-bag-lz4.bag"
    _damage_middle_chunk(clean, bad)
    log = ingest(bad, use_cache=False)
    assert any("is corrupt" in w for w in log.meta.warnings)
    assert log.meta.gaps
    t0, t1 = log.meta.gaps[0]
    assert t1 - t0 > 0.3  # the chunk holds about half a second
    assert not ((log.t > t0) & (log.t < t1)).any()


def test_every_plausibility_violation_of_a_csv_is_reported(work: Path) -> None:
    """Digits changed in a CSV: NaN, a position, a speed and an effort beyond the limits, and
    a time that runs backwards; each is reported with its count and first time."""
    clean = _clean(work, "csv")
    lines = clean.read_text().splitlines()
    rows = [line.split(",") for line in lines[1:]]
    header = lines[0].split(",")
    pos = header.index(next(h for h in header if h.endswith(".position")))
    rows[50][pos] = "nan"
    rows[150][pos] = "40.0"  # rad, far beyond any joint limit
    rows[250][pos + 1] = "9000"  # rad/s
    rows[260][pos + 1] = "-9000"
    rows[350][pos + 2] = "-5000"  # N m
    rows[450][0] = rows[400][0]  # time runs backwards
    bad = work / "implausible.csv"
    bad.write_text("\n".join([lines[0]] + [",".join(r) for r in rows]) + "\n")
    r = _cli("replay", str(bad), "--model", "spirit", "--json", "--no-cache",
             "--out", str(work / "implausible-tau.csv"))
    assert r.returncode == 0, r.stderr
    text = "\n".join(json.loads(r.stdout)["warnings"])
    # NaN and time running backwards need no model: reading reports them (info)
    info = _cli("info", str(bad), "--json", "--no-cache")
    assert info.returncode == 0, info.stderr
    assert "1 samples with NaN or inf" in info.stdout
    assert "1 stamps went backwards" in info.stdout
    t = {i: float(rows[i][0]) - float(rows[0][0]) for i in (150, 250, 350)}
    assert ("1 samples with positions beyond the joint limits by over 0.2 rad"
            f" (first at {t[150]:.3f} s)") in text
    assert f"2 samples with velocities over 2× the speed limits (first at {t[250]:.3f} s" in text
    assert f"1 samples with efforts over 2× the torque limits (first at {t[350]:.3f} s)" in text


def test_masked_samples_become_gaps() -> None:
    """mask_implausible drops the samples and puts a gap where they were."""
    import numpy as np

    from mboreplay.log import JointLog
    from mboreplay.plausibility import mask_implausible
    from mboreplay.robot import RobotModel

    robot = RobotModel.load("spirit")
    joints = robot.joint_names
    n = 100
    t = np.arange(n) * 0.002
    q = np.zeros((n, len(joints)))
    q[40:43, 0] = 50.0
    log = JointLog(t, 0, joints, q, np.zeros_like(q), np.zeros_like(q))
    masked, warnings = mask_implausible(log, robot)
    assert len(masked) == n - 3 and len(warnings) == 1 and "3 samples" in warnings[0]
    assert (float(t[39]), float(t[43])) in masked.meta.gaps
    clean, none = mask_implausible(JointLog(t, 0, joints, np.zeros_like(q), np.zeros_like(q),
                                            np.zeros_like(q)), robot)
    assert none == [] and len(clean) == n


@pytest.mark.parametrize(("fmt", "damage", "seed"), [("rosbag2-sqlite3", "zeroed-span", 4)])
def test_cases_the_full_corpus_found(work: Path, fmt: str, damage: str, seed: int) -> None:
    """A damaged SQLite page raised rosbags' apsw.CorruptError (a traceback): now exit 2."""
    clean = _clean(work, fmt)
    found = work / "found"
    found.mkdir(exist_ok=True)
    path = mut.damaged_copy(clean, found, next(d for d in mut.DAMAGE if d.name == damage), seed)
    assert path is not None
    outcome = mut.run("info", path, work)
    assert mut.classify(outcome, mut.run("info", clean, work)) == "refused", outcome.stderr

"""Damaged copies of logs, and the contract every damaged input is held to (issue 15).

The corpus is generated at test time from fixed seeds and ships nothing: small synthetic
Quad-SDK logs in every format, then one kind of damage per copy. Each copy is run through the
real CLI (`python -m mboreplay ...`) in a subprocess with a time limit, and the outcome is one of
    same      exit 0, results equal to the undamaged file's (the damage touched nothing read)
    warned    exit 0 with a warning on stderr that names what was skipped or repaired
    refused   exit 2 with exactly one line on stderr, no traceback
and never a traceback, a hang, another exit code, memory beyond twice the undamaged run's, a
changed input or a left-over output file (any of those is `broken`).
"""

from __future__ import annotations

import hashlib
import json
import os
import random
import re
import shutil
import struct
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

TIME_LIMIT_S = 30.0
MCAP_MAGIC = b"\x89MCAP0\r\n"
BAG_MAGIC = b"#ROSBAG V2.0\n"

# formats of the corpus: name → (LogWriter format, compression, path suffix)
FORMATS: dict[str, tuple[str, str | None, str]] = {
    "bag": ("bag", None, ".bag"),
    "bag-lz4": ("bag", "lz4", ".bag"),
    "bag-bz2": ("bag", "bz2", ".bag"),
    "rosbag2-sqlite3": ("rosbag2-sqlite3", None, ""),
    "rosbag2-mcap": ("rosbag2-mcap", "zstd", ""),
    "mcap": ("mcap-ros2", None, ".mcap"),
    "mcap-zstd": ("mcap-ros2", "zstd", ".mcap"),
    "mcap-lz4": ("mcap-ros1", "lz4", ".mcap"),
    "csv": ("csv", None, ".csv"),
}


# ------------------------------------------------------------------------------ the corpus
def write_clean(directory: Path, name: str, duration_s: float = 1.0, seed: int = 0) -> Path:
    """An undamaged log of corpus format `name` (a CSV is the joint data of a synthetic bag)."""
    from mboreplay.sim.synthetic import write_synthetic_log

    fmt, compression, suffix = FORMATS[name]
    path = directory / f"clean-{name}{suffix}"
    if fmt == "csv":
        bag = directory / f"clean-{name}-source.bag"
        write_synthetic_log(bag, "bag", duration_s=duration_s, seed=seed)
        _joint_csv(bag, path)
        bag.unlink()
        return path
    write_synthetic_log(path, fmt, duration_s=duration_s, seed=seed,  # type: ignore[arg-type]
                        compression=compression)
    return path


def _joint_csv(bag: Path, path: Path) -> None:
    """The joint samples of a log as a header CSV (`time`, `<joint>.position/.velocity/.effort`)."""
    from mboreplay.ingest import ingest

    log = ingest(bag, use_cache=False)
    cols = ["time"] + [f"{j}.{k}" for j in log.joints for k in ("position", "velocity", "effort")]
    lines = [",".join(cols)]
    for i in range(len(log)):
        row = [repr(float(log.t[i]))]
        for j in range(len(log.joints)):
            row += [repr(float(log.q[i, j])), repr(float(log.qd[i, j])), repr(float(log.tau[i, j]))]
        lines.append(",".join(row))
    path.write_text("\n".join(lines) + "\n")


def data_file(log: Path) -> Path:
    """The file holding a log's messages: the log itself, or the storage file of a rosbag2."""
    if log.is_dir():
        return next(p for p in sorted(log.iterdir()) if p.suffix in (".db3", ".mcap"))
    return log


# ------------------------------------------------------------------------------ the damage
@dataclass(frozen=True)
class Damage:
    """One kind of damage: a name and how it changes the bytes (None: not applicable)."""

    name: str
    apply: Callable[[bytes, random.Random, str], bytes | None]
    target: str = "data"  # "data" (the messages' file) or "metadata" (a rosbag2's yaml)


def _span(rng: random.Random, size: int, most: int) -> tuple[int, int]:
    n = rng.randint(1, max(1, min(most, size // 4)))
    a = rng.randrange(0, max(1, size - n))
    return a, a + n


def _bit_flips(data: bytes, rng: random.Random, _: str) -> bytes:
    buf = bytearray(data)
    for _k in range(rng.randint(1, 8)):
        i = rng.randrange(len(buf))
        buf[i] ^= 1 << rng.randrange(8)
    return bytes(buf)


def _cut(data: bytes, rng: random.Random, _: str) -> bytes:
    return data[: rng.randrange(1, len(data))]


def _zeroed(data: bytes, rng: random.Random, _: str) -> bytes:
    a, b = _span(rng, len(data), 4096)
    return data[:a] + bytes(b - a) + data[b:]


def _duplicated(data: bytes, rng: random.Random, _: str) -> bytes:
    a, b = _span(rng, len(data), 4096)
    return data[:b] + data[a:b] + data[b:]


def _deleted(data: bytes, rng: random.Random, _: str) -> bytes:
    a, b = _span(rng, len(data), 4096)
    return data[:a] + data[b:]


def _chunk_spans(data: bytes, fmt: str) -> list[tuple[int, int]]:
    """Byte spans of the whole chunk records of a ROS 1 bag or an MCAP file."""
    spans: list[tuple[int, int]] = []
    if data.startswith(BAG_MAGIC):
        pos = len(BAG_MAGIC)
        while pos + 4 <= len(data):
            (hlen,) = struct.unpack_from("<I", data, pos)
            head = data[pos + 4 : pos + 4 + hlen]
            if pos + 8 + hlen > len(data):
                break
            (dlen,) = struct.unpack_from("<I", data, pos + 4 + hlen)
            end = pos + 8 + hlen + dlen
            if b"op=\x05" in head:
                spans.append((pos, end))
            pos = end
    elif data.startswith(MCAP_MAGIC):
        pos = len(MCAP_MAGIC)
        while pos + 9 <= len(data):
            op = data[pos]
            (length,) = struct.unpack_from("<Q", data, pos + 1)
            end = pos + 9 + length
            if op == 0x06:
                spans.append((pos, end))
            if op == 0x02 or end > len(data):  # the footer, or damage
                break
            pos = end
    return spans


def _swapped_chunks(data: bytes, rng: random.Random, fmt: str) -> bytes | None:
    spans = _chunk_spans(data, fmt)
    if len(spans) < 3:
        return None
    i = rng.randrange(len(spans) - 1)
    (a0, a1), (b0, b1) = spans[i], spans[i + 1]
    return data[:a0] + data[b0:b1] + data[a1:b0] + data[a0:a1] + data[b1:]


def _huge_length(data: bytes, rng: random.Random, fmt: str) -> bytes | None:
    """A record's or a chunk's length field set to a huge value."""
    spans = _chunk_spans(data, fmt)
    if not spans:
        return None
    pos, _ = spans[rng.randrange(len(spans))]
    buf = bytearray(data)
    if data.startswith(BAG_MAGIC):
        (hlen,) = struct.unpack_from("<I", data, pos)
        where = rng.choice([pos, pos + 4 + hlen])  # the header's or the data's length
        struct.pack_into("<I", buf, where, rng.choice([0xFFFFFFFF, 0x7FFFFFFF, 1 << 30]))
    else:
        value = rng.choice([(1 << 64) - 1, 1 << 62, 1 << 40])
        # the record's length, the chunk's uncompressed size, or its records' length (after
        # the compression string; offset 28 is that string's u32 length, not a u64 field)
        (clen,) = struct.unpack_from("<I", data, pos + 9 + 28)
        where = rng.choice([pos + 1, pos + 9 + 16, pos + 9 + 32 + clen])
        struct.pack_into("<Q", buf, where, value)
    return bytes(buf)


def _corrupt_index(data: bytes, rng: random.Random, fmt: str) -> bytes | None:
    """Damage the index: a ROS 1 bag's index records after the chunks, an MCAP summary."""
    if data.startswith(MCAP_MAGIC):
        if len(data) < 8 + 8 + 8 + 4 + 8:
            return None
        (summary,) = struct.unpack_from("<Q", data, len(data) - 8 - 4 - 8 - 8)
        if summary == 0 or summary >= len(data):
            return None
        a = rng.randrange(summary, len(data) - 8)
    elif data.startswith(BAG_MAGIC):
        spans = _chunk_spans(data, fmt)
        if not spans:
            return None
        a = rng.randrange(spans[-1][1], len(data))
    else:
        return None
    buf = bytearray(data)
    for k in range(rng.randint(1, 16)):
        buf[min(len(buf) - 1, a + k)] = rng.randrange(256)
    return bytes(buf)


def _corrupt_metadata(data: bytes, rng: random.Random, _: str) -> bytes:
    text = data.decode("utf-8", "replace")
    choice = rng.randrange(4)
    if choice == 0:
        return text.replace(":", "", 1 + rng.randrange(3)).encode()
    if choice == 1:
        return re.sub(r"message_count: \d+", "message_count: -1", text, count=1).encode()
    if choice == 2:
        return data[: rng.randrange(1, len(data))]
    return re.sub(r"relative_file_paths:\n  - \S+", "relative_file_paths:\n  - nothing.db3",
                  text).encode()


DAMAGE: tuple[Damage, ...] = (
    Damage("bit-flips", _bit_flips),
    Damage("cut", _cut),
    Damage("zeroed-span", _zeroed),
    Damage("duplicated-span", _duplicated),
    Damage("deleted-span", _deleted),
    Damage("swapped-chunks", _swapped_chunks),
    Damage("huge-length", _huge_length),
    Damage("corrupt-index", _corrupt_index),
    Damage("corrupt-metadata", _corrupt_metadata, target="metadata"),
)


def damaged_copy(clean: Path, directory: Path, damage: Damage, seed: int) -> Path | None:
    """A damaged copy of `clean` in `directory`, or None where the damage does not apply."""
    rng = random.Random(f"{clean.name}/{damage.name}/{seed}")
    out = directory / f"{damage.name}-{seed}-{clean.name}"
    if damage.target == "metadata":
        meta = clean / "metadata.yaml" if clean.is_dir() else None
        if meta is None:
            return None
        shutil.copytree(clean, out)
        (out / "metadata.yaml").write_bytes(damage.apply(meta.read_bytes(), rng, clean.name) or b"")
        return out
    source = data_file(clean)
    mutated = damage.apply(source.read_bytes(), rng, clean.name)
    if mutated is None:
        return None
    if clean.is_dir():
        shutil.copytree(clean, out)
        (out / source.name).write_bytes(mutated)
    else:
        out.write_bytes(mutated)
    return out


# ------------------------------------------------------------------------------ the contract
@dataclass
class Outcome:
    """One run of one command on one (damaged) log."""

    command: str
    code: int | None  # None: killed at the time limit
    stdout: str
    stderr: str
    seconds: float
    max_rss_kb: int
    input_changed: bool = False
    leftovers: list[str] = field(default_factory=list)

    @property
    def traceback(self) -> bool:
        """Whether Python's traceback leaked to the user."""
        return "Traceback (most recent call last)" in self.stderr


def _digest(path: Path) -> str:
    h = hashlib.sha256()
    files = sorted(p for p in path.rglob("*") if p.is_file()) if path.is_dir() else [path]
    for p in files:
        h.update(p.name.encode())
        h.update(p.read_bytes())
    return h.hexdigest()


# `python -m mboreplay ARGS` that writes its own peak resident set (kB) when it exits
_PEAK_RSS_WRAPPER = """
import atexit, os, resource, runpy, sys
def _peak():
    with open(os.environ["MUTATION_RSS_FILE"], "w") as f:
        f.write(str(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss))
atexit.register(_peak)
sys.argv = ["mboreplay", *sys.argv[1:]]
runpy.run_module("mboreplay", run_name="__main__", alter_sys=True)
"""

COMMANDS: dict[str, Callable[[Path, Path], list[str]]] = {
    "info": lambda log, out: ["info", str(log), "--json", "--no-cache"],
    "replay": lambda log, out: ["replay", str(log), "--json", "--no-cache", "--out",
                                str(out / "tau.csv"), *_model(log)],
    "identify": lambda log, out: ["identify", str(log), "--json", "--no-cache", "--holdout",
                                  "0.3", "--out", str(out / "params.yaml"), *_model(log)],
}


def _model(log: Path) -> list[str]:
    """A CSV names no robot: its joints are Spirit's."""
    return ["--model", "spirit"] if log.suffix == ".csv" else []


def run(command: str, log: Path, workdir: Path, *extra: str) -> Outcome:
    """`python -m mboreplay COMMAND LOG` on its own output folder, with a time limit."""
    out = workdir / f"out-{command}-{log.name}"
    out.mkdir(parents=True, exist_ok=True)
    before = _digest(log)
    rss_file = out.parent / f"rss-{command}-{log.name}"
    args = [sys.executable, "-c", _PEAK_RSS_WRAPPER, *COMMANDS[command](log, out), *extra]
    env = {**os.environ, "MBOREPLAY_CACHE_DIR": str(workdir / "cache"),
           "MUTATION_RSS_FILE": str(rss_file)}
    start = time.perf_counter()
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env,
                            cwd=workdir, text=True)
    try:
        stdout, stderr = proc.communicate(timeout=TIME_LIMIT_S)
        code: int | None = proc.returncode
    except subprocess.TimeoutExpired:
        proc.kill()
        stdout, stderr = proc.communicate()
        code = None
    seconds = time.perf_counter() - start
    rss = int(rss_file.read_text() or 0) if rss_file.exists() else 0
    rss_file.unlink(missing_ok=True)
    result = Outcome(command, code, stdout, stderr, seconds, rss)
    result.input_changed = _digest(log) != before
    result.leftovers = sorted(p.name for p in out.iterdir()) if code != 0 else []
    result.leftovers += [p.name for p in out.iterdir() if ".tmp" in p.name]
    shutil.rmtree(out, ignore_errors=True)
    return result


def _results(outcome: Outcome) -> object:
    """The comparable part of a command's JSON: everything but paths, hashes and timings."""
    drop = {"path", "content_hash", "seconds", "source", "out", "outputs", "warnings", "partial",
            "gaps", "log"}

    def strip(x: object) -> object:
        if isinstance(x, dict):
            return {k: strip(v) for k, v in x.items() if k not in drop}
        if isinstance(x, list):
            return [strip(v) for v in x]
        return x

    try:
        return strip(json.loads(outcome.stdout))
    except ValueError:
        return None


WARNING_WORDS = re.compile(r"(skipp|repair|corrupt|damag|lost|mask|dropp|truncat|recover)",
                           re.IGNORECASE)


def _warnings(outcome: Outcome) -> set[str]:
    """The lines of a run that report something skipped or repaired, without paths."""
    lines = (outcome.stderr + outcome.stdout).splitlines()
    return {re.sub(r"\S*/\S*", "", ln).strip() for ln in lines if WARNING_WORDS.search(ln)}


def classify(outcome: Outcome, clean: Outcome) -> str:
    """same, warned, refused or broken (see the module docstring), with the clean run's output."""
    if outcome.code is None or outcome.traceback or outcome.input_changed or outcome.leftovers:
        return "broken"
    if clean.max_rss_kb and outcome.max_rss_kb > 2 * clean.max_rss_kb + 64_000:
        return "broken"  # 64 MB slack: the interpreter's own start-up varies run to run
    lines = [ln for ln in outcome.stderr.splitlines() if ln.strip()]
    if outcome.code == 2:
        return "refused" if len(lines) == 1 else "broken"
    if outcome.code != 0:
        return "broken"
    if _results(outcome) == _results(clean):
        return "same"
    # a warning the undamaged run gives as well names nothing the damage did
    return "warned" if _warnings(outcome) - _warnings(clean) else "broken"


def corpus(
    directory: Path, formats: list[str], seeds: range
) -> Iterator[tuple[str, str, int, Path]]:
    """(format, damage, seed, damaged path) for every applicable combination."""
    directory.mkdir(parents=True, exist_ok=True)
    for name in formats:
        clean = write_clean(directory, name)
        for damage in DAMAGE:
            for seed in seeds:
                path = damaged_copy(clean, directory, damage, seed)
                if path is not None:
                    yield name, damage.name, seed, path

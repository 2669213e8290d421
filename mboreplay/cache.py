"""The decoded-log cache: JointLog files keyed by the log's content hash and the profile.

A second run on the same log skips decoding. The key changes when the file's bytes, the
profile or its options, or the JointLog layout change, so a stale entry is never read.

The content hash is a full pass of XXH3-128 over the bytes, always: no entry is served on
anything less. XXH3 rather than SHA-256 because it runs near memory speed (about 18 GB/s
here, against SHA-256's 1.6 GB/s, which alone took longer than decoding an uncompressed bag);
128 bits make an accidental collision negligible (about 2^-65 after 2^32 logs), and a cache
key needs no defence against a forger. It need not cost its own pass either: a log never seen
before (`seen`, by its path and stat) is hashed while it is decoded: a ROS 1 bag by the fast
path from its own mapped bytes (`InlineDigest`), any other log in a thread
(`digest_in_background`); only a log seen before is hashed first, to look its entry up.
The hash is also the log's provenance (`LogMeta.content_hash`): `xxh3-128:` and 32 hex digits,
which `xxh128sum` (xxHash's command-line tool) prints for a file too.
"""

from __future__ import annotations

import hashlib
import json
import os
import threading
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import Any

import xxhash
import yaml

from mboreplay import __version__

#: Bump when ingestion changes what it produces from the same bytes.
# 2: truth_tau_ground; 3: local_plan, contact_plan from it, contact_grfs, toe forces,
# LogMeta.missing_effort; 4: both of 3 at once; 5: chunk recovery, rates from the earliest and
# latest message, MCAP channels resolved after the scan; 6: XXH3-128 content hash
INGEST_VERSION = 6


def cache_dir() -> Path:
    """`$MBOREPLAY_CACHE_DIR`, else `$XDG_CACHE_HOME/mboreplay`, else `~/.cache/mboreplay`."""
    if env := os.environ.get("MBOREPLAY_CACHE_DIR"):
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "mboreplay"


def files_of(path: Path) -> list[Path]:
    """The files whose bytes make up a log (a rosbag2 directory has several)."""
    if not path.is_dir():
        return [path]
    files = [path / "metadata.yaml"]
    try:
        info = yaml.safe_load(files[0].read_text(encoding="utf-8"))["rosbag2_bagfile_information"]
        files += [path / p for p in info.get("relative_file_paths", [])]
    except (OSError, KeyError, TypeError, yaml.YAMLError):
        files += sorted(p for p in path.iterdir() if p.is_file() and p.name != "metadata.yaml")
    return [f for f in files if f.is_file()]


#: the content hash's name, which prefixes its hex digest
HASH_NAME = "xxh3-128"


def _named(digest: xxhash.xxh3_128) -> str:
    return f"{HASH_NAME}:{digest.hexdigest()}"


def _file_digest(path: Path, stop: threading.Event | None = None,
                 progress: list[int] | None = None, digest: xxhash.xxh3_128 | None = None,
                 start: int = 0) -> xxhash.xxh3_128:
    """XXH3-128 of one file's bytes from `start`, read in 4 MiB pieces.

    Into `digest` (a new one by default); `stop` ends it early.
    """
    digest = xxhash.xxh3_128() if digest is None else digest
    buf = bytearray(4 << 20)  # few GIL hand-overs (each costs up to a switch interval)
    view = memoryview(buf)
    with path.open("rb", buffering=0) as fh:
        fh.seek(start)
        while (n := fh.readinto(view)) and not (stop is not None and stop.is_set()):
            digest.update(view[:n])
            if progress is not None:
                progress[0] += n
    return digest


def content_hash(path: Path) -> str:
    """The content hash of a log file, or of a directory log's files in order."""
    if not path.is_dir():
        return _named(_file_digest(path))
    return digest_files(files_of(path))


def digest_files(files: list[Path], stop: threading.Event | None = None,
                 progress: list[int] | None = None) -> str:
    """The content hash over several files' names and contents, in the given order."""
    digest = xxhash.xxh3_128()
    for f in files:
        digest.update(f.name.encode() + _file_digest(f, stop, progress).digest())
    return _named(digest)


def entry(content: str, profile_key: str, options: dict[str, Any]) -> Path:
    """The cache file for one (log content, profile, options) triple."""
    opts = json.dumps(options, sort_keys=True, default=str)
    key = hashlib.sha256(
        f"{INGEST_VERSION}|{__version__}|{profile_key}|{opts}".encode()
    ).hexdigest()[:16]
    return cache_dir() / f"{content.partition(':')[2][:32]}-{key}.npz"


def _stat_marker(path: Path) -> Path:
    """The marker that says `path`, as it stands now (size, times, inode), was cached."""
    files = files_of(path)
    stats = [(str(f.resolve()), st.st_size, st.st_mtime_ns, st.st_ctime_ns, st.st_ino,
              st.st_dev) for f in files for st in [f.stat()]]
    key = hashlib.sha256(json.dumps(stats).encode()).hexdigest()[:32]
    return cache_dir() / "seen" / key


def seen(path: Path) -> bool:
    """Whether this log, unchanged on disk since, was decoded into the cache before.

    Only a guess at a hit, which decides whether to hash before decoding; the entry itself
    is still found by the content hash.
    """
    try:
        return _stat_marker(path).is_file()
    except OSError:
        return False


def remember(path: Path) -> None:
    """Note that this log, as it stands on disk, is in the cache (see `seen`)."""
    try:
        marker = _stat_marker(path)
        marker.parent.mkdir(parents=True, exist_ok=True)
        marker.touch()
    except OSError:
        pass  # a guess only: without it the next run hashes while decoding


class BackgroundDigest:
    """`content_hash(path)` computed in a thread (xxhash releases the GIL while hashing).

    `cancel` stops it within 4 MiB, so a failed read does not keep the process alive
    hashing a large file it will not cache.
    """

    def __init__(self, path: Path) -> None:
        self._stop = threading.Event()
        self._progress = [0]
        pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="mboreplay-hash")
        self._future: Future[str] = pool.submit(self._digest, path)
        pool.shutdown(wait=False)

    @property
    def hashed(self) -> int:
        """Bytes hashed so far."""
        return self._progress[0]

    def _digest(self, path: Path) -> str:
        if path.is_dir():
            return digest_files(files_of(path), self._stop, self._progress)
        return _named(_file_digest(path, self._stop, self._progress))

    def result(self) -> str:
        """The hex digest (waits for the thread)."""
        return self._future.result()

    def cancel(self) -> None:
        """Stop hashing; `result` is then meaningless."""
        self._stop.set()


class InlineDigest:
    """`content_hash(path)` of one file, fed in file order by the reader that maps its bytes.

    The fast path of a ROS 1 bag touches every byte of the file run by run; hashing each run
    there, from the same mapped pages, costs no second read of the file. Whatever was not fed
    (the reader stopped early, or took the general path) is read and hashed by `result`, so
    the hash is always of the whole file.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self.upto = 0  # bytes hashed, from the file's start
        self._digest = xxhash.xxh3_128()

    def feed(self, data: memoryview, start: int) -> None:
        """Bytes of the file from offset `start`; only what extends the hashed prefix counts."""
        end = start + len(data)
        if start <= self.upto < end:
            self._digest.update(data[self.upto - start :])
            self.upto = end

    def result(self) -> str:
        """The hex digest, after hashing what was not fed."""
        return _named(_file_digest(self.path, digest=self._digest, start=self.upto))

    def cancel(self) -> None:
        """Nothing runs in the background: nothing to stop."""


def digest_in_background(path: Path) -> BackgroundDigest:
    """Start hashing `path` in a thread (see `BackgroundDigest`)."""
    return BackgroundDigest(path)

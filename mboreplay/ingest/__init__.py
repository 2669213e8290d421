"""Log ingestion: any supported log file → JointLog, through a profile, with a cache.

The stages, each in its module: `containers` detects the container and opens it as a
`source.Source` (one module per container: `rosbag1`, `rosbag2`, `mcapfile`); `profiles`
chooses which topic holds what; `columnar` decodes those topics column-wise; `assemble` builds
the JointLog, with `timing`'s repairs. CSV and text files go through `csvlog` instead.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from mboreplay import cache
from mboreplay.errors import LogFormatError
from mboreplay.ingest.assemble import Progress, read_container
from mboreplay.ingest.containers import detect
from mboreplay.ingest.csvlog import read_csv
from mboreplay.ingest.profiles import Profile, guess_shipped_profile, load_profile, shipped_profiles
from mboreplay.log import JointLog

if TYPE_CHECKING:
    from collections.abc import Iterable

__all__ = ["ingest", "load_profile"]


def ingest(
    path: str | Path,
    profile: str | Path | Profile | None = None,
    *,
    allow_partial: bool = False,
    msg_dirs: Iterable[str | Path] = (),
    distro: str | None = None,
    use_cache: bool = True,
    progress: Progress | None = None,
    strict: bool = False,
) -> JointLog:
    """Read a log into a JointLog, auto-detecting the profile unless one is given.

    With `use_cache`, the result is stored under `mboreplay.cache.cache_dir()` and later calls
    on the same bytes with the same profile and options load it instead of decoding again.
    With `strict`, a log whose damaged parts reading would skip (with a warning) is an error.
    """
    path = Path(path)
    if isinstance(profile, (str, Path)):
        profile = load_profile(profile)
    if profile is None:
        profile = guess_shipped_profile(path)
        if profile is None and path.is_dir() and not (path / "metadata.yaml").is_file():
            names = ", ".join(shipped_profiles())
            shown = ", ".join(sorted(p.name for p in path.iterdir())[:8])
            raise LogFormatError(
                f"{path}: a directory that is not a rosbag2 bag (no metadata.yaml) and fits no"
                f" shipped profile ({names}); for one file per quantity use --profile FILE.toml"
                f" with layout = \"files\" (README, CSV and text profiles); it holds {shown}")
    files_layout = profile is not None and profile.options.get("csv", {}).get("layout") == "files"
    if profile is not None and files_layout and not path.is_dir():
        raise LogFormatError(f"{path}: profile {profile.name} reads a directory of text files")
    kind = "csv" if files_layout else detect(path)
    if kind == "csv" or (profile is not None and profile.base == "csv"):
        profile = profile or Profile("csv", "csv")
        if profile.base != "csv":
            raise LogFormatError(f"{path}: a CSV file; profile {profile.name} reads bags")
    dirs = [Path(d) for d in msg_dirs]
    hashed = path.is_file() or kind == "rosbag2"
    # A log seen before is hashed first, to find its entry; any other is hashed while it is
    # decoded (the entry is looked up by the full hash either way).
    pending: cache.BackgroundDigest | cache.InlineDigest | None = None
    if hashed and not files_layout and not (use_cache and cache.seen(path)):
        # a ROS 1 bag's fast path maps every byte anyway: it hashes them as it goes
        pending = (cache.InlineDigest(path) if kind == "bag"
                   else cache.digest_in_background(path))
    sha = ""
    if files_layout:
        sha = cache.digest_files(sorted(p for p in path.iterdir() if p.is_file()))
    elif hashed and pending is None:
        sha = cache.content_hash(path)
    options = {
        "allow_partial": allow_partial,
        "distro": distro,
        "msg_dirs": [cache.content_hash(f) for d in dirs for f in sorted(d.rglob("*.msg"))],
    }
    if strict:
        options["strict"] = True
    key = None
    profile_key = profile.fingerprint if profile else "auto"
    if use_cache and sha:
        key = cache.entry(sha, profile_key, options)
        if key.is_file():
            try:
                log = JointLog.load(key)
            except LogFormatError:
                key.unlink(missing_ok=True)
            else:
                log.meta.path = str(path)
                log.meta.cache = "hit"
                return log
    try:
        if profile is not None and profile.base == "csv":
            log = read_csv(path, profile)
        else:
            log, profile = read_container(
                path,
                profile,
                allow_partial=allow_partial,
                msg_dirs=dirs,
                distro=distro,
                progress=progress,
                strict=strict,
                digest=pending if isinstance(pending, cache.InlineDigest) else None,
            )
    except BaseException:
        if pending is not None:
            pending.cancel()
        raise
    if pending is not None:
        sha = pending.result()
        if use_cache:
            key = cache.entry(sha, profile_key, options)
    log.meta.path = str(path)
    log.meta.content_hash = sha
    log.meta.cache = "miss"
    if key is not None:
        try:
            log.save(key)
        except OSError as err:
            log.meta.warnings.append(f"cache not written ({err})")
        else:
            if not files_layout:
                cache.remember(path)
    return log

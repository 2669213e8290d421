"""The fast path (`mboreplay.ingest.direct`) against the general one, array for array.

The general path (rosbags' or mcap's reader, message by message) is the reference: on every
shipped log and on every damaged copy of the damage corpus's ROS 1 bag and MCAP formats
(uncompressed, lz4, bz2, zstd; ROS 1 and CDR messages), the fast path must give
the same JointLog (every array bit for bit, its dtype and shape, every meta field) or the
same error. It must also have run, or the comparison would test nothing.
"""

from __future__ import annotations

import contextlib
from dataclasses import fields, is_dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from mboreplay.errors import MboreplayError
from mboreplay.ingest import direct
from mboreplay.ingest.assemble import read_container
from mboreplay.ingest.containers import open_source
from mboreplay.ingest.profiles import choose
from tests import mutations as mut

LOGS = Path(__file__).resolve().parents[1] / "logs"
BAGS = sorted(LOGS.glob("*.bag"))


def assert_same(a: Any, b: Any, where: str = "log") -> None:
    """Equal values of equal types, recursively; arrays with equal dtype, shape and bits."""
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        assert isinstance(a, np.ndarray) and isinstance(b, np.ndarray), where
        assert (a.dtype, a.shape) == (b.dtype, b.shape), where
        assert np.array_equal(a, b, equal_nan=a.dtype.kind in "fc"), where
    elif isinstance(a, dict):
        assert isinstance(b, dict) and list(a) == list(b), where
        for k in a:
            assert_same(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, (list, tuple)):
        assert type(a) is type(b) and len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same(x, y, f"{where}[{i}]")
    elif is_dataclass(a) and not isinstance(a, type):
        assert type(a) is type(b), where
        for f in fields(a):
            assert_same(getattr(a, f.name), getattr(b, f.name), f"{where}.{f.name}")
    else:
        nan = isinstance(a, float) and np.isnan(a) and np.isnan(b)
        assert type(a) is type(b) and (a == b or nan), (where, a, b)


def _outcome(path: Path, fast: bool, **kw: Any) -> Any:
    try:
        return read_container(path, None, fast_path=fast, **kw)[0]
    except MboreplayError as err:
        return (type(err).__name__, str(err))


def _ran_fast(path: Path) -> bool:
    source = open_source(path)
    try:
        _, roles = choose(None, source.topics, source.store, path)
        return direct.scan_direct(source, roles) is not None
    finally:
        source.close()


@pytest.mark.parametrize("bag", BAGS, ids=[b.name for b in BAGS])
def test_shipped_logs_are_identical(bag: Path) -> None:
    assert _ran_fast(bag), f"{bag.name}: the fast path did not run"
    assert_same(_outcome(bag, True), _outcome(bag, False))


@pytest.mark.parametrize("fmt", ["bag", "bag-lz4", "bag-bz2", "mcap", "mcap-zstd", "mcap-lz4"])
def test_damaged_logs_are_identical(tmp_path: Path, fmt: str) -> None:
    """Every damage × 3 seeds, read whole and with allow_partial: same log or same error."""
    ran = 0
    cases = list(mut.corpus(tmp_path, [fmt], range(3)))
    assert len(cases) >= 15
    for _, damage, seed, path in cases:
        for partial in (False, True):
            fast = _outcome(path, True, allow_partial=partial)
            general = _outcome(path, False, allow_partial=partial)
            assert_same(fast, general, f"{damage}-{seed} partial={partial}")
        with contextlib.suppress(MboreplayError):
            ran += _ran_fast(path)
    if fmt in ("bag", "mcap"):  # (a compressed chunk with a flipped bit no longer inflates)
        assert ran > 0  # damage the index does not see (flipped values) goes the fast way


def test_an_index_that_disagrees_takes_the_general_path(tmp_path: Path) -> None:
    """A message time changed in the record header only: the index no longer matches, so
    the fast path declines, and the general path's answer is the one given."""
    import mmap

    from mboreplay.ingest import bagindex

    clean = mut.write_clean(tmp_path, "bag")
    data = bytearray(clean.read_bytes())
    with clean.open("rb") as f, mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as mm:
        index = bagindex.read_index(mm)
        chunk = index.chunks[0]
        entries = max(chunk.entries.values(), key=len)
        at = chunk.data_pos + int(entries[-1, 2])  # sec, nsec, offset
        del index, chunk, entries
        head = bytes(mm[at + 4 : at + 64])
    time_at = at + 4 + head.index(b"time=") + 5
    data[time_at + 4] ^= 0x01  # 1 ns later, in the header only
    bad = tmp_path / "header-time.bag"
    bad.write_bytes(bytes(data))
    assert not _ran_fast(bad)
    assert_same(_outcome(bad, True), _outcome(bad, False))


def test_clean_mcap_and_bag_forms_go_the_fast_way_and_agree(tmp_path: Path) -> None:
    """Each clean corpus format the fast path knows runs it, with the general path's log."""
    for fmt in ("bag", "bag-lz4", "bag-bz2", "mcap", "mcap-zstd", "mcap-lz4"):
        path = mut.write_clean(tmp_path, fmt)
        assert _ran_fast(path), fmt
        assert_same(_outcome(path, True), _outcome(path, False), fmt)


def test_the_hash_fed_while_reading_is_the_whole_files(tmp_path: Path) -> None:
    """The content hash the fast path computes from the mapped runs (cache.InlineDigest) is
    xxHash's one-shot XXH3-128 of the file: for a clean bag, and for every damaged one, whether
    the fast path read it all, stopped part way for the general path, or the read failed."""
    import xxhash

    from mboreplay.ingest import ingest

    def truth(p: Path) -> str:
        return "xxh3-128:" + xxhash.xxh3_128_hexdigest(p.read_bytes())

    clean = mut.write_clean(tmp_path, "bag")
    assert ingest(clean, use_cache=False).meta.content_hash == truth(clean)
    checked = 0
    for _, damage, seed, path in mut.corpus(tmp_path, ["bag"], range(3)):
        try:
            log = ingest(path, use_cache=False, allow_partial=True)
        except MboreplayError:
            continue
        assert log.meta.content_hash == truth(path), f"{damage}-{seed}"
        checked += 1
    assert checked >= 10


def test_an_inline_digest_takes_pieces_in_any_order_and_reads_the_rest(tmp_path: Path) -> None:
    """Pieces that overlap, repeat, or skip ahead only count where they extend the hashed
    prefix; what was never fed is read from the file."""
    import random

    import xxhash

    from mboreplay.cache import InlineDigest

    rng = random.Random(7)
    data = rng.randbytes(300_000)
    path = tmp_path / "f.bin"
    path.write_bytes(data)
    for _ in range(20):
        digest = InlineDigest(path)
        for _ in range(rng.randrange(8)):
            a = rng.randrange(len(data))
            b = min(len(data), a + rng.randrange(1, 60_000))
            digest.feed(memoryview(data)[a:b], a)
        assert digest.result() == "xxh3-128:" + xxhash.xxh3_128_hexdigest(data)


@pytest.mark.parametrize("pager", [True, False], ids=["pager", "no-madvise"])
def test_runs_of_one_chunk_each_give_the_general_paths_log(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch, pager: bool) -> None:
    """Every chunk its own run: a plain run's record headers are found beside the decoding of
    the run before, and the pager faults pages in and drops them around their use (without
    libc's madvise, they fault in on use and are dropped in line). Neither changes the log or
    the content hash."""
    import xxhash

    from mboreplay.ingest import bagindex, ingest

    monkeypatch.setattr(bagindex, "PLAIN_RUN", 1)
    if not pager:
        monkeypatch.setattr(bagindex, "_libc_madvise", lambda: None)
    for fmt in ("bag", "bag-lz4"):
        path = mut.write_clean(tmp_path, fmt)
        assert _ran_fast(path), fmt
        assert_same(_outcome(path, True), _outcome(path, False), fmt)
        truth = "xxh3-128:" + xxhash.xxh3_128_hexdigest(path.read_bytes())
        assert ingest(path, use_cache=False).meta.content_hash == truth, fmt


def test_the_index_read_at_once_is_the_index_read_record_by_record(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """`bagindex.read_index` checks the index data records all at once after one parse; on
    clean and damaged bags it gives what parsing each record gives, or the same error."""
    import mmap

    from mboreplay.ingest import bagindex

    def index(path: Path, at_once: bool) -> Any:
        with monkeypatch.context() as m:
            if not at_once:
                m.setattr(bagindex, "_entries_at_once", lambda *_: False)
            with path.open("rb") as f, mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as mm:
                try:
                    ix = bagindex.read_index(mm)
                except bagindex.UnexpectedLayoutError as err:
                    return str(err)
                out = ([(c.number, c.data_pos, c.data_len, c.compression, c.size,
                         {k: v.copy() for k, v in c.entries.items()}) for c in ix.chunks],
                       [(c.id, c.topic, c.fields) for c in ix.connections])
                del ix
                return out

    paths = [mut.write_clean(tmp_path, fmt) for fmt in ("bag", "bag-lz4", "bag-bz2")]
    paths += [p for _, _, _, p in mut.corpus(tmp_path, ["bag"], range(3))]
    read = 0
    for path in paths:
        fast, slow = index(path, True), index(path, False)
        assert_same(fast, slow, path.name)
        read += not isinstance(fast, str)
    assert read >= 12, read  # the clean bags and the damage that leaves the index whole

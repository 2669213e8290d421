"""Result files (mboreplay.results): save/load round-trips every result type exactly.

The property test builds random results from the dataclasses' own type hints (every field,
nested dataclasses, arrays of any dtype and shape, empty ones, NaN, None, tuples, untyped JSON
fields), so a field added later is covered without touching the test.
"""

from __future__ import annotations

import dataclasses
import json
import math
import subprocess
import sys
import types
import typing
from pathlib import Path
from typing import Any, Literal, Union, get_args, get_origin

import numpy as np
import pytest
import xxhash
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from mboreplay.check import CheckResult
from mboreplay.events import Events, LogEvents
from mboreplay.replay import ReplayResult
from mboreplay.results import ResultFileError, SavedResult, load_result

ROOT = Path(__file__).resolve().parents[1]
LOGS = ROOT / "logs"
KINDS = (ReplayResult, LogEvents, CheckResult)


def assert_same(a: Any, b: Any, where: str = "result") -> None:
    """Exactly the same: types, dataclass fields, array dtype/shape/bytes, float bits (any NaN
    equals any NaN: JSON has one), key order."""
    assert type(a) is type(b), (where, type(a), type(b))
    if dataclasses.is_dataclass(a):
        for f in dataclasses.fields(a):
            assert_same(getattr(a, f.name), getattr(b, f.name), f"{where}.{f.name}")
    elif isinstance(a, (np.ndarray, np.generic)):
        assert a.dtype == b.dtype and a.shape == b.shape, (where, a.dtype, b.dtype)
        assert a.tobytes() == b.tobytes(), where
    elif isinstance(a, dict):
        assert list(a) == list(b), (where, list(a), list(b))
        for k in a:
            assert_same(a[k], b[k], f"{where}[{k!r}]")
    elif isinstance(a, (list, tuple)):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_same(x, y, f"{where}[{i}]")
    elif isinstance(a, float):
        assert (math.isnan(a) and math.isnan(b)) or (
            a == b and math.copysign(1.0, a) == math.copysign(1.0, b)), (where, a, b)
    else:
        assert a == b, (where, a, b)


# ------------------------------------------------------------------ strategies from type hints
DTYPES = st.sampled_from([np.float64, np.float32, np.int64, np.int32, np.int8, np.uint8,
                          np.bool_, np.dtype(">f8"), np.dtype("<U3")])
ARRAYS = DTYPES.flatmap(lambda dt: hnp.arrays(
    dt, hnp.array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=3)))
SCALARS = st.one_of(st.none(), st.booleans(), st.integers(), st.floats(), st.text(max_size=6))
JSONISH = st.recursive(
    st.one_of(SCALARS, ARRAYS, st.floats().map(np.float64), st.integers(-9, 9).map(np.int64)),
    lambda inner: st.one_of(
        st.lists(inner, max_size=3), st.lists(inner, max_size=3).map(tuple),
        # keys that look like the file's own markers must survive too
        st.dictionaries(st.one_of(st.text(max_size=6), st.just("__array__"),
                                  st.just("__tuple__")), inner, max_size=3)),
    max_leaves=8)


def strategy(hint: Any) -> st.SearchStrategy[Any]:
    """Values of the type `hint` (the subset of typing the results use)."""
    origin, args = get_origin(hint), get_args(hint)
    if hint is Any:
        return JSONISH
    if hint is type(None):
        return st.none()
    if origin in (Union, types.UnionType):
        return st.one_of(*(strategy(a) for a in args))
    if hint is np.ndarray or origin is np.ndarray:
        return ARRAYS
    if isinstance(hint, type) and dataclasses.is_dataclass(hint):
        hints = typing.get_type_hints(hint)
        return st.builds(hint, **{f.name: strategy(hints[f.name])
                                  for f in dataclasses.fields(hint)})
    if origin is tuple:
        if len(args) == 2 and args[1] is Ellipsis:
            return st.lists(strategy(args[0]), max_size=3).map(tuple)
        return st.tuples(*(strategy(a) for a in args))
    if origin is list:
        return st.lists(strategy(args[0]), max_size=3)
    if origin is dict:
        return st.dictionaries(st.text(max_size=4), strategy(args[1]), max_size=3)
    if origin is Literal:
        return st.sampled_from(args)
    return {float: st.floats(), int: st.integers(), str: st.text(max_size=8),
            bool: st.booleans()}[hint]


@pytest.mark.parametrize("kind", KINDS, ids=lambda k: k.KIND)
@settings(max_examples=40, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                 HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_save_load_round_trips_every_result_type_exactly(kind: type[SavedResult], data: Any,
                                                         tmp_path: Path) -> None:
    original = data.draw(strategy(kind))
    path = tmp_path / f"{kind.KIND}.npz"
    original.save(path)
    assert_same(original, kind.load(path))
    assert_same(original, load_result(path))


# ------------------------------------------------------------------ real results and edges
@pytest.fixture(scope="module")
def wire_results() -> dict[str, SavedResult]:
    from mboreplay.check import check_result, estimates_of
    from mboreplay.events import prepared_from
    from mboreplay.ingest import ingest
    from mboreplay.replay import replay

    log = ingest(LOGS / "wire.bag", use_cache=False)
    res = replay(log, preset="quad-sdk", policies=["none", "swing"])
    legs = {k: tuple(v) for k, v in res.legs.items()}
    prepared = prepared_from(log, res, policies=("none", "swing"))
    events = LogEvents(log.meta.path, {p: prepared.events(p, 2.0, ("hip", "knee"))
                                       for p in ("none", "swing")})
    chk = check_result(log, legs, estimates_of(res.estimate, legs, "replayed"))
    return {"replay": res, "events": events, "check": chk}


def test_real_results_round_trip_exactly(wire_results: dict[str, SavedResult],
                                         tmp_path: Path) -> None:
    for name, result in wire_results.items():
        path = tmp_path / f"{name}.npz"
        result.save(path)
        again = type(result).load(path)
        assert_same(result, again)
        # the loaded result is usable as the original: the same JSON records
        if isinstance(result, (ReplayResult, CheckResult)):
            assert json.dumps(result.to_dict(), default=str) == json.dumps(
                typing.cast("Any", again).to_dict(), default=str)


def test_edge_cases_round_trip(tmp_path: Path) -> None:
    """No events, no swings, no legs, NaN and empty arrays."""
    from mboreplay.reaction import ReactionParams

    cases: list[SavedResult] = [
        LogEvents(None, {}),
        LogEvents("x.bag", {"swing": Events([], float("nan"), (), {}, "")}),
        CheckResult("logged", ReactionParams(), 2.0, [], [], [], {}, {}, None, None),
    ]
    for k, result in enumerate(cases):
        path = tmp_path / f"{k}.npz"
        result.save(path)
        assert_same(result, load_result(path))


def test_unreadable_files_are_one_clear_error(wire_results: dict[str, SavedResult],
                                              tmp_path: Path) -> None:
    wire_results["check"].save(tmp_path / "check.npz")
    with pytest.raises(ResultFileError, match="a 'check' result; expected a 'replay' result"):
        ReplayResult.load(tmp_path / "check.npz")
    (tmp_path / "junk.npz").write_bytes(b"not a zip at all")
    with pytest.raises(ResultFileError, match=r"junk\.npz: not an mboreplay result file"):
        load_result(tmp_path / "junk.npz")
    np.savez(tmp_path / "plain.npz", a=np.zeros(3))
    with pytest.raises(ResultFileError, match=r"plain\.npz: not an mboreplay result file"):
        load_result(tmp_path / "plain.npz")
    # a file of another schema: refused, naming it, its schema and what this tool reads
    with np.load(tmp_path / "check.npz") as npz:
        entries = {k: npz[k] for k in npz.files}
    header = json.loads(entries["__header__"].tobytes())
    header.update(schema=99, version="9.9.9")
    entries["__header__"] = np.frombuffer(json.dumps(header).encode(), dtype=np.uint8)
    np.savez(tmp_path / "future.npz", **entries)
    with pytest.raises(ResultFileError,
                       match=r"future\.npz: result schema 99 \(written by mboreplay 9\.9\.9\); "
                             r"this mboreplay .* reads schema 1"):
        load_result(tmp_path / "future.npz")
    # an older writer of the same schema lacking a field with a default: read, default filled
    header.update(schema=1, version="0.0.1")
    del header["data"]["provenance"]
    entries["__header__"] = np.frombuffer(json.dumps(header).encode(), dtype=np.uint8)
    np.savez(tmp_path / "older.npz", **entries)
    older = CheckResult.load(tmp_path / "older.npz")
    assert older.provenance is None and older.to_dict() == wire_results["check"].to_dict()


def _cli(*args: Any, cwd: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "mboreplay", *map(str, args)], cwd=cwd,
                          capture_output=True, text=True, timeout=300, check=False)


def test_cli_save_records_version_config_and_the_inputs_hash(tmp_path: Path) -> None:
    (tmp_path / "mboreplay.toml").write_text("[replay]\nwindow_ms = 20.0\n")
    done = _cli("replay", LOGS / "wire.bag", "--save", tmp_path / "r.npz", cwd=tmp_path)
    assert done.returncode == 0, done.stderr
    res = ReplayResult.load(tmp_path / "r.npz")
    # the independent truth: xxHash's own one-shot XXH3-128 of the file's bytes
    sha = "xxh3-128:" + xxhash.xxh3_128_hexdigest((LOGS / "wire.bag").read_bytes())
    prov = res.provenance
    assert prov is not None and prov.input_hash == sha and prov.command == "replay"
    assert prov.config["replay"]["window_ms"] == 20.0 and prov.options["window_ms"] == 20.0
    assert res.estimate.config.window_s == 0.02
    # several logs: a directory, one NAME.KIND.npz per log
    out = tmp_path / "saved"
    out.mkdir()
    for command in ("events", "check"):
        done = _cli(command, LOGS / "wire.bag", LOGS / "free.bag", "--save", out, cwd=tmp_path)
        assert done.returncode == 0, done.stderr
    names = sorted(p.name for p in out.iterdir())
    assert names == ["free.bag.check.npz", "free.bag.events.npz", "wire.bag.check.npz",
                     "wire.bag.events.npz"]
    ev = load_result(out / "wire.bag.events.npz")
    assert isinstance(ev, LogEvents) and set(ev.policies) == {"swing"}
    chk = load_result(out / "free.bag.check.npz")
    assert isinstance(chk, CheckResult) and chk.provenance is not None
    assert chk.provenance.options["reaction"]["t_down"] == 0.135
    # refused before any work: several logs into one file, a file that is not .npz
    for args in ((LOGS / "wire.bag", LOGS / "free.bag", "--save", tmp_path / "one.npz"),
                 (LOGS / "wire.bag", "--save", tmp_path / "r.json")):
        bad = _cli("check", *args, cwd=tmp_path)
        assert bad.returncode == 2 and len(bad.stderr.splitlines()) == 1, bad.stderr
        assert "--save" in bad.stderr and "Traceback" not in bad.stderr

"""Property tests: the column-wise batch decoder gives exactly what rosbags' deserializer gives.

Truth is `store.deserialize_ros1` / `store.deserialize_cdr` of each message, read out by plain
attribute access written here (not the decoder's own `_resolve`). Batches mix several layouts of
one message type: several byte lengths, and layouts of equal byte length (string lengths or
per-element array sizes swapped), so the fast path, its layout check and the rosbags fallback
all run. Floats are compared bit for bit (NaN payloads, ±inf, -0.0).
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from dataclasses import dataclass
from functools import cache
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from mboreplay.ingest.columnar import FieldSpec, TopicData, TopicDecoder
from mboreplay.ingest.typestore import make_store
from mboreplay.quadsdk import Builders

JOINT_STATE = "sensor_msgs/msg/JointState"
ROBOT_STATE = "quad_msgs/msg/RobotState"
GRF_ARRAY = "quad_msgs/msg/GRFArray"
LEG_COMMANDS = "quad_msgs/msg/LegCommandArray"
FLAVORS = ("ros1", "ros2")

PROPERTY = settings(
    max_examples=40,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)


@cache
def store_of(flavor: str) -> Any:
    return make_store(flavor)  # type: ignore[arg-type]


def serialize(flavor: str, msg: object, msgtype: str) -> bytes:
    store = store_of(flavor)
    if flavor == "ros1":
        return bytes(store.serialize_ros1(msg, msgtype))
    return bytes(store.serialize_cdr(msg, msgtype))


def deserialize(flavor: str, raw: bytes, msgtype: str) -> Any:
    store = store_of(flavor)
    if flavor == "ros1":
        return store.deserialize_ros1(raw, msgtype)
    return store.deserialize_cdr(raw, msgtype)


# --- references: what each spec means, read from a rosbags message object ----------------------

Ref = Callable[[Any], Any]  # -> tuple[str, ...] (str specs), int (scalars) or a 1-D array


def _arr(values: Any, dtype: Any) -> np.ndarray:
    return np.asarray(list(values), dtype=dtype).reshape(-1)


def _vec(v: Any) -> list[float]:
    return [v.x, v.y, v.z]


@dataclass(frozen=True)
class Case:
    """One spec and its independent reference; `fill` is the element kind ("f", "b" or "i")."""

    spec: FieldSpec
    ref: Ref
    fill: str = "f"


def _header_cases() -> list[Case]:
    return [
        Case(FieldSpec("sec", "header.stamp.sec"), lambda m: int(m.header.stamp.sec), "i"),
        Case(FieldSpec("nsec", "header.stamp.nanosec"), lambda m: int(m.header.stamp.nanosec), "i"),
        Case(FieldSpec("frame", "header.frame_id", "str"), lambda m: (m.header.frame_id,)),
    ]


CASES: dict[str, list[Case]] = {
    JOINT_STATE: [
        *_header_cases(),
        Case(FieldSpec("names", "name.*", "str"), lambda m: tuple(m.name)),
        Case(FieldSpec("pos", "position"), lambda m: _arr(m.position, np.float64)),
        Case(FieldSpec("vel", "velocity"), lambda m: _arr(m.velocity, np.float64)),
        Case(FieldSpec("eff", "effort"), lambda m: _arr(m.effort, np.float64)),
        Case(FieldSpec("name0", "name.0", "str"), lambda m: tuple(m.name[:1])),
    ],
    ROBOT_STATE: [
        *_header_cases(),
        Case(FieldSpec("names", "joints.name.*", "str"), lambda m: tuple(m.joints.name)),
        Case(FieldSpec("pos", "joints.position"), lambda m: _arr(m.joints.position, np.float64)),
        Case(FieldSpec("eff", "joints.effort"), lambda m: _arr(m.joints.effort, np.float64)),
        Case(
            FieldSpec("c", "feet.feet.*.contact"),
            lambda m: _arr((f.contact for f in m.feet.feet), bool),
            "b",
        ),
        Case(
            FieldSpec("fz", "feet.feet.*.position.z"),
            lambda m: _arr((f.position.z for f in m.feet.feet), np.float64),
        ),
        Case(
            FieldSpec("body", "body.pose.position.*"),
            lambda m: _arr(_vec(m.body.pose.position), np.float64),
        ),
        Case(
            FieldSpec("quat", "body.pose.orientation.*"),
            lambda m: _arr([getattr(m.body.pose.orientation, k) for k in "xyzw"], np.float64),
        ),
        Case(FieldSpec("traj", "traj_index"), lambda m: int(m.traj_index), "i"),
    ],
    GRF_ARRAY: [
        *_header_cases(),
        Case(
            FieldSpec("v", "vectors.*.*"),
            lambda m: _arr((x for v in m.vectors for x in _vec(v)), np.float64),
        ),
        Case(FieldSpec("pz", "points.*.z"), lambda m: _arr((p.z for p in m.points), np.float64)),
        Case(FieldSpec("contact", "contact_states"), lambda m: _arr(m.contact_states, bool), "b"),
    ],
    LEG_COMMANDS: [
        *_header_cases(),
        Case(
            FieldSpec("kp", "leg_commands.*.motor_commands.*.kp"),
            lambda m: _arr(
                (c.kp for leg in m.leg_commands for c in leg.motor_commands), np.float64
            ),
        ),
        Case(
            FieldSpec("ff", "leg_commands.*.motor_commands.*.torque_ff"),
            lambda m: _arr(
                (c.torque_ff for leg in m.leg_commands for c in leg.motor_commands), np.float64
            ),
        ),
        Case(
            FieldSpec("kd0", "leg_commands.0.motor_commands.*.kd"),
            lambda m: _arr(
                (c.kd for leg in m.leg_commands[:1] for c in leg.motor_commands), np.float64
            ),
        ),
        Case(
            FieldSpec("fr", "leg_commands.*.header.frame_id", "str"),
            lambda m: tuple(leg.header.frame_id for leg in m.leg_commands),
        ),
    ],
}


# --- message layouts and builders ----------------------------------------------------------------

TEXT = st.text(max_size=6) | st.sampled_from(["", "ab", "c", "a", "bc", "é", "関節", "\x00", "🦿"])
# Any 64-bit pattern (signalling and negative NaNs with payloads), plus hypothesis' own floats.
BITS = st.integers(0, 2**64 - 1).map(lambda i: struct.unpack("<d", struct.pack("<Q", i))[0])
FLOATS = st.floats() | st.sampled_from([0.0, -0.0, np.inf, -np.inf, np.nan]) | BITS


@dataclass(frozen=True)
class Layout:
    """What fixes a message's byte layout: its strings and its array sizes."""

    frame: str
    strings: tuple[str, ...]
    sizes: tuple[int, ...]


def swapped(layout: Layout) -> Layout | None:
    """The same byte length, another layout: the byte lengths of two strings (or two sizes) swap.

    `frame` + `strings` are treated as one list, e.g. ("ab", "c") -> ("a", "bc") in length.
    """
    texts = [layout.frame, *layout.strings]
    lengths = [len(t.encode()) for t in texts]
    for i in range(len(texts) - 1):
        if lengths[i] != lengths[i + 1]:
            texts[i], texts[i + 1] = "q" * lengths[i + 1], "r" * lengths[i]
            return Layout(texts[0], tuple(texts[1:]), layout.sizes)
    sizes = list(layout.sizes)
    for i in range(len(sizes) - 1):
        if sizes[i] != sizes[i + 1]:
            sizes[i], sizes[i + 1] = sizes[i + 1], sizes[i]
            return Layout(layout.frame, layout.strings, tuple(sizes))
    return None


def renamed(layout: Layout) -> Layout | None:
    """The same byte lengths and sizes, other string contents (the layout check reads them)."""
    texts = [layout.frame, *layout.strings]
    other = [
        "z" * len(t.encode()) if t != "z" * len(t.encode()) else "y" * len(t.encode())
        for t in texts
    ]
    if other == texts or not any(other):
        return None
    return Layout(other[0], tuple(other[1:]), layout.sizes)


def layouts(msgtype: str) -> st.SearchStrategy[Layout]:
    if msgtype in (JOINT_STATE, ROBOT_STATE):
        n = st.integers(0, 15)
        # position, velocity, effort (often the joint count, sometimes not), and feet.
        extra = 4 if msgtype == ROBOT_STATE else 3
        return n.flatmap(
            lambda k: st.builds(
                Layout,
                TEXT,
                st.lists(TEXT, min_size=k, max_size=k).map(tuple),
                st.lists(
                    st.sampled_from([k, k, 0, 4]) | st.integers(0, 15),
                    min_size=extra,
                    max_size=extra,
                ).map(tuple),
            )
        )
    if msgtype == GRF_ARRAY:
        return st.builds(Layout, TEXT, st.just(()), st.integers(0, 8).map(lambda k: (k,)))
    # LegCommandArray: motors per leg; leg header frame ids are the strings.
    return st.lists(st.integers(0, 4), max_size=5).flatmap(
        lambda legs: st.builds(
            Layout,
            TEXT,
            st.lists(TEXT, min_size=len(legs), max_size=len(legs)).map(tuple),
            st.just(tuple(legs)),
        )
    )


def build(
    flavor: str, msgtype: str, layout: Layout, rng: np.random.Generator, pool: np.ndarray
) -> object:
    """A message of `layout`, with values drawn from `pool` (bit patterns kept)."""
    b = Builders(store_of(flavor))

    def vals(n: int) -> np.ndarray:
        return pool[rng.integers(0, len(pool), size=n)] if n else np.zeros(0)

    def vals32(n: int) -> np.ndarray:  # for float32 fields: representable values (or ±inf)
        with np.errstate(over="ignore"):
            return vals(n).astype(np.float32).astype(np.float64)

    stamp = int(rng.integers(0, 2**31 - 1)) * 10**9 + int(rng.integers(0, 10**9))
    if msgtype == JOINT_STATE:
        npos, nvel, neff = layout.sizes
        return b.t[JOINT_STATE](
            header=b.header(stamp, layout.frame),
            name=list(layout.strings),
            position=vals(npos),
            velocity=vals(nvel),
            effort=vals(neff),
        )
    if msgtype == ROBOT_STATE:
        npos, nvel, neff, nfeet = layout.sizes
        msg = b.robot_state(
            stamp,
            layout.strings,
            vals(npos),
            vals(nvel),
            vals(neff),
            pose=vals(7).tolist(),
            twist=vals(6).tolist(),
            contact=rng.integers(0, 2, size=nfeet).astype(bool).tolist(),
            frame_id=layout.frame,
        )
        for foot in msg.feet.feet:
            foot.position = b.vector3(vals(3))
        msg.traj_index = int(rng.integers(0, 2**32))
        return msg
    if msgtype == GRF_ARRAY:
        (n,) = layout.sizes
        msg = b.grf_array(
            stamp, rng.integers(0, 2, size=n).astype(bool).tolist(), vals(3 * n), vals(3 * n)
        )
        msg.header = b.header(stamp, layout.frame)
        return msg
    if layout.sizes == (3, 3, 3, 3):
        msg = b.leg_command_array(stamp, kp=vals32(12), torque_ff=vals(12), kd=vals32(12))
    else:
        # Other shapes than the builder's 4 x 3: its MotorCommands, copied, with new values.
        model = b.leg_command_array(stamp).leg_commands[0].motor_commands[0]
        legs = []
        for k, count in enumerate(layout.sizes):
            cmds = []
            for _ in range(count):
                cmd = b.t["quad_msgs/msg/MotorCommand"](
                    **{
                        f: getattr(model, f)
                        for f in model.__dataclass_fields__
                        if not f.startswith("__")
                    }
                )
                cmd.kp, cmd.kd = (float(x) for x in vals32(2))
                cmd.torque_ff = float(vals(1)[0])
                cmds.append(cmd)
            legs.append(
                b.t["quad_msgs/msg/LegCommand"](header=b.header(stamp + k), motor_commands=cmds)
            )
        msg = b.t[LEG_COMMANDS](header=b.header(stamp), leg_commands=legs)
    for leg, frame in zip(msg.leg_commands, layout.strings, strict=False):
        leg.header = b.header(stamp, frame)
    msg.header = b.header(stamp, layout.frame)
    return msg


@dataclass
class Batch:
    raws: list[bytes]
    batch: int

    def __repr__(self) -> str:
        return f"Batch(lengths={[len(r) for r in self.raws]}, batch={self.batch})"


@st.composite
def batches(draw: st.DrawFn, flavor: str, msgtype: str, single: Layout | None = None) -> Batch:
    """Several layouts (and equal-length variants of them), many messages, one small batch size.

    With `single`, every message has that one layout (only the values differ).
    """
    if single is not None:
        shapes = [single]
    else:
        shapes = draw(st.lists(layouts(msgtype), min_size=2, max_size=4))
        for lay in list(shapes):
            for variant in (swapped(lay), renamed(lay)):
                if variant is not None and draw(st.booleans()):
                    shapes.append(variant)
    pool = np.array(draw(st.lists(FLOATS, min_size=1, max_size=12)), dtype=np.float64)
    picks = draw(st.lists(st.integers(0, len(shapes) - 1), min_size=1, max_size=24))
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    raws = [serialize(flavor, build(flavor, msgtype, shapes[i], rng, pool), msgtype) for i in picks]
    return Batch(raws, draw(st.integers(1, 9)))


# --- comparison -----------------------------------------------------------------------------------


def decode(
    flavor: str, msgtype: str, raws: list[bytes], specs: tuple[FieldSpec, ...], batch: int
) -> TopicData:
    dec = TopicDecoder(store_of(flavor), msgtype, flavor == "ros2", specs, batch=batch)
    for i, raw in enumerate(raws):
        dec.add(1000 + i, raw)
    return dec.finish()


def decode_blocks(
    flavor: str, msgtype: str, raws: list[bytes], specs: tuple[FieldSpec, ...], batch: int
) -> TopicData:
    """The fast path's entry (`add_block`): the messages in one buffer, 1-7 bytes apart (a
    chunk's record headers), `batch` messages a call, rows filled out of order, and blocks of
    at most 3 messages' bytes (so the cache-sized blocks split every call)."""
    from mboreplay.ingest import columnar

    gaps = [1 + (7 * i) % 7 for i in range(len(raws))]
    starts = np.cumsum([0] + [len(r) + g for r, g in zip(raws, gaps, strict=True)])[:-1] + gaps
    buf = np.zeros(int(starts[-1]) + len(raws[-1]) + 3 if raws else 0, np.uint8)
    for at, raw in zip(starts, raws, strict=True):
        buf[at : at + len(raw)] = np.frombuffer(raw, np.uint8)
    lengths = np.array([len(r) for r in raws], np.int64)
    rows = np.arange(len(raws))[::-1].copy()  # the last message into row 0, and so on
    dec = TopicDecoder(store_of(flavor), msgtype, flavor == "ros2", specs,
                       expected=len(raws))
    saved = columnar.BLOCK_BYTES
    columnar.BLOCK_BYTES = 3 * max(map(len, raws), default=1)
    try:
        for k in range(0, len(raws), batch):
            sl = slice(k, k + batch)
            dec.add_block(buf, starts[sl].astype(np.int64), lengths[sl], rows[sl])
    finally:
        columnar.BLOCK_BYTES = saved
    data = dec.finish_block(1000 + rows[::-1])
    # back into message order, for the same checks as `decode`'s
    order = rows
    fields = {k: v[order] for k, v in data.fields.items()}
    strings = {k: (vals, codes[order]) for k, (vals, codes) in data.strings.items()}
    return TopicData(1000 + np.arange(len(raws)), fields, strings, data.fallback_messages)


DECODERS = (decode, decode_blocks)


def bits(a: np.ndarray) -> np.ndarray:
    """Bit patterns, compared at float64 width (float32 widens exactly)."""
    a = np.asarray(a)
    if a.dtype.kind == "f":
        return a.astype(np.float64).view(np.uint64)
    return a.astype(np.int64)


def same(got: np.ndarray, ref: np.ndarray) -> bool:
    """Exactly equal: bit for bit for floats; a bool column must hold exactly False/True (0/1)."""
    if ref.dtype.kind == "b":
        return got.dtype.kind == "b" and bool(np.array_equal(got, ref))
    return bool(np.array_equal(bits(got), bits(ref)))


def check_numeric(key: str, got: np.ndarray, refs: list[np.ndarray], fill: str) -> None:
    width = max(len(r) for r in refs)
    assert got.shape == (len(refs), width), (key, got.shape, width)
    for i, ref in enumerate(refs):
        k = len(ref)
        assert same(got[i, :k], ref), (key, i, got[i, :k], ref)
        pad = got[i, k:]
        # TopicData pads narrower rows with NaN, False or 0, whichever the column's dtype is.
        if fill == "b":
            assert got.dtype.kind == "b", (key, got.dtype)  # bool columns stay bool
        if got.dtype.kind == "f":
            assert np.isnan(pad).all(), (key, i, pad)
        else:
            assert not pad.any(), (key, i, pad)


def check_all(flavor: str, msgtype: str, raws: list[bytes], data: TopicData) -> None:
    msgs = [deserialize(flavor, raw, msgtype) for raw in raws]
    assert len(data) == len(raws)
    np.testing.assert_array_equal(data.log_ns, 1000 + np.arange(len(raws)))
    assert 0 <= data.fallback_messages <= len(raws)
    for case in CASES[msgtype]:
        key = case.spec.key
        refs = [case.ref(m) for m in msgs]
        if case.spec.kind == "str":
            values, codes = data.strings[key]
            assert len(codes) == len(raws)
            assert [values[c] for c in codes] == refs, key
            assert len(set(values)) == len(values), key  # each distinct tuple is stored once
            continue
        got = data.fields[key]
        if case.fill == "i" and not isinstance(refs[0], np.ndarray):
            assert got.shape == (len(raws),), (key, got.shape)
            assert got.dtype.kind in "iu", (key, got.dtype)
            assert got.tolist() == refs, key
            continue
        if case.fill == "b":
            assert got.dtype.kind in "bf", (key, got.dtype)
        check_numeric(key, got, refs, case.fill)


def _run(flavor: str, msgtype: str, b: Batch) -> None:
    specs = tuple(c.spec for c in CASES[msgtype])
    for run in DECODERS:
        data = run(flavor, msgtype, b.raws, specs, b.batch)
        lengths = len(set(map(len, b.raws)))
        event(f"distinct byte lengths in the batch: {lengths if lengths < 3 else '3+'}")
        event(f"decoded by rosbags: {'some' if data.fallback_messages else 'none'}")
        check_all(flavor, msgtype, b.raws, data)


@pytest.mark.parametrize("flavor", FLAVORS)
@pytest.mark.parametrize("msgtype", [JOINT_STATE, ROBOT_STATE, GRF_ARRAY, LEG_COMMANDS])
@PROPERTY
@given(data=st.data())
def test_quad_sdk_messages_match_rosbags(flavor: str, msgtype: str, data: st.DataObject) -> None:
    _run(flavor, msgtype, data.draw(batches(flavor, msgtype)))


@pytest.mark.parametrize("flavor", FLAVORS)
@pytest.mark.parametrize("msgtype", list(CASES))
@settings(PROPERTY, max_examples=10)
@given(data=st.data())
def test_one_layout_never_falls_back(flavor: str, msgtype: str, data: st.DataObject) -> None:
    # Whatever the layout (empty arrays, odd string lengths, CDR padding), when every message
    # shares it the template walk must parse it and every row must take the fast path.
    layout = data.draw(layouts(msgtype), label="layout")
    b = data.draw(batches(flavor, msgtype, single=layout))
    assert len(set(map(len, b.raws))) == 1
    specs = tuple(c.spec for c in CASES[msgtype])
    for run in DECODERS:
        decoded = run(flavor, msgtype, b.raws, specs, b.batch)
        assert decoded.fallback_messages == 0
        check_all(flavor, msgtype, b.raws, decoded)


# --- deterministic cases --------------------------------------------------------------------------


def _joint_states(flavor: str, names_per_msg: list[list[str]], seed: int = 0) -> list[bytes]:
    b = Builders(store_of(flavor))
    rng = np.random.default_rng(seed)
    out = []
    for k, names in enumerate(names_per_msg):
        n = len(names)
        msg = b.joint_state(
            10**9 + k, names, rng.normal(size=n), rng.normal(size=n), rng.normal(size=n)
        )
        out.append(serialize(flavor, msg, JOINT_STATE))
    return out


@pytest.mark.parametrize("flavor", FLAVORS)
def test_uniform_batch_uses_the_fast_path(flavor: str) -> None:
    raws = _joint_states(flavor, [["8", "0", "1", "9", "2", "3"]] * 50)
    assert len({len(r) for r in raws}) == 1
    specs = tuple(c.spec for c in CASES[JOINT_STATE])
    for batch in (7, 50, 8192):
        data = decode(flavor, JOINT_STATE, raws, specs, batch)
        assert data.fallback_messages == 0
        check_all(flavor, JOINT_STATE, raws, data)


@pytest.mark.parametrize("flavor", FLAVORS)
def test_layout_collision_is_caught(flavor: str) -> None:
    # "ab","c" and "a","bc": the same byte length, with the second string at another offset.
    names = [["ab", "c"], ["a", "bc"], ["ab", "c"], ["a", "bc"], ["ab", "c"]]
    raws = _joint_states(flavor, names)
    assert len({len(r) for r in raws}) == 1
    specs = tuple(c.spec for c in CASES[JOINT_STATE])
    for run in DECODERS:
        data = run(flavor, JOINT_STATE, raws, specs, 8192)
        assert data.fallback_messages >= 1  # the rows whose layout differs from the template
        check_all(flavor, JOINT_STATE, raws, data)
        sets, codes = data.strings["names"]
        assert [sets[c] for c in codes] == [tuple(n) for n in names]


@pytest.mark.parametrize("flavor", FLAVORS)
def test_swapped_array_sizes_are_caught(flavor: str) -> None:
    # LegCommandArray with 3+1 and 1+3 motors per leg: equal length, different element paths.
    rng = np.random.default_rng(1)
    pool = rng.normal(size=16)
    lays = [Layout("", ("", ""), (3, 1)), Layout("", ("", ""), (1, 3))] * 3
    raws = [
        serialize(flavor, build(flavor, LEG_COMMANDS, lay, rng, pool), LEG_COMMANDS) for lay in lays
    ]
    assert len({len(r) for r in raws}) == 1
    specs = tuple(c.spec for c in CASES[LEG_COMMANDS])
    for run in DECODERS:
        data = run(flavor, LEG_COMMANDS, raws, specs, 8192)
        assert data.fallback_messages >= 1
        check_all(flavor, LEG_COMMANDS, raws, data)


@pytest.mark.parametrize("flavor", FLAVORS)
def test_bool_column_keeps_its_dtype(flavor: str) -> None:
    b = Builders(store_of(flavor))
    zeros = np.zeros(2)

    def robot_state(names: list[str], feet: tuple[bool, ...]) -> bytes:
        return serialize(
            flavor, b.robot_state(1, names, zeros, zeros, zeros, contact=feet), ROBOT_STATE
        )

    raws = [
        robot_state(["x", "y"], (True, False, True, True)),
        robot_state(["x", "y"], ()),  # no feet: no leaf matches feet.feet.*.contact
        robot_state(["ab", "c"], (True,)),  # these two: one length, two layouts
        robot_state(["a", "bc"], (True,)),
        robot_state(["ab", "c"], (True, True)),  # and these two
        robot_state(["a", "bc"], (True, True)),
    ]
    data = decode(flavor, ROBOT_STATE, raws, (FieldSpec("c", "feet.feet.*.contact"),), 8192)
    assert data.fallback_messages == 2
    got = data.fields["c"]
    f = False
    want = [
        [True, f, True, True],
        [f, f, f, f],
        [True, f, f, f],
        [True, f, f, f],
        [True, True, f, f],
        [True, True, f, f],
    ]
    assert got.dtype == np.bool_, (got.dtype, got)
    np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("flavor", FLAVORS)
@pytest.mark.parametrize(
    ("pattern", "expected"),
    [("position.*", [[1.0, 2.0]] * 2), ("position.1", [2.0, 2.0])],
)
def test_wildcard_into_a_numeric_array(flavor: str, pattern: str, expected: list[Any]) -> None:
    b = Builders(store_of(flavor))
    msg = b.joint_state(1, ["a", "b"], [1.0, 2.0], [3.0, 4.0], [5.0, 6.0])
    raws = [serialize(flavor, msg, JOINT_STATE)] * 2
    data = decode(flavor, JOINT_STATE, raws, (FieldSpec("x", pattern),), 8192)
    np.testing.assert_array_equal(data.fields["x"], expected)


def test_corrupt_count_is_a_clear_error_not_a_hang() -> None:
    """A sequence count larger than the message is caught by the layout walk; rosbags then
    reports the message as undecodable (LogFormatError), in well under a second."""
    from mboreplay.errors import LogFormatError

    st = store_of("ros1")
    raw = bytearray(st.serialize_ros1(Builders(st).grf_array(1, (True,) * 4), GRF_ARRAY))
    struct.pack_into("<I", raw, 16, 2_000_000)  # the `vectors` count, just after the header
    dec = TopicDecoder(st, GRF_ARRAY, False, (FieldSpec("v", "vectors.*.*"),), topic="/grfs")
    dec.add(0, bytes(raw))
    with pytest.raises(LogFormatError, match="/grfs"):
        dec.finish()

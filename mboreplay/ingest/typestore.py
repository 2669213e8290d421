"""Message type stores: a standard ROS store, the shipped quad_msgs, and user `.msg` files.

Logs that embed their definitions are decoded with those; this store is the fallback for logs
that embed none (some rosbag2 sqlite3 bags) and the source of types for the writers.
"""

from __future__ import annotations

import functools
import re
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Literal

from rosbags.interfaces import MessageDefinitionFormat
from rosbags.typesys import Stores, get_types_from_idl, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from mboreplay.errors import MessageTypeError

if TYPE_CHECKING:
    from collections.abc import Iterable, Sequence

    from rosbags.interfaces import Connection

Flavor = Literal["ros1", "ros2"]
STORES: dict[str, Stores] = {
    "noetic": Stores.ROS1_NOETIC,
    "humble": Stores.ROS2_HUMBLE,
    "jazzy": Stores.ROS2_JAZZY,
}
_SEPARATOR = re.compile(r"^={10,}\s*$", re.MULTILINE)


def _msg_type_name(path: Path, root: Path) -> str:
    """`pkg/msg/Name` for a `.msg` file under `root` (`pkg/msg/Name.msg` or `pkg/Name.msg`)."""
    parent = path.parent
    pkg = parent.parent.name if parent.name == "msg" and parent != root else parent.name
    return f"{pkg}/msg/{path.stem}"


def definitions_in_dir(directory: Path) -> dict[str, str]:
    """Every `.msg` file below `directory`, as type name → definition text."""
    if not directory.is_dir():
        raise MessageTypeError(f"{directory}: --msg-dir is not a directory")
    found = {
        _msg_type_name(p, directory): p.read_text(encoding="utf-8")
        for p in sorted(directory.rglob("*.msg"))
    }
    if not found:
        raise MessageTypeError(f"{directory}: no .msg files found under --msg-dir")
    return found


def shipped_definitions(*, legacy_body_force: bool = False) -> dict[str, str]:
    """The quad_msgs definitions packaged with mboreplay."""
    root = resources.files("mboreplay") / "msg"
    package = "quad_msgs_legacy" if legacy_body_force else "quad_msgs"
    defs = {
        f"quad_msgs/msg/{f.name[:-4]}": f.read_text(encoding="utf-8")
        for f in (root / "quad_msgs").iterdir()
        if f.name.endswith(".msg")
    }
    if legacy_body_force:
        legacy = root / package / "BodyForceEstimate.msg"
        defs["quad_msgs/msg/BodyForceEstimate"] = legacy.read_text(encoding="utf-8")
    return defs


def register(store: Typestore, definitions: dict[str, str],
             replaceable: set[str] | None = None) -> None:
    """Parse and register the definitions of types that `store` does not have yet.

    Types already present keep their definition, but for those in `replaceable` (the shipped
    ones, in a store copied from `_shipped_store`), which a differing definition replaces:
    the caller registers layers from the most trusted (embedded in the log) to the least.
    A type a layer registers, or finds already the same, is no longer replaceable.
    """
    replaceable = set() if replaceable is None else replaceable
    types: dict = {}
    for name, text in definitions.items():
        if name in store.fielddefs and name not in replaceable:
            continue
        try:
            types.update(get_types_from_msg(text, name))
        except Exception as err:
            raise MessageTypeError(f"cannot parse the definition of {name}: {err}") from None
    _put_types(store, types, replaceable)


def _put_types(store: Typestore, types: dict, replaceable: set[str]) -> None:
    """Register parsed `types` in `store` under `register`'s rules."""
    new = {}
    for name, definition in types.items():
        if name not in store.fielddefs:
            new[name] = definition
        elif name in replaceable:
            replaceable.discard(name)
            if _same_fields(store.fielddefs[name], definition):
                continue
            del store.fielddefs[name]  # a shipped type the log defines otherwise
            store.types.pop(name, None)
            store.cache.pop(name, None)
            new[name] = definition
    if new:
        store.register(new)


def _same_fields(have: tuple, definition: tuple) -> bool:
    """Whether a parsed definition has the registered one's constants and fields."""
    return tuple(have[:2]) == tuple(definition[:2])


@functools.cache
def _shipped_store(distro: str, legacy_body_force: bool) -> Typestore:
    """`distro`'s standard store with the shipped quad_msgs: parsed once, only ever copied."""
    store = get_typestore(STORES[distro])
    register(store, shipped_definitions(legacy_body_force=legacy_body_force))
    return store


@functools.cache
def _standard_names(distro: str) -> frozenset[str]:
    return frozenset(get_typestore(STORES[distro]).fielddefs)


@functools.cache
def _shipped_md5(distro: str, legacy_body_force: bool, msgtype: str) -> str | None:
    """The ROS 1 md5sum of a type of `_shipped_store` (None: not there)."""
    store = _shipped_store(distro, legacy_body_force)
    if msgtype not in store.fielddefs:
        return None
    return store.generate_msgdef(msgtype, ros_version=1)[1]


def make_store(
    flavor: Flavor,
    *,
    distro: str | None = None,
    msg_dirs: Iterable[Path] = (),
    legacy_body_force: bool = False,
    embedded: Iterable[tuple[str, str, str]] = (),
) -> Typestore:
    """A fresh store: the log's embedded schemas, the user's `.msg` files, then quad_msgs.

    `embedded` holds (type name, schema encoding, schema text) triples. A layer never replaces a
    type that a more trusted layer, or the standard store of `distro`, already defines.
    """
    distro = distro or ("noetic" if flavor == "ros1" else "humble")
    if distro not in STORES:
        raise MessageTypeError(f"unknown ROS distribution {distro!r}; known: {', '.join(STORES)}")
    base = _shipped_store(distro, legacy_body_force)
    store = Typestore()
    store.fielddefs.update(base.fielddefs)
    store.types.update(base.types)
    replaceable = set(base.fielddefs) - _standard_names(distro)
    for name, encoding, text in embedded:
        register_schema(store, name, encoding, text, replaceable)
    for directory in msg_dirs:
        register(store, definitions_in_dir(Path(directory)), replaceable)
    return store


def store_for(
    flavor: Flavor,
    embedded: list[tuple[str, str, str]],
    n_topics: int,
    msg_dirs: Iterable[Path],
    distro: str | None,
    skip: set[str] | frozenset[str] = frozenset(),
) -> tuple[Typestore, str]:
    """A log's type store (see `make_store`), and where its definitions come from.

    `skip`: embedded types known to equal the store's own (not parsed again; still counted).

    "embedded": the log embeds one per topic or more; "mixed": fewer; "fallback": none (the
    standard, `--msg-dir` and shipped types decode it).
    """
    store = make_store(flavor, distro=distro, msg_dirs=msg_dirs,
                       embedded=[e for e in embedded if e[0] not in skip])
    if not embedded:
        return store, "fallback"
    return store, "embedded" if len(embedded) >= n_topics else "mixed"


def store_for_connections(
    flavor: Flavor, conns: Sequence[Connection], msg_dirs: Iterable[Path], distro: str | None
) -> tuple[Typestore, str]:
    """The type store of a log that rosbags' reader opened (see `store_for`).

    Built from the definitions its connections embed; each connection counts as a topic. A
    ROS 1 connection whose md5sum is that of the shipped or standard type of its name embeds
    that very definition (the sum covers every nested type): it is not parsed again.
    """
    embedded = [d for c in conns if (d := embedded_definition(c, flavor))]
    known = set()
    name = distro or "noetic"
    if flavor == "ros1" and not msg_dirs and name in STORES:
        known = {c.msgtype for c in conns
                 if c.digest and _shipped_md5(name, False, c.msgtype) == c.digest}
    return store_for(flavor, embedded, len(conns), msg_dirs, distro, skip=known)


def embedded_definition(conn: Connection, flavor: Flavor) -> tuple[str, str, str] | None:
    """The (type name, schema encoding, text) that a rosbags connection embeds, if any."""
    fmt = conn.msgdef.format
    if fmt == MessageDefinitionFormat.MSG and conn.msgdef.data:
        return (conn.msgtype, "ros1msg" if flavor == "ros1" else "ros2msg", conn.msgdef.data)
    if fmt == MessageDefinitionFormat.IDL and conn.msgdef.data:
        return (conn.msgtype, "ros2idl", conn.msgdef.data)
    return None


def split_schema(text: str, name: str) -> dict[str, str]:
    """Split a concatenated ros1msg/ros2msg schema (MCAP, ROS 1 connection header) by type."""
    parts = _SEPARATOR.split(text)
    defs = {name: parts[0]}
    for part in parts[1:]:
        lines = part.strip("\n").split("\n", 1)
        header = lines[0].strip()
        if not header.startswith("MSG:"):
            continue
        sub = header[4:].strip()
        if "/msg/" not in sub and "/" in sub:
            sub = sub.replace("/", "/msg/", 1)
        defs[sub] = lines[1] if len(lines) > 1 else ""
    return defs


def register_schema(store: Typestore, name: str, encoding: str, text: str,
                    replaceable: set[str] | None = None) -> None:
    """Register an embedded schema (MCAP `ros1msg`, `ros2msg` or `ros2idl`) into `store`."""
    replaceable = set() if replaceable is None else replaceable
    if encoding == "ros2idl":
        sections = [text]
        if text.startswith("=" * 80 + "\nIDL: "):
            sections = [part.split("\n", 1)[1] for part in text.split("=" * 80 + "\n")[1:]]
        types: dict = {}
        for idl in sections:
            types.update(get_types_from_idl(idl))
        _put_types(store, types, replaceable)
        return
    register(store, split_schema(text, name), replaceable)


def ros2_name(msgtype: str) -> str:
    """`pkg/Name` → `pkg/msg/Name`, as rosbags spells types."""
    if "/msg/" in msgtype or msgtype.count("/") != 1:
        return msgtype
    return msgtype.replace("/", "/msg/", 1)

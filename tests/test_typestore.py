"""The type store's layers: what the log embeds wins over what mboreplay ships, never over the
standard ROS types, and a definition the log shares with the shipped one is not parsed again.

`make_store` copies one store per process (the standard types and the shipped quad_msgs,
parsed once) and puts the log's layers on top; these tests check that the copy behaves as
building every store from scratch did.
"""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import pytest

from mboreplay.ingest import typestore
from mboreplay.ingest.typestore import make_store, store_for_connections

BODY_FORCE = "quad_msgs/msg/BodyForceEstimate"
LEGACY = "Header header\ngeometry_msgs/Wrench[] body_wrenches\n"
CURRENT = "Header header\nfloat64[] joint_torques\n"


def _fields(store: Any, name: str) -> list[str]:
    return [f for f, _ in store.fielddefs[name][1]]


def test_an_embedded_definition_replaces_the_shipped_one_in_that_store_only() -> None:
    legacy = make_store("ros1", embedded=[(BODY_FORCE, "ros1msg", LEGACY)])
    assert _fields(legacy, BODY_FORCE) == ["header", "body_wrenches"]
    # the next store, and the process's shipped one, keep the shipped definition
    assert _fields(make_store("ros1"), BODY_FORCE) == ["header", "joint_torques"]
    assert _fields(typestore._shipped_store("noetic", False), BODY_FORCE) == [
        "header", "joint_torques"]


def test_an_identical_embedded_definition_keeps_the_shipped_type() -> None:
    base = typestore._shipped_store("noetic", False)
    same = make_store("ros1", embedded=[(BODY_FORCE, "ros1msg", CURRENT)])
    assert same.types[BODY_FORCE] is base.types[BODY_FORCE]  # not registered again


def test_a_standard_type_is_never_replaced() -> None:
    odd = "uint32 seq\n"  # not std_msgs/Header's definition
    store = make_store("ros1", embedded=[("std_msgs/msg/Header", "ros1msg", odd)])
    assert _fields(store, "std_msgs/msg/Header") == ["seq", "stamp", "frame_id"]


def test_the_legacy_schema_is_a_store_of_its_own() -> None:
    legacy = make_store("ros1", legacy_body_force=True)
    assert _fields(legacy, BODY_FORCE) == ["header", "body_wrenches"]
    assert _fields(make_store("ros1"), BODY_FORCE) == ["header", "joint_torques"]


def test_a_ros1_connection_with_the_shipped_md5_is_not_parsed(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Its md5sum covers every nested definition: equal sums, equal definitions."""
    md5 = typestore._shipped_md5("noetic", False, BODY_FORCE)
    assert md5 is not None and len(md5) == 32
    parsed: list[str] = []
    real = typestore.get_types_from_msg

    def spy(text: str, name: str) -> object:
        parsed.append(name)
        return real(text, name)

    monkeypatch.setattr(typestore, "get_types_from_msg", spy)

    def conn(digest: str, text: str) -> SimpleNamespace:
        from rosbags.interfaces import MessageDefinition, MessageDefinitionFormat

        return SimpleNamespace(msgtype=BODY_FORCE, digest=digest,
                               msgdef=MessageDefinition(MessageDefinitionFormat.MSG, text))

    store, defs = store_for_connections("ros1", [conn(md5, CURRENT)], (), None)
    assert parsed == [] and defs == "embedded"
    assert _fields(store, BODY_FORCE) == ["header", "joint_torques"]
    # another sum: the embedded text is parsed, and it is what the store holds
    store, defs = store_for_connections("ros1", [conn("0" * 32, LEGACY)], (), None)
    assert parsed == [BODY_FORCE] and defs == "embedded"
    assert _fields(store, BODY_FORCE) == ["header", "body_wrenches"]

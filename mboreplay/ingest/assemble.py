"""Decoded message streams → JointLog: the assembly of a log from any message container.

After a container is open as a `Source` (`containers`) and a profile has chosen its roles
(`profiles`), one pass over the raw messages decodes only what the roles need (`columnar`);
then come the time-base choice, the repairs (`timing`) and the assembly of the JointLog's
joints, streams and meta. CSV logs are assembled by `csvlog`.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from mboreplay.errors import LogFormatError, ProfileError
from mboreplay.ingest import timing
from mboreplay.ingest.columnar import TopicData, TopicDecoder
from mboreplay.ingest.containers import open_source
from mboreplay.ingest.direct import scan_direct
from mboreplay.ingest.mcapfile import refuse_undecodable
from mboreplay.ingest.profiles import Profile, Role, choose
from mboreplay.ingest.source import Source, TopicCount
from mboreplay.log import JointLog, LogMeta, Stream
from mboreplay.plan import PlanMessages
from mboreplay.quadsdk import COMMAND_FIELDS, LEGS, legs_of
from mboreplay.timegrid import find_gaps

if TYPE_CHECKING:
    from collections.abc import Iterable

    from mboreplay.cache import InlineDigest

Progress = Callable[[int, int | None], None]


def scan(
    source: Source, roles: list[Role], progress: Progress | None = None
) -> tuple[dict[str, TopicData], dict[str, TopicCount]]:
    """Decode the roles' topics and count every topic, in one pass."""
    decoders: dict[str, list[tuple[Role, TopicDecoder]]] = {}
    for role in roles:
        info = source.topics[role.topic]
        dec = TopicDecoder(source.store, role.msgtype, info.cdr, role.specs, topic=role.topic)
        decoders.setdefault(role.topic, []).append((role, dec))
    counters: dict[str, TopicCount] = {name: TopicCount() for name in source.topics}
    total = sum(t.count or 0 for t in source.topics.values()) or None
    done = 0
    for topic, t_ns, raw in source.messages():
        c = counters.get(topic)
        if c is None:
            c = counters[topic] = TopicCount()
        c.see(t_ns)
        for _role, dec in decoders.get(topic, ()):
            dec.add(t_ns, raw)
        done += 1
        if progress is not None and done % 20000 == 0:
            progress(done, total)
    if progress is not None:
        progress(done, total)
    return {r.role: d.finish() for pairs in decoders.values() for r, d in pairs}, counters


class _Assembler:
    """Turns decoded topics into a JointLog, collecting warnings on the way."""

    def __init__(self, path: Path, data: dict[str, TopicData], roles: list[Role]) -> None:
        self.path = path
        self.data = data
        self.topic_of = {r.role: r.topic for r in roles}
        self.warnings: list[str] = []
        self.start_ns = 0

    def stamps(self, role: str) -> tuple[np.ndarray, str]:
        d = self.data[role]
        ns, base, warn = timing.stamps_ns(
            d.fields.get("sec"), d.fields.get("nsec"), d.log_ns, self.topic_of[role]
        )
        self.warnings += warn
        return ns, base

    def joints(
        self,
    ) -> tuple[np.ndarray, tuple[str, ...], np.ndarray, np.ndarray, np.ndarray, str, np.ndarray]:
        d = self.data["joints"]
        topic = self.topic_of["joints"]
        if len(d) == 0:
            raise LogFormatError(f"{self.path}: {topic} has no messages")
        ns, base = self.stamps("joints")
        sets, codes = d.strings["names"]
        counts = np.bincount(codes, minlength=len(sets))
        names = sets[int(np.argmax(counts))]
        if not names:
            raise LogFormatError(f"{self.path}: {topic} messages carry no joint names")
        q, qd, tau = (
            self._by_name(d.fields[k], sets, codes, names, topic, k)
            for k in ("position", "velocity", "effort")
        )
        return ns, names, q, qd, tau, base, codes

    def _by_name(
        self,
        arr: np.ndarray,
        sets: list[tuple[str, ...]],
        codes: np.ndarray,
        names: tuple[str, ...],
        topic: str,
        what: str,
    ) -> np.ndarray:
        """Columns in `names` order, whatever order each message listed its joints in."""
        n = len(names)
        if arr.shape[1] == 0:
            self.warnings.append(f"{topic}: no {what} values; filled with 0")
            return np.zeros((len(arr), n))
        if len(sets) == 1 and arr.shape[1] >= n:
            return np.ascontiguousarray(arr[:, :n], dtype=np.float64)
        out = np.full((len(arr), n), np.nan)
        for code, names_k in enumerate(sets):
            rows = codes == code
            cols = [names_k.index(j) if j in names_k else -1 for j in names]
            for i, c in enumerate(cols):
                if 0 <= c < arr.shape[1]:
                    out[rows, i] = arr[rows, c]
        if len(sets) > 1 and what == "position":
            self.warnings.append(
                f"{topic}: {len(sets)} different joint name lists; values mapped by name"
            )
        return out

    def stream(
        self,
        role: str,
        fields: dict[str, np.ndarray],
        columns: tuple[str, ...],
        name: str | None = None,
        ns: np.ndarray | None = None,
        base: str | None = None,
    ) -> Stream:
        if ns is None:
            ns, base = self.stamps(role)
        order, warn = timing.order_and_dedupe(ns, self.topic_of[role])
        self.warnings += warn
        t = (ns[order] - self.start_ns) * 1e-9
        return Stream(
            t,
            {k: _take(v, order) for k, v in fields.items()},
            columns,
            self.topic_of[role],
            base or "header",
        )


def _take(values: np.ndarray, order: np.ndarray) -> np.ndarray:
    """`values[order]`, without the copy when `order` keeps every row in place.

    The decoded columns are dropped after assembly, so the JointLog may hold them as they are.
    """
    n = len(values)
    if len(order) == n and (n == 0 or (order[0] == 0 and order[-1] == n - 1 and bool(
            (np.diff(order) == 1).all()))):
        return values
    return values[order]


def _int64(values: np.ndarray) -> np.ndarray:
    """A new int64 array of integer values; float padding (NaN) becomes 0, as `nan_to_num`."""
    if values.dtype.kind == "f":
        return np.nan_to_num(values.astype(np.float64)).astype(np.int64)
    return values.astype(np.int64)


def _per_joint(values: np.ndarray, width: int, what: str, topic: str) -> np.ndarray:
    if values.ndim != 2 or values.shape[1] != width:
        raise LogFormatError(
            f"{topic}: {what} has {values.shape[1] if values.ndim == 2 else 1} values per"
            f" message; expected {width} (one per joint, leg-major)"
        )
    return values.astype(np.float64, copy=False)  # the decoded column is dropped after


def _local_plan(asm: _Assembler, d: TopicData, n_legs: int) -> dict[str, np.ndarray]:
    """The plans as logged (mboreplay.plan.PlanMessages fields), ns from the log start.

    A state stamp of 0 (unset) ends a plan's states (padding of a shorter plan); an unset
    state_timestamp is the message's own stamp.
    """
    msg_ns, _ = asm.stamps("contact_plan_local")
    order = np.argsort(msg_ns, kind="stable")
    # The plan's state columns are the largest of a log: each decoded column is dropped as
    # soon as it is used, and the stamps become the offsets in place.
    stamps = _int64(d.fields.pop("state_sec"))
    stamps *= 1_000_000_000
    nsec = d.fields.pop("state_nsec")
    stamps += nsec if nsec.dtype.kind in "iu" else _int64(nsec)
    del nsec
    stamps = _take(stamps, order)
    n_states = np.maximum(np.argmin(np.column_stack([stamps != 0, np.zeros(len(stamps), bool)]),
                                    axis=1), 1)
    plan_ns = (d.fields["plan_sec"].astype(np.int64) * 1_000_000_000
               + d.fields["plan_nsec"].astype(np.int64))[order]
    plan_ns = np.where(plan_ns == 0, msg_ns[order], plan_ns)
    width = stamps.shape[1]
    offsets = stamps
    offsets -= stamps[:, :1].copy()
    past = np.arange(width)[None, :] >= n_states[:, None]
    np.copyto(offsets, np.take_along_axis(offsets, (n_states - 1)[:, None], axis=1), where=past)
    del past
    contact = _take(d.fields.pop("contact"), order)[:, : width * n_legs].reshape(
        len(order), width, n_legs)
    return {
        "arrival_ns": msg_ns[order] - asm.start_ns,
        "state_ns": plan_ns - asm.start_ns,
        "offsets_ns": offsets,
        "n_states": n_states,
        "contact": contact.astype(bool, copy=False),
    }


def build(
    path: Path,
    source: Source,
    profile: Profile,
    roles: list[Role],
    data: dict[str, TopicData],
    counters: dict[str, TopicCount],
) -> JointLog:
    """Assemble a JointLog from decoded topics."""
    asm = _Assembler(path, data, roles)
    ns, names, q, qd, tau, base, _ = asm.joints()
    order, warn = timing.order_and_dedupe(ns, asm.topic_of["joints"])
    asm.warnings += warn
    ok, warn = timing.finite_rows([_take(q, order), _take(qd, order), _take(tau, order)],
                                  asm.topic_of["joints"])
    asm.warnings += warn
    order = order[ok]
    if len(order) == 0:
        raise LogFormatError(f"{path}: {asm.topic_of['joints']} has no usable samples")
    ns = ns[order]
    asm.start_ns = int(ns[0])
    t = (ns - asm.start_ns) * 1e-9
    gaps, warn = find_gaps(t, asm.topic_of["joints"])
    asm.warnings += warn
    gaps = _with_holes(gaps, source, asm)
    legs = legs_of(names) if profile.base == "quad-sdk" else {}
    leg_names = tuple(legs) or LEGS
    streams: dict[str, Stream] = {}
    joints_d = data["joints"]
    body_keys = ("position", "orientation", "linear", "angular")
    if "body.position" in joints_d.fields:
        body = {k: _take(joints_d.fields[f"body.{k}"], order) for k in body_keys}
        streams["body"] = Stream(t.copy(), body, (), asm.topic_of["joints"], base)
    if "body" in data and len(data["body"]):
        d = data["body"]
        streams["body"] = asm.stream("body", {k: d.fields[f"body.{k}"] for k in body_keys}, ())
    for role in ("contact_plan", "contact_measured"):
        if role in data and len(data[role]):
            c = data[role].fields["contact"].astype(bool, copy=False)
            streams[role] = asm.stream(role, {"contact": c}, leg_names[: c.shape[1]])
    if "contact_plan" in streams and len(data.get("contact_plan_local", ())):
        # kept for comparison; the planned contact is the local plan's (below)
        streams["contact_grfs"] = streams.pop("contact_plan")
    if "contact_plan_local" in data and len(data["contact_plan_local"]):
        d = data["contact_plan_local"]
        n_legs = d.fields["legs"].shape[1] if d.fields["legs"].ndim == 2 else 4
        fields = _local_plan(asm, d, n_legs)
        legs_of_plan = leg_names[:n_legs]
        plans = PlanMessages(**fields, legs=legs_of_plan)
        topic = asm.topic_of["contact_plan_local"]
        streams["local_plan"] = Stream(
            fields["arrival_ns"] * 1e-9,
            {k: v for k, v in fields.items() if k != "arrival_ns"},
            legs_of_plan, topic, "header",
        )
        # the robot reads planned contact from the plan (DOMAIN §3a), not control/grfs
        change_ns, flags = plans.contact_changes()
        streams["contact_plan"] = Stream(change_ns * 1e-9, {"contact": flags}, legs_of_plan,
                                         topic, "header")
    elif "contact_plan" in streams:
        asm.warnings.append(
            f"{asm.topic_of['contact_plan']}: planned contact from control/grfs (the log has no"
            " local_plan, which the robot's estimator and swing controller read)"
        )
    if "toe_forces_logged" in data and len(data["toe_forces_logged"]):
        d = data["toe_forces_logged"]
        force = d.fields["force"].astype(np.float64, copy=False)
        n_legs = force.shape[1] // 3 if force.ndim == 2 else 0
        axes = tuple(f"{leg}.{a}" for leg in leg_names[:n_legs] for a in "xyz")
        if n_legs and force.shape[1] == 3 * n_legs:
            streams["toe_forces_logged"] = asm.stream("toe_forces_logged", {"force": force}, axes)
    if "observer_logged" in data and len(data["observer_logged"]):
        d = data["observer_logged"]
        tau_obs = _per_joint(
            d.fields["tau"], len(names), "joint_torques", asm.topic_of["observer_logged"]
        )
        streams["observer_logged"] = asm.stream("observer_logged", {"tau": tau_obs}, names)
    if "command" in data and len(data["command"]):
        d = data["command"]
        cmd = {
            f: _per_joint(d.fields[f], len(names), f, asm.topic_of["command"])
            for f in COMMAND_FIELDS
        }
        streams["command"] = asm.stream("command", cmd, names)
    for key in ("truth_tau_ext", "truth_tau_ground"):
        if key in data and len(data[key]):
            d = data[key]
            sets, codes = d.strings["names"]
            truth = asm._by_name(d.fields["tau"], sets, codes, names, asm.topic_of[key], "effort")
            streams[key] = asm.stream(key, {"tau": truth}, names)
    if "truth_contact" in data and len(data["truth_contact"]):
        d = data["truth_contact"]
        c = d.fields["contact"].astype(bool, copy=False)
        fields = {"contact": c}
        if d.fields["force"].shape[1] == 3 * c.shape[1]:
            fields["force"] = d.fields["force"].reshape(len(c), c.shape[1], 3)
        streams["truth_contact"] = asm.stream("truth_contact", fields, leg_names[: c.shape[1]])
    if "mode" in data and len(data["mode"]):
        d = data["mode"]
        streams["mode"] = asm.stream("mode", {"mode": d.fields["mode"].reshape(-1, 1)}, ("mode",))
    truth_params: Any = None
    if "truth_params" in data and len(data["truth_params"]):
        values, codes = data["truth_params"].strings["text"]
        text = values[int(codes[-1])][0] if values and values[int(codes[-1])] else ""
        try:
            truth_params = json.loads(text)
        except json.JSONDecodeError:
            truth_params = text
    topics = []
    for name, info in source.topics.items():
        seen = counters.get(name, TopicCount())
        topics.append(
            {"name": name, "type": info.msgtype, "count": seen.count, "rate_hz": seen.rate_hz}
        )
    fallback = sum(d.fallback_messages for d in data.values())
    meta = LogMeta(
        format=source.format,
        definitions=source.definitions,
        topics=topics,
        time_base=base,
        gaps=gaps,
        legs=legs,
        sources={k: v.source for k, v in streams.items()} | {"joints": asm.topic_of["joints"]},
        decoded_by_rosbags=fallback,
        partial=dict(source.partial) if source.partial else None,
        warnings=asm.warnings,
        truth_params=truth_params,
    )
    if source.partial:
        meta.warnings.append(
            f"the log is cut off at byte {source.partial['offset']}: read the"
            f" {source.partial['messages_read']} whole messages before it"
        )
    return JointLog(t, asm.start_ns, tuple(names), _take(q, order), _take(qd, order),
                    _take(tau, order), streams, meta)


def _with_holes(gaps: list[tuple[float, float]], source: Source,
                _asm: _Assembler) -> list[tuple[float, float]]:
    """The gaps, with the spans of the damaged parts the reader skipped (each warned about).

    Times are s from the first joint sample; a hole the gap rule already found is not added
    twice. The observer never integrates across either.
    """
    out = list(gaps)
    for repair in source.repairs:
        _asm.warnings.append(repair["text"])
        if repair["start_ns"] is None or repair["end_ns"] is None:
            continue
        a = (repair["start_ns"] - _asm.start_ns) * 1e-9
        b = (repair["end_ns"] - _asm.start_ns) * 1e-9
        if not any(lo <= b and a <= hi for lo, hi in out):
            out.append((a, b))
    return sorted(out)


def read_container(
    path: Path,
    profile: Profile | None,
    *,
    allow_partial: bool = False,
    msg_dirs: Iterable[Path] = (),
    distro: str | None = None,
    progress: Progress | None = None,
    strict: bool = False,
    fast_path: bool = True,
    digest: InlineDigest | None = None,
) -> tuple[JointLog, Profile]:
    """Ingest a ROS 1 bag, rosbag2 directory or MCAP file.

    `strict`: a log with damaged parts that reading skipped is an error, not a warning.
    `fast_path`: decode straight from the container's bytes where `direct` knows the
    container (the result is the same; False forces the general path, for comparison).
    `digest`: fed the file's bytes where the fast path maps them (see `cache.InlineDigest`).
    """
    source = open_source(path, allow_partial=allow_partial, msg_dirs=msg_dirs, distro=distro,
                         own_index=fast_path)
    refuse_undecodable(source)
    chosen, roles = choose(profile, source.topics, source.store, path)
    missing = [r for r in roles if r.msgtype not in source.store.fielddefs]
    if missing:
        r = missing[0]
        raise ProfileError(
            f"{path}: no definition for {r.msgtype} (topic {r.topic}): the log embeds none and no"
            " standard or --msg-dir type matches"
        )
    direct = scan_direct(source, roles, digest) if fast_path else None
    if direct is not None:
        data, counters = direct
        source.close()
        if progress is not None:
            done = sum(c.count for c in counters.values())
            progress(done, done)
    else:
        data, counters = scan(source, roles, progress)
    if strict:
        source.refuse_repairs()
    log = build(path, source, chosen, roles, data, counters)
    log.meta.profile = chosen.name
    return log, chosen

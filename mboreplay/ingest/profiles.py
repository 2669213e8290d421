"""Profiles: where each JointLog field lives in a given kind of log.

Built in: `quad-sdk` (any namespace, both BodyForceEstimate schemas), `joint-state`
(sensor_msgs/JointState plus optional contact topics) and `csv`. A TOML file can define one,
based on a built-in with its topics or columns named explicitly.
"""

from __future__ import annotations

import hashlib
import json
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mboreplay.errors import ProfileError
from mboreplay.ingest.columnar import FieldSpec
from mboreplay.quadsdk import COMMAND_FIELDS, TOPICS

if TYPE_CHECKING:
    from rosbags.typesys.store import Typestore

    from mboreplay.ingest.source import TopicInfo

BUILTIN = ("quad-sdk", "joint-state", "csv")
ROBOT_STATE = "quad_msgs/msg/RobotState"
JOINT_STATE = "sensor_msgs/msg/JointState"
GRF_ARRAY = "quad_msgs/msg/GRFArray"
ROBOT_PLAN = "quad_msgs/msg/RobotPlan"
LEG_COMMANDS = "quad_msgs/msg/LegCommandArray"
BODY_FORCE = "quad_msgs/msg/BodyForceEstimate"
CONTACT_ARRAYS = (
    "std_msgs/msg/UInt8MultiArray",
    "std_msgs/msg/Int8MultiArray",
    "std_msgs/msg/ByteMultiArray",
    "std_msgs/msg/Int32MultiArray",
)
_STAMP = (FieldSpec("sec", "header.stamp.sec"), FieldSpec("nsec", "header.stamp.nanosec"))


@dataclass
class Profile:
    """A built-in profile, or one from a TOML file (`base` names the built-in it extends)."""

    name: str
    base: str
    options: dict[str, Any] = field(default_factory=dict)
    path: Path | None = None

    @property
    def fingerprint(self) -> str:
        """Identifies the profile and its options, for cache keys."""
        text = json.dumps({"base": self.base, "options": self.options}, sort_keys=True)
        return f"{self.name}-{hashlib.sha256(text.encode()).hexdigest()[:12]}"


def shipped_profiles() -> dict[str, Path]:
    """TOML profiles packaged with mboreplay (`mboreplay/profiles/`), by name."""
    root = Path(str(resources.files("mboreplay") / "profiles"))
    return {p.stem: p for p in sorted(root.glob("*.toml"))}


def load_profile(spec: str | Path) -> Profile:
    """A built-in profile by name, a shipped TOML profile by name, or a TOML profile file."""
    text = str(spec)
    if text in BUILTIN:
        return Profile(text, text)
    shipped = shipped_profiles()
    path = shipped.get(text, Path(text))
    if path.suffix != ".toml":
        names = ", ".join([*BUILTIN, *shipped])
        raise ProfileError(f"unknown profile {text!r}: use one of {names} or a .toml file")
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ProfileError(f"{path}: profile file not found") from None
    except tomllib.TOMLDecodeError as err:
        raise ProfileError(f"{path}: invalid TOML ({err})") from None
    head = data.get("profile", {})
    base = head.get("base", "csv" if "csv" in data else "joint-state")
    if base not in BUILTIN:
        raise ProfileError(
            f"{path}: profile.base is {base!r}; expected one of {', '.join(BUILTIN)}"
        )
    options = {k: v for k, v in data.items() if k != "profile"}
    options.update({k: v for k, v in head.items() if k not in ("base", "name")})
    return Profile(head.get("name", path.stem), base, options, path)


def _header_names(path: Path) -> set[str]:
    """The first line of a text table, split on its delimiter (empty when unreadable)."""
    try:
        with path.open(encoding="utf-8-sig") as f:
            line = f.readline(65536)
    except (OSError, UnicodeDecodeError):
        return set()
    delimiter = max(",;\t", key=line.count)
    return {c.strip() for c in line.split(delimiter)}


def _profile_fits(profile: Profile, path: Path, header: set[str]) -> bool:
    """Whether `path` has every file or column that a csv-based profile names."""
    opts = profile.options.get("csv", {})
    if opts.get("layout") == "files":
        files = opts.get("files", {})
        return path.is_dir() and bool(files) and all(
            (path / str(f)).is_file() for f in files.values())
    joints = opts.get("joints") or {}
    if not path.is_file() or not opts.get("header", True) or not joints:
        return False
    wanted = {str(opts.get("time", "time"))} | {
        str(v) for spec in joints.values() for k, v in spec.items() if k in
        ("position", "velocity", "effort")}
    return wanted <= header


def guess_shipped_profile(path: Path) -> Profile | None:
    """The one shipped profile whose files (a directory) or columns (a CSV header) `path` has.

    None when none fits, or more than one does (the layout is ambiguous): the reader's own
    detection then applies, and its error names `shipped_profiles()`.
    """
    if path.is_dir() and (path / "metadata.yaml").is_file():
        return None
    header = _header_names(path) if path.is_file() and path.suffix.lower() in (
        ".csv", ".txt", ".tsv") else set()
    if path.is_file() and not header:
        return None
    fits = [p for p in (load_profile(f) for f in shipped_profiles().values())
            if p.base == "csv" and _profile_fits(p, path, header)]
    return fits[0] if len(fits) == 1 else None


@dataclass
class Role:
    """One topic to decode and what it becomes."""

    role: str
    topic: str
    msgtype: str
    specs: tuple[FieldSpec, ...]


def _fields(store: Typestore, msgtype: str) -> dict[str, Any]:
    return dict(store.fielddefs.get(msgtype, ([], []))[1])


def _stamped(store: Typestore, msgtype: str, specs: tuple[FieldSpec, ...]) -> tuple[FieldSpec, ...]:
    return (_STAMP + specs) if "header" in _fields(store, msgtype) else specs


def _joint_specs(prefix: str) -> tuple[FieldSpec, ...]:
    return (
        FieldSpec("names", f"{prefix}name.*", "str"),
        FieldSpec("position", f"{prefix}position"),
        FieldSpec("velocity", f"{prefix}velocity"),
        FieldSpec("effort", f"{prefix}effort"),
    )


def _role(store: Typestore, role: str, topic: TopicInfo, specs: tuple[FieldSpec, ...]) -> Role:
    return Role(role, topic.name, topic.msgtype, _stamped(store, topic.msgtype, specs))


def _find(
    topics: dict[str, TopicInfo], ns: str, suffix: str, types: tuple[str, ...]
) -> TopicInfo | None:
    for name, info in topics.items():
        if info.msgtype not in types:
            continue
        if ns and name == f"{ns}/{suffix}":
            return info
        if not ns and (name == f"/{suffix}" or name.endswith(f"/{suffix}")):
            return info
    return None


def _namespaces(topics: dict[str, TopicInfo]) -> list[str]:
    found = []
    for name, info in topics.items():
        for suffix, types in (
            ("state/ground_truth", (ROBOT_STATE,)),
            ("state/joints", (JOINT_STATE,)),
        ):
            if info.msgtype in types and name.endswith("/" + suffix):
                ns = name[: -len(suffix) - 1]
                if ns not in found:
                    found.append(ns)
    return found


def plan_quad_sdk(
    profile: Profile, topics: dict[str, TopicInfo], store: Typestore
) -> tuple[list[Role], str]:
    """The topics of a Quad-SDK log, or ([], why not)."""
    opts = profile.options
    spaces = [opts["namespace"].rstrip("/")] if "namespace" in opts else _namespaces(topics)
    if not spaces:
        return [], (
            f"no .../{TOPICS['ground_truth']} ({ROBOT_STATE}) or"
            f" .../{TOPICS['joints']} ({JOINT_STATE}) topic"
        )
    ns = spaces[0]
    roles: list[Role] = []
    gt = _find(topics, ns, TOPICS["ground_truth"], (ROBOT_STATE,))
    js = _find(topics, ns, TOPICS["joints"], (JOINT_STATE,))
    est = _find(topics, ns, TOPICS["estimate"], (ROBOT_STATE,))
    body_specs = (
        FieldSpec("body.position", "body.pose.position.*"),
        FieldSpec("body.orientation", "body.pose.orientation.*"),
        FieldSpec("body.linear", "body.twist.linear.*"),
        FieldSpec("body.angular", "body.twist.angular.*"),
    )
    if gt is not None:
        roles.append(_role(store, "joints", gt, _joint_specs("joints.") + body_specs))
    elif js is not None:
        roles.append(_role(store, "joints", js, _joint_specs("")))
        if est is not None:
            roles.append(_role(store, "body", est, body_specs))
    else:
        return [], f"no {ns}/{TOPICS['ground_truth']} or {ns}/{TOPICS['joints']} topic"
    grfs = _find(topics, ns, TOPICS["control_grfs"], (GRF_ARRAY,))
    plan = _find(topics, ns, TOPICS["local_plan"], (ROBOT_PLAN,))
    if grfs is not None:
        roles.append(_role(store, "contact_plan", grfs, (FieldSpec("contact", "contact_states"),)))
    if plan is not None:
        roles.append(
            _role(
                store,
                "contact_plan_local",
                plan,
                (
                    FieldSpec("plan_sec", "state_timestamp.sec"),
                    FieldSpec("plan_nsec", "state_timestamp.nanosec"),
                    FieldSpec("state_sec", "states.*.header.stamp.sec"),
                    FieldSpec("state_nsec", "states.*.header.stamp.nanosec"),
                    FieldSpec("contact", "states.*.feet.feet.*.contact"),
                    FieldSpec("legs", "states.0.feet.feet.*.contact"),
                ),
            )
        )
    measured = _find(topics, ns, TOPICS["state_grfs"], (GRF_ARRAY,))
    if measured is not None:
        roles.append(
            _role(store, "contact_measured", measured, (FieldSpec("contact", "contact_states"),))
        )
    force = _find(topics, ns, TOPICS["body_force"], (BODY_FORCE,))
    if force is not None:
        legacy = "body_wrenches" in _fields(store, force.msgtype)
        pattern = "body_wrenches.*.torque.*" if legacy else "joint_torques"
        roles.append(_role(store, "observer_logged", force, (FieldSpec("tau", pattern),)))
    toe = _find(topics, ns, TOPICS["toe_forces"], (GRF_ARRAY,))
    if toe is not None:
        roles.append(_role(store, "toe_forces_logged", toe, (FieldSpec("force", "vectors.*.*"),)))
    cmd = _find(topics, ns, TOPICS["joint_command"], (LEG_COMMANDS,))
    if cmd is not None:
        roles.append(
            _role(
                store,
                "command",
                cmd,
                tuple(FieldSpec(f, f"leg_commands.*.motor_commands.*.{f}") for f in COMMAND_FIELDS),
            )
        )
    for key in ("truth_tau_ext", "truth_tau_ground"):
        truth = _find(topics, ns, TOPICS[key], (JOINT_STATE,))
        if truth is not None:
            roles.append(
                _role(
                    store,
                    key,
                    truth,
                    (FieldSpec("names", "name.*", "str"), FieldSpec("tau", "effort")),
                )
            )
    tc = _find(topics, ns, TOPICS["truth_contact"], (GRF_ARRAY,))
    if tc is not None:
        roles.append(
            _role(
                store,
                "truth_contact",
                tc,
                (FieldSpec("contact", "contact_states"), FieldSpec("force", "vectors.*.*")),
            )
        )
    mode = _find(topics, ns, TOPICS["mode"], ("std_msgs/msg/UInt8",))
    if mode is not None:
        roles.append(_role(store, "mode", mode, (FieldSpec("mode", "data"),)))
    params = _find(topics, ns, TOPICS["truth_params"], ("std_msgs/msg/String",))
    if params is not None:
        roles.append(_role(store, "truth_params", params, (FieldSpec("text", "data", "str"),)))
    return roles, ""


def plan_joint_state(
    profile: Profile, topics: dict[str, TopicInfo], store: Typestore
) -> tuple[list[Role], str]:
    """A sensor_msgs/JointState log, or ([], why not)."""
    opts = profile.options.get("topics", {})
    named = opts.get("joints")
    if named:
        if named not in topics:
            return [], f"the profile's joints topic {named} is not in the log"
        js = topics[named]
    else:
        candidates = [t for t in topics.values() if t.msgtype == JOINT_STATE]
        if not candidates:
            return [], f"no {JOINT_STATE} topic"
        candidates.sort(key=lambda t: (("joint_states" not in t.name), -(t.count or 0)))
        js = candidates[0]
    roles = [_role(store, "joints", js, _joint_specs(""))]
    for role in ("contact_plan", "contact_measured"):
        name = opts.get(role)
        info = topics.get(name) if name else None
        if info is None and not name and role == "contact_measured":
            info = next(
                (
                    t
                    for t in topics.values()
                    if "contact" in t.name and t.msgtype in (*CONTACT_ARRAYS, GRF_ARRAY)
                ),
                None,
            )
        if info is None:
            continue
        pattern = "contact_states" if info.msgtype == GRF_ARRAY else "data"
        roles.append(_role(store, role, info, (FieldSpec("contact", pattern),)))
    return roles, ""


PLANNERS = {"quad-sdk": plan_quad_sdk, "joint-state": plan_joint_state}


def choose(
    profile: Profile | None, topics: dict[str, TopicInfo], store: Typestore, path: Path
) -> tuple[Profile, list[Role]]:
    """The given profile's plan, or the first built-in that fits; else a ProfileError."""
    tried = [profile] if profile else [Profile(n, n) for n in ("quad-sdk", "joint-state")]
    reasons = []
    for p in tried:
        if p.base == "csv":
            reasons.append(f"{p.name}: a CSV profile cannot read a bag")
            continue
        roles, why = PLANNERS[p.base](p, topics, store)
        if roles:
            return p, roles
        reasons.append(f"{p.name}: {why}")
    listing = ", ".join(f"{t.name} ({t.msgtype})" for t in topics.values()) or "no topics"
    raise ProfileError(
        f"{path}: no joint data; profiles tried: {'; '.join(reasons)}. The log has: {listing}"
    )

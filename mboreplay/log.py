"""JointLog: the one canonical, columnar record that every stage after ingestion reads.

Joint samples share one time vector `t` (float seconds from `start_ns`). Everything else lives
in named streams at their own rates, on the same time origin. SI units throughout; joint values
in the log's own sign convention.
"""

from __future__ import annotations

import copy
import json
import zipfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from mboreplay.atomic import write_atomically
from mboreplay.errors import LogFormatError, ProfileError

#: Streams a profile may fill, and what their columns are.
STREAM_NAMES: tuple[str, ...] = (
    "contact_plan",  # per leg, bool: planned contact (local_plan as the robot reads it, DOMAIN
    # §3a; control/grfs when a log has no plan)
    "contact_grfs",  # per leg, bool: control/grfs' contact_states, when the log also has a plan
    "local_plan",  # per plan: state_ns, offsets_ns, n_states, contact (mboreplay.plan)
    "contact_measured",  # per leg, bool
    "observer_logged",  # per joint: the robot's own observer output, in its sign convention
    "toe_forces_logged",  # per leg and axis (FL.x, FL.y, …): the robot's toe forces, N
    "command",  # per joint: kp, kd, pos_setpoint, vel_setpoint, torque_ff
    "body",  # position (3), orientation (4, x y z w), linear (3), angular (3)
    "truth_tau_ext",  # per joint: simulator truth of the external (obstacle) joint torque, Nm
    "truth_tau_ground",  # per joint: simulator truth of the floor's joint torque, Nm
    "truth_contact",  # per leg, bool (and force, N, where recorded)
    "mode",  # control mode (Quad-SDK control/mode)
)
_FORMAT_VERSION = 1


@dataclass
class LogMeta:
    """Provenance of a JointLog: where it came from, how it was read, what was repaired.

    `topics` lists each container topic as {name, type, count, rate_hz}; `sources` names the
    topic (or file) behind each stream; `gaps` are (last sample before, first after) in s;
    `partial` describes a cut-off file read with --allow-partial; `truth_params` is the
    simulator's recorded truth (parsed JSON, or the raw text), None on real logs.
    """

    path: str | None = None
    format: str | None = None
    profile: str | None = None
    content_hash: str | None = None  # `mboreplay.cache.content_hash`: xxh3-128:<hex>
    cache: str | None = None  # "hit", "miss", or None when the cache was not used
    definitions: str | None = None  # "embedded", "fallback" or "mixed" message definitions
    topics: list[dict[str, Any]] = field(default_factory=list)
    time_base: str | None = None  # "header" or "log"
    gaps: list[tuple[float, float]] = field(default_factory=list)
    legs: dict[str, list[str]] = field(default_factory=dict)
    sources: dict[str, str] = field(default_factory=dict)
    decoded_by_rosbags: int = 0  # messages whose layout the batch decoder handed to rosbags
    partial: dict[str, Any] | None = None
    warnings: list[str] = field(default_factory=list)
    truth_params: Any = None
    #: What the log lacks and was not filled in with data ("effort of joint_1 (column
    #: 'joint_1.effort')"); `JointLog.require_effort` refuses such a log.
    missing_effort: list[str] = field(default_factory=list)

    @property
    def written_by(self) -> dict[str, str] | None:
        """The software a bench log records as having written it, or None.

        Its truth parameters' `software`: the mboreplay, Python, mujoco and numpy versions.
        """
        params = self.truth_params
        made = params.get("software") if isinstance(params, dict) else None
        return dict(made) if isinstance(made, dict) else None

    def to_dict(self) -> dict[str, Any]:
        """Plain data for JSON (the order of the fields)."""
        return {f.name: copy.deepcopy(getattr(self, f.name)) for f in fields(self)}

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> LogMeta:
        """The record `to_dict` wrote; unknown keys are a LogFormatError."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise LogFormatError(f"log meta has unknown keys {unknown}")
        meta = cls(**copy.deepcopy(dict(data)))
        meta.gaps = [(float(a), float(b)) for a, b in meta.gaps]
        return meta

    def copy(self) -> LogMeta:
        """A deep copy, so that a derived log never shares its lists with the original."""
        return LogMeta.from_dict(self.to_dict())


@dataclass
class Stream:
    """Samples at their own rate: `t` (M,) seconds from the log start, and named arrays.

    Each array in `fields` has M rows; its second axis, where it has one, follows `columns`
    (leg or joint names).
    """

    t: np.ndarray
    fields: dict[str, np.ndarray]
    columns: tuple[str, ...] = ()
    source: str = ""
    time_base: str = "header"

    def __len__(self) -> int:
        return len(self.t)

    @property
    def rate_hz(self) -> float:
        """Mean sample rate over the stream's span (0 for fewer than two samples)."""
        return mean_rate_hz(self.t)

    def column(self, name: str, field_name: str) -> np.ndarray:
        """One column of one field, by leg or joint name."""
        return self.fields[field_name][:, self.columns.index(name)]


def mean_rate_hz(t: np.ndarray) -> float:
    """(N - 1) / span, the mean rate of a time vector in seconds."""
    if len(t) < 2 or t[-1] <= t[0]:
        return 0.0
    return float((len(t) - 1) / (t[-1] - t[0]))


@dataclass
class JointLog:
    """Joint positions, velocities and efforts (N × joints), streams and provenance."""

    t: np.ndarray
    start_ns: int
    joints: tuple[str, ...]
    q: np.ndarray
    qd: np.ndarray
    tau: np.ndarray
    streams: dict[str, Stream] = field(default_factory=dict)
    meta: LogMeta = field(default_factory=LogMeta)

    def __post_init__(self) -> None:
        n, j = len(self.t), len(self.joints)
        for name in ("q", "qd", "tau"):
            arr = getattr(self, name)
            if arr.shape != (n, j):
                raise ValueError(f"JointLog.{name} has shape {arr.shape}, expected {(n, j)}")

    def __len__(self) -> int:
        return len(self.t)

    @property
    def duration_s(self) -> float:
        """Span of the joint samples."""
        return float(self.t[-1] - self.t[0]) if len(self.t) else 0.0

    @property
    def rate_hz(self) -> float:
        """Mean joint sample rate."""
        return mean_rate_hz(self.t)

    def require_effort(self, command: str) -> None:
        """Refuse a log whose efforts are not in the file (zeros would be analysed as data)."""
        if self.meta.missing_effort:
            shown = ", ".join(self.meta.missing_effort[:3]) + (
                " …" if len(self.meta.missing_effort) > 3 else "")
            raise ProfileError(
                f"{self.meta.path or 'log'}: {command} needs joint efforts; profile"
                f" {self.meta.profile} found none for {shown}")

    def joint_index(self, name: str) -> int:
        """Column of a joint, by name."""
        return self.joints.index(name)

    def stream(self, name: str) -> Stream | None:
        """A stream by name, or None when the log has none."""
        return self.streams.get(name)

    def slice(self, t0: float, t1: float) -> JointLog:
        """The joint samples with t0 ≤ t < t1 (s from the log start), and the streams around them.

        Each stream keeps its samples within 1 s either side, so that a value held from before
        t0 (a contact flag, a plan) is still known. The meta is copied, not shared.
        """
        keep = (self.t >= t0) & (self.t < t1)
        streams = {}
        for name, s in self.streams.items():
            k = (s.t >= t0 - 1.0) & (s.t < t1 + 1.0)
            streams[name] = replace(s, t=s.t[k], fields={f: a[k] for f, a in s.fields.items()})
        return JointLog(self.t[keep], self.start_ns, self.joints, self.q[keep], self.qd[keep],
                        self.tau[keep], streams, self.meta.copy())

    def summary(
        self, legs: Mapping[str, Sequence[str]] | None = None, warnings: Sequence[str] = ()
    ) -> dict[str, Any]:
        """The stable JSON record of `mboreplay info`: source, topics, joints, legs, streams.

        `legs` (leg → joints, from a robot model) replaces the legs the log's meta records;
        `warnings` (a model's, say) follow the log's own. `written_by` is the software a bench
        log records as having written it (None when it records none). The log is not modified.
        """
        meta = self.meta
        return {
            "path": meta.path,
            "format": meta.format,
            "profile": meta.profile,
            "duration_s": round(self.duration_s, 6),
            "start_ns": int(self.start_ns),
            "topics": copy.deepcopy(meta.topics),
            "joints": list(self.joints),
            "legs": ({k: list(v) for k, v in legs.items()} if legs is not None
                     else copy.deepcopy(meta.legs)),
            "streams": {
                "joints": {"count": len(self), "rate_hz": round(self.rate_hz, 3)},
                **{
                    name: {"count": len(s), "rate_hz": round(s.rate_hz, 3)}
                    for name, s in self.streams.items()
                },
            },
            "time_base": meta.time_base,
            "written_by": meta.written_by,
            "warnings": [*meta.warnings, *warnings],
        }

    # --- persistence --------------------------------------------------------------------

    def save(self, path: str | Path) -> Path:
        """Write an NPZ file atomically (a temporary file, then a rename)."""
        path = Path(path)
        arrays: dict[str, np.ndarray] = {
            "t": self.t,
            "q": self.q,
            "qd": self.qd,
            "tau": self.tau,
        }
        header: dict[str, Any] = {
            "version": _FORMAT_VERSION,
            "start_ns": int(self.start_ns),
            "joints": list(self.joints),
            "meta": self.meta.to_dict(),
            "streams": {},
        }
        for name, s in self.streams.items():
            header["streams"][name] = {
                "columns": list(s.columns),
                "fields": list(s.fields),
                "source": s.source,
                "time_base": s.time_base,
            }
            arrays[f"stream.{name}.t"] = s.t
            for fname, arr in s.fields.items():
                arrays[f"stream.{name}.{fname}"] = arr
        arrays["header"] = np.frombuffer(json.dumps(header).encode(), dtype=np.uint8)

        def npz(tmp: Path) -> None:
            with tmp.open("wb") as f:
                np.savez(f, allow_pickle=False, **arrays)

        return write_atomically(path, npz)

    @classmethod
    def load(cls, path: str | Path) -> JointLog:
        """Read a file written by `save`."""
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as npz:
                header = json.loads(bytes(npz["header"]).decode())
                if header.get("version") != _FORMAT_VERSION:
                    raise LogFormatError(f"{path}: JointLog file version {header.get('version')}")
                streams = {}
                for name, info in header["streams"].items():
                    streams[name] = Stream(
                        t=npz[f"stream.{name}.t"],
                        fields={f: npz[f"stream.{name}.{f}"] for f in info["fields"]},
                        columns=tuple(info["columns"]),
                        source=info["source"],
                        time_base=info["time_base"],
                    )
                return cls(
                    t=npz["t"],
                    start_ns=int(header["start_ns"]),
                    joints=tuple(header["joints"]),
                    q=npz["q"],
                    qd=npz["qd"],
                    tau=npz["tau"],
                    streams=streams,
                    meta=LogMeta.from_dict(header["meta"]),
                )
        except (OSError, KeyError, ValueError, zipfile.BadZipFile, json.JSONDecodeError) as err:
            raise LogFormatError(f"{path}: not a readable JointLog file ({err})") from None

"""What identification can be asked to do: the options, checked before any work starts.

These are plain data with no heavy imports, so that a command line can reject a bad request
at once, before it reads a log or loads a solver.

Importing this module registers the `[identify]` section of mboreplay's configuration
(`CONFIG_DEFAULTS`, `CONFIG_CHECKS`; `IdentifyOptions.from_config` reads it back): mboreplay
does not import identification, identification tells it what it accepts.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from typing import Any

from identification.errors import IdentificationError
from mboreplay.config import (
    Check,
    MismatchError,
    check_bool,
    check_choice,
    check_number,
    register_section,
)
from mboreplay.errors import ConfigError

METHODS: tuple[str, ...] = ("ols", "lmi", "euclidean", "geometric")
#: "coulomb-viscous-offset" adds a constant torque per joint (a torque-sensor bias, or the
#: asymmetric part of Coulomb friction); it has no sign constraint.
FRICTION_MODELS = ("coulomb-viscous", "coulomb-viscous-offset", "none")
SOLVERS: tuple[str, ...] = ("CLARABEL", "SCS")
FILTER_KINDS = ("butter", "savgol")
VELOCITY_SOURCES = ("auto", "log", "diff")


@dataclass(frozen=True)
class FilterSpec:
    """How q, q̇, q̈ and τ are obtained from a log; recorded in the provenance.

    kind "butter": Butterworth low-pass of `order` at `cutoff_hz`, zero-phase (forwards and
    backwards, so the effective order doubles); derivatives by central differences of the
    band-limited signals. kind "savgol": Savitzky–Golay of `polyorder` over `window_s`, with
    its own derivatives. `velocity`: "log" filters the logged q̇, "diff" differentiates the
    filtered q, "auto" uses the log's q̇ unless it is all zero. `decimate_hz` is the rate
    kept after filtering (0 keeps every sample). `edge_s` is trimmed from each end of each
    segment (None: 3/cutoff for butter, where its edge transient has decayed below 1e-3 of
    q̈, and one window for savgol). A gap longer than
    `max_gap_factor` median periods splits a log into segments.
    """

    kind: str = "butter"
    cutoff_hz: float = 10.0
    order: int = 4
    window_s: float = 0.1
    polyorder: int = 4
    velocity: str = "auto"
    decimate_hz: float = 50.0
    edge_s: float | None = None
    max_gap_factor: float = 5.0

    def __post_init__(self) -> None:
        if self.kind not in FILTER_KINDS:
            raise ConfigError(f"filter kind {self.kind!r}; known: {', '.join(FILTER_KINDS)}")
        if self.velocity not in VELOCITY_SOURCES:
            raise ConfigError(
                f"velocity source {self.velocity!r}; known: {', '.join(VELOCITY_SOURCES)}"
            )
        if self.cutoff_hz <= 0 or self.window_s <= 0 or self.decimate_hz < 0:
            raise ConfigError("filter cutoff, window and decimation rate must be positive")

    @property
    def edge_trim_s(self) -> float:
        """Seconds trimmed from each segment end."""
        if self.edge_s is not None:
            return float(self.edge_s)
        return 3.0 / self.cutoff_hz if self.kind == "butter" else float(self.window_s)

    def to_dict(self) -> dict[str, Any]:
        """Plain data for the provenance."""
        return asdict(self)


COULOMB_COLUMNS = ("filtered", "sign")


@dataclass(frozen=True)
class IdentifyOptions:
    """What to identify, and how (see `identification.identify` for the sample selection).

    method: one of METHODS, or "all". friction: one of FRICTION_MODELS. armature: identify
    it (else the model's value is used). tie: one friction and armature per joint type
    across legs. gamma: fixed γ, or None for the discrepancy rule. holdout: the last
    fraction of each log kept for testing (each log is filtered whole, then split, with a
    guard of half the edge trim either side of the split). coulomb: "filtered" (sign(q̇)
    through the torque's filter) or "sign". v_min (rad/s): rows of slower joints are
    dropped. contact_margin_s (s; None: 1/cutoff). ellipsoids: bounding-ellipsoid
    constraints from the URDF's collision geometry. allow_inaccurate: accept a solver's
    "optimal_inaccurate" (with a warning) instead of failing.
    """

    method: str = "geometric"
    friction: str = "coulomb-viscous"
    armature: bool = True
    tie: bool = False
    gamma: float | None = None
    holdout: float = 0.0
    filter: FilterSpec = field(default_factory=FilterSpec)
    coulomb: str = "filtered"
    v_min: float = 0.05
    contact_margin_s: float | None = None
    ellipsoids: bool = False
    solver: str = "CLARABEL"
    allow_inaccurate: bool = False

    def __post_init__(self) -> None:
        if self.method not in (*METHODS, "all"):
            raise IdentificationError(f"method {self.method!r}; known: {', '.join(METHODS)}, all")
        if not 0.0 <= self.holdout < 1.0:
            raise IdentificationError(f"holdout {self.holdout:g}: expected 0 <= F < 1")
        if self.coulomb not in COULOMB_COLUMNS:
            raise IdentificationError(
                f"coulomb column {self.coulomb!r}; known: {', '.join(COULOMB_COLUMNS)}"
            )
        if self.gamma is not None and self.gamma < 0:
            raise IdentificationError(f"gamma {self.gamma:g}: expected γ >= 0")
        if self.friction not in FRICTION_MODELS:
            raise IdentificationError(
                f"friction model {self.friction!r}; known: {', '.join(FRICTION_MODELS)}"
            )
        if self.solver not in SOLVERS:
            raise IdentificationError(f"solver {self.solver!r}; known: {', '.join(SOLVERS)}")
        if self.v_min < 0:
            raise IdentificationError(f"v_min {self.v_min:g}: expected ≥ 0 rad/s")

    @property
    def methods(self) -> tuple[str, ...]:
        """The methods to run."""
        return METHODS if self.method == "all" else (self.method,)

    @classmethod
    def from_config(cls, section: Mapping[str, Any]) -> IdentifyOptions:
        """The options an `[identify]` section sets (flags already laid over it), checked."""
        spec = FilterSpec(
            kind=section["filter"],
            cutoff_hz=section["cutoff_hz"],
            window_s=section["window_s"],
            decimate_hz=section["decimate_hz"],
        )
        return cls(
            method=section["method"],
            friction=section["friction"],
            armature=section["armature"],
            tie=section["tie"],
            gamma=section["gamma"],
            holdout=section["holdout"],
            v_min=section["v_min"],
            ellipsoids=section["ellipsoids"],
            solver=section["solver"],
            allow_inaccurate=section["allow_inaccurate"],
            filter=spec,
        )

    def to_dict(self) -> dict[str, Any]:
        """Plain data for the provenance."""
        return {
            "method": self.method,
            "friction": self.friction,
            "armature": self.armature,
            "tie": self.tie,
            "gamma": self.gamma,
            "holdout": self.holdout,
            "filter": self.filter.to_dict(),
            "coulomb": self.coulomb,
            "v_min": self.v_min,
            "contact_margin_s": self.contact_margin_s,
            "ellipsoids": self.ellipsoids,
            "solver": self.solver,
        }


def _solver(value: Any) -> str:
    """A check for a solver name, in any case (as the --solver flag takes it)."""
    if not isinstance(value, str) or value.upper() not in SOLVERS:
        raise MismatchError(f"one of {', '.join(SOLVERS)}")
    return value.upper()


_DEFAULT = IdentifyOptions()
#: The `[identify]` keys and their defaults (those of IdentifyOptions), in display order.
CONFIG_DEFAULTS: dict[str, Any] = {
    "method": _DEFAULT.method,
    "gamma": _DEFAULT.gamma,  # None: the discrepancy rule
    "holdout": _DEFAULT.holdout,
    "friction": _DEFAULT.friction,
    "armature": _DEFAULT.armature,
    "tie": _DEFAULT.tie,
    "solver": _DEFAULT.solver,
    "ellipsoids": _DEFAULT.ellipsoids,
    "allow_inaccurate": _DEFAULT.allow_inaccurate,
    "v_min": _DEFAULT.v_min,
    "filter": _DEFAULT.filter.kind,
    "cutoff_hz": _DEFAULT.filter.cutoff_hz,
    "window_s": _DEFAULT.filter.window_s,
    "decimate_hz": _DEFAULT.filter.decimate_hz,
}
#: How each `[identify]` key's value is checked when a configuration file is read.
CONFIG_CHECKS: dict[str, Check] = {
    "method": check_choice((*METHODS, "all")),
    "gamma": check_number(0.0),
    "holdout": check_number(0.0, 1.0),
    "friction": check_choice(FRICTION_MODELS),
    "armature": check_bool,
    "tie": check_bool,
    "solver": _solver,
    "ellipsoids": check_bool,
    "allow_inaccurate": check_bool,
    "v_min": check_number(0.0),
    "filter": check_choice(FILTER_KINDS),
    "cutoff_hz": check_number(0.0, above=True),
    "window_s": check_number(0.0, above=True),
    "decimate_hz": check_number(0.0),
}
register_section("identify", CONFIG_DEFAULTS, CONFIG_CHECKS)

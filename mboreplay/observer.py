"""The momentum-based observer (DOMAIN.md §3), replayed offline over a whole log at once.

Per joint, in the observer's sign convention (q_obs = signs·q_log):

    p = M(q)·q̇,  β = G(q) − C(q, q̇)ᵀ·q̇,  τ = k·signs·effort + τ_f
    dp̂/dt = τ − β + r,  r = K_O·(p − p̂)

so r is a first-order low-pass (time constant 1/K_O) of τ_ext = ṗ − τ + β. Several reset
policies run in one pass over the data:
- `none`: p̂ is initialised once (and after every gap in the data);
- `swing`: p̂ = r = 0 for a window after each planned lift-off (30 ms), then integration resumes
  from p̂ = 0 at the first point after the window (the robot's re-zeroing);
- `match`: p̂ = p at each lift-off (the textbook re-initialisation: r = 0 at once).

Presets:
- `exact` (default): every joint sample; between resets the observer is a linear ODE, solved
  exactly for irregular dt with the input w = τ − β + K_O·p taken piecewise linear between
  samples; starts (and restarts after gaps) with p̂ = p. Friction from identified parameters.
- `quad-sdk`: the robot's estimator, tick by tick at 250 Hz on the latest joint sample:
  r_new = K_O·(p − p̂_old); p̂_new = p̂_old + (τ − β + r_old)/250; starts with p̂ = r = 0; its sign
  vector (+1, −1, +1), torque factor k and friction τ_f = f·sign(q̇) + v·q̇.

How it is vectorised: the recursion is linear, so for each chunk of data one reset-free response
y is computed once for all policies (a blocked closed form of first-order recursions: one for
the exact ODE, two modal ones for the fixed-step Euler scheme), and each reset adds the
homogeneous response that moves y's state onto the reset value, x = y + Φ(n − n_j)·(s_j −
s_y(n_j)) from the latest reset n_j (for the exact preset, all joints' resets of a chunk at
once, from a plan of them made before the first chunk). Nothing is integrated across a gap
(JointLog.meta["gaps"], or a step longer than 2.5 × the median): every policy restarts after
it, and the restarts are reported.

This module shares no code with the simulation bench's online estimator on purpose: their
agreement on bench logs is a test of both.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from mboreplay.errors import ConfigError, ObserverError
from mboreplay.phases import TOL_S, first_at_or_after, latest_at_or_before

if TYPE_CHECKING:
    from mboreplay.log import JointLog
    from mboreplay.phases import Phases
    from mboreplay.robot import RobotModel

POLICIES: tuple[str, ...] = ("none", "swing", "match")
PRESETS: tuple[str, ...] = ("exact", "quad-sdk")
GAP_FACTOR = 2.5  # a step longer than this many median periods is a gap
DEFAULT_GAIN = 25.0  # 1/s (DOMAIN.md §3)
DEFAULT_WINDOW_S = 0.030

#: Quad-SDK's estimator, per leg (abad, hip, knee), DOMAIN.md §1 and §3.
QUAD_SDK_RATE_HZ = 250.0
QUAD_SDK_SIGNS = (1.0, -1.0, 1.0)
QUAD_SDK_TORQUE_FACTOR = (0.546, 0.546, 1.092)
QUAD_SDK_FRICTION_F = (-0.1977, -0.2242, -0.4360)  # Nm, times sign(q̇), observer convention
QUAD_SDK_FRICTION_V = (0.0354, 0.0451, -0.0265)  # Nm·s/rad, times q̇, observer convention

_CHUNK = 8192  # grid points per chunk
_ROWS = 4  # joint rows per pass of the exact closed form (a 4 × 8192 block stays in cache)
_MAX_EXPONENT = 600.0  # largest K·Δt sum inside one block of the exact closed form (e^600 < 1e308)
_TINY_PHI = 1e-300  # the Euler homogeneous response is cut where it falls below this


def _aligned_empty(rows: int, cols: int, shift: int = 0) -> np.ndarray:
    """An uninitialised C-contiguous rows × cols float64 array, element `shift` on a cache line.

    numpy's large arrays start 16 bytes past a page, so that the vector loads of every pass
    straddle cache lines (as mboreplay.dynamics._aligned_empty, not imported here so that
    the observer does not load pinocchio until it runs).
    """
    raw = np.empty(rows * cols + 8)
    start = ((-raw.ctypes.data % 64) // 8 - shift) % 8
    return raw[start:start + rows * cols].reshape(rows, cols)


# ------------------------------------------------------------------------------ configuration
@dataclass(frozen=True)
class Friction:
    """Friction torque added to τ, per joint, observer convention: coulomb·sign(q̇) + viscous·q̇.

    Identified friction τ_f = −c·sign(q̇) − d·q̇ is coulomb = −c, viscous = −d (its form does not
    depend on the sign convention).
    """

    coulomb: np.ndarray  # Nm
    viscous: np.ndarray  # Nm·s/rad
    source: str = "none"

    @classmethod
    def zero(cls, n: int) -> Friction:
        """No friction compensation."""
        return cls(np.zeros(n), np.zeros(n), "none")

    def to_dict(self, joints: Sequence[str]) -> dict[str, Any]:
        """Plain data for JSON."""
        return {"source": self.source,
                "coulomb_nm": dict(zip(joints, self.coulomb.tolist(), strict=True)),
                "viscous_nms": dict(zip(joints, self.viscous.tolist(), strict=True))}


@dataclass(frozen=True)
class ObserverConfig:
    """Everything the replay needs; per-joint arrays follow `joints` (the log's order)."""

    preset: str
    joints: tuple[str, ...]
    gain: np.ndarray  # K_O, 1/s
    signs: np.ndarray  # observer q = signs · log q
    torque_factor: np.ndarray  # τ = torque_factor · signs · effort
    friction: Friction
    policies: tuple[str, ...] = POLICIES
    window_s: float = DEFAULT_WINDOW_S
    rate_hz: float | None = None  # None: every joint sample, exact discretisation

    def to_dict(self) -> dict[str, Any]:
        """Plain data for JSON."""
        per = {n: dict(zip(self.joints, getattr(self, n).tolist(), strict=True))
               for n in ("gain", "signs", "torque_factor")}
        return {"preset": self.preset, "policies": list(self.policies),
                "window_ms": self.window_s * 1e3, "rate_hz": self.rate_hz, **per,
                "friction": self.friction.to_dict(self.joints)}


def per_joint(value: Any, joints: Sequence[str], legs: Mapping[str, Sequence[str]],
              what: str) -> np.ndarray:
    """A per-joint array from a scalar or per-leg-joint, per-joint or by-name values.

    Per leg joint: one value per (abad, hip, knee), the same for every leg; per joint: in the
    log's joint order; by name: a mapping joint name → value.
    """
    n = len(joints)
    if isinstance(value, Mapping):
        unknown = [k for k in value if k not in joints]
        if unknown:
            raise ConfigError(f"{what}: unknown joints {unknown}; the log's: {list(joints)}")
        missing = [j for j in joints if j not in value]
        if missing:
            raise ConfigError(f"{what}: no value for joints {missing}")
        return np.array([float(value[j]) for j in joints])
    arr = np.atleast_1d(np.asarray(value, dtype=float))
    if arr.size == 1:
        return np.full(n, float(arr[0]))
    if arr.size == n:
        return arr.astype(float).copy()
    sizes = {len(v) for v in legs.values()}
    if legs and sizes == {arr.size} and sum(len(v) for v in legs.values()) == n:
        out = np.empty(n)
        for leg_joints in legs.values():
            for k, name in enumerate(leg_joints):
                out[list(joints).index(name)] = arr[k]
        return out
    per_leg = f" or {sizes.pop()} (one per leg joint)" if len(sizes) == 1 else ""
    raise ConfigError(f"{what}: {arr.size} values; give 1, {n} (one per joint){per_leg}")


def make_config(
    preset: str,
    joints: Sequence[str],
    legs: Mapping[str, Sequence[str]],
    *,
    gain: Any = None,
    signs: Any = None,
    torque_factor: Any = None,
    friction: Friction | None = None,
    policies: Sequence[str] | None = None,
    window_s: float | None = None,
    rate_hz: float | None = None,
    quad_sdk_signs: bool = False,
) -> ObserverConfig:
    """A preset's configuration, with any option overridden.

    `quad-sdk` defaults to Quad-SDK's gain, rate, signs, torque factor and friction; `exact`
    to gain 25, factor 1, no friction, every sample, and the Quad-SDK signs only when
    `quad_sdk_signs` (a Quad-SDK log), else +1.
    """
    joints = tuple(joints)
    if preset not in PRESETS:
        raise ConfigError(f"unknown preset {preset!r}; choose one of {', '.join(PRESETS)}")
    pols = tuple(policies) if policies is not None else POLICIES
    bad = [p for p in pols if p not in POLICIES]
    if bad or not pols:
        raise ConfigError(f"unknown reset policy {bad or pols}; choose from {', '.join(POLICIES)}")
    pols = tuple(dict.fromkeys(pols))
    three = bool(legs) and {len(v) for v in legs.values()} == {3}
    if preset == "quad-sdk":
        if not three:
            raise ConfigError("preset quad-sdk needs legs of 3 joints (abad, hip, knee); "
                              "use --preset exact for this robot")
        signs = QUAD_SDK_SIGNS if signs is None else signs
        torque_factor = QUAD_SDK_TORQUE_FACTOR if torque_factor is None else torque_factor
        if friction is None:
            friction = Friction(per_joint(QUAD_SDK_FRICTION_F, joints, legs, "friction"),
                                per_joint(QUAD_SDK_FRICTION_V, joints, legs, "friction"),
                                "quad-sdk")
        rate = QUAD_SDK_RATE_HZ if rate_hz is None else rate_hz
    else:
        if signs is None:
            signs = QUAD_SDK_SIGNS if (quad_sdk_signs and three) else 1.0
        torque_factor = 1.0 if torque_factor is None else torque_factor
        friction = friction or Friction.zero(len(joints))
        rate = rate_hz
    k = per_joint(DEFAULT_GAIN if gain is None else gain, joints, legs, "gain")
    if not np.all(k > 0):
        raise ConfigError(f"gain: K_O must be positive (1/s); got {k.tolist()}")
    s = per_joint(signs, joints, legs, "signs")
    if not np.all(np.abs(s) == 1.0):
        raise ConfigError(f"signs: each must be +1 or -1; got {s.tolist()}")
    w = DEFAULT_WINDOW_S if window_s is None else float(window_s)
    if w < 0:
        raise ConfigError(f"window: must be >= 0 ms; got {w * 1e3:g}")
    if rate is not None and rate <= 0:
        raise ConfigError(f"rate: must be positive (Hz); got {rate}")
    return ObserverConfig(preset, joints, k, s, per_joint(torque_factor, joints, legs,
                                                          "torque factor"),
                          friction, pols, w, rate)


# ----------------------------------------------------------------------------------- result
@dataclass
class Estimate:
    """τ̂_ext per policy on the observer's time grid (every sample, or its ticks)."""

    t: np.ndarray  # (M,) s from the log start
    joints: tuple[str, ...]
    tau_ext: dict[str, np.ndarray]  # policy → (M, J) Nm, observer convention (config.signs)
    sample: np.ndarray  # (M,) the joint sample each point used
    valid: np.ndarray  # (M,) False where the state was stale (inside a gap): NaN there
    restarts: np.ndarray  # grid indices where every policy restarted (start, after gaps)
    gaps: list[tuple[float, float]]  # (last sample before, first after), s
    grid: str  # "samples", "ticks:logged" or "ticks:uniform"
    config: ObserverConfig
    stance: dict[str, np.ndarray] = field(default_factory=dict)  # leg → (M,) planned stance
    legs: dict[str, tuple[str, ...]] = field(default_factory=dict)  # leg → its joints

    @property
    def rate_hz(self) -> float:
        """Mean rate of the output grid."""
        return float((len(self.t) - 1) / (self.t[-1] - self.t[0])) if len(self.t) > 1 else 0.0


# ------------------------------------------------------------------------------- the grid
def _median(x: np.ndarray) -> float:
    """float(np.median(x)) of a 1-D array, without partitioning all of a long one.

    The middle order statistics are bracketed by quantiles of a strided sample, and only the
    values inside the bracket are partitioned; np.median itself when the bracket misses them
    (or x holds NaN). The same value either way: the same elements, averaged the same way.
    """
    n = len(x)
    if n < 1 << 16:
        return float(np.median(x))
    sample = np.sort(x[:: n >> 12])
    k = len(sample)
    low, high = sample[k // 2 - k // 64], sample[k // 2 + k // 64]
    under, over = x < low, x > high
    below = int(np.count_nonzero(under))
    under |= over
    np.logical_not(under, out=under)
    inside = x[under]  # NaN, neither below nor above, lands here
    ranks = [(n - 1) // 2 - below, n // 2 - below]
    if ranks[0] < 0 or ranks[1] >= len(inside) or np.isnan(inside).any():
        return float(np.median(x))
    middle = np.partition(inside, ranks)[ranks]
    return float(np.mean(middle)) if n % 2 == 0 else float(middle[0])


def find_gaps(log: JointLog) -> tuple[np.ndarray, list[tuple[float, float]]]:
    """Joint-sample indices that start a new gap-free segment (0 first), and the gap spans."""
    t = log.t
    starts = {0}
    if len(t) > 2:
        dt = np.diff(t)
        median = _median(dt)
        if median > 0:
            starts.update((np.flatnonzero(dt > GAP_FACTOR * median) + 1).tolist())
    for gap in log.meta.get("gaps", []) or []:
        after = float(gap[1])
        i = int(first_at_or_after(t, np.array([after]))[0])
        if 0 < i < len(t):
            starts.add(i)
    idx = np.array(sorted(starts), dtype=int)
    spans = [(float(t[i - 1]), float(t[i])) for i in idx[1:]]
    return idx, spans


@dataclass
class _Grid:
    t: np.ndarray
    sample: np.ndarray
    valid: np.ndarray
    restarts: np.ndarray
    kind: str


def _grid(log: JointLog, rate_hz: float | None, ticks: np.ndarray | None,
          seg_starts: np.ndarray) -> _Grid:
    seg = np.zeros(len(log.t), dtype=int)
    seg[seg_starts[1:]] = 1
    seg = np.cumsum(seg)
    if rate_hz is None:
        return _Grid(log.t, np.arange(len(log.t)), np.ones(len(log.t), dtype=bool),
                     seg_starts.copy(), "samples")
    if ticks is not None and len(ticks):
        t, kind = np.asarray(ticks, dtype=float), "ticks:logged"
    else:
        n = int(np.floor((log.t[-1] - log.t[0]) * rate_hz + 1e-9)) + 1
        t, kind = log.t[0] + np.arange(n) / rate_hz, "ticks:uniform"
    sample = latest_at_or_before(log.t, t)
    keep = sample >= 0
    t, sample = t[keep], sample[keep]
    dt = np.diff(log.t)
    limit = GAP_FACTOR * _median(dt) if len(dt) else np.inf
    valid = (t - log.t[sample]) <= limit + TOL_S
    # restart at the first valid tick, at every valid tick after an invalid one, and wherever
    # consecutive valid ticks read samples from different gap-free segments
    prev_ok = np.concatenate([[False], valid[:-1]])
    prev_seg = np.concatenate([[-1], seg[sample][:-1]])
    restart = valid & (~prev_ok | (seg[sample] != prev_seg))
    return _Grid(t, sample, valid, np.flatnonzero(restart), kind)


# ------------------------------------------------------------------------------- resets
ZERO, MOMENTUM = 0, 1  # reset kinds: p̂ = 0 (and r_old = 0), or p̂ = p (r = 0)


@dataclass
class _Resets:
    """For one policy and one group of joints: sorted reset points, kinds and zeroed windows."""

    pos: np.ndarray  # grid indices
    kind: np.ndarray  # ZERO or MOMENTUM
    zeroed: list[tuple[int, int]]  # [start, end) grid ranges where the output is forced to 0


def _resets(policy: str, t: np.ndarray, restarts: np.ndarray, init_kind: int,
            lift_offs: np.ndarray | None, touchdowns: np.ndarray | None,
            window_s: float) -> _Resets:
    """Reset points of a policy for one chain on the grid `t` (restarting at `restarts`).

    Later entries win at the same grid point.
    """
    pos = [restarts]
    kind = [np.full(len(restarts), init_kind)]
    zeroed: list[tuple[int, int]] = []
    m = len(t)
    if policy != "none" and lift_offs is not None and len(lift_offs):
        g0 = first_at_or_after(t, lift_offs)
        ok = g0 < m
        g0, lo = g0[ok], lift_offs[ok]
        if policy == "match":
            pos.append(g0)
            kind.append(np.full(len(g0), MOMENTUM))
        else:
            end = lo + window_s
            if touchdowns is not None and len(touchdowns):
                nxt = np.searchsorted(touchdowns, lo, side="right")
                has = nxt < len(touchdowns)
                td = np.where(has, touchdowns[np.minimum(nxt, len(touchdowns) - 1)], np.inf)
                end = np.minimum(end, td)
            g1 = first_at_or_after(t, end)
            g1 = np.maximum(g1, g0)
            ok = g1 > g0
            zeroed = list(zip(g0[ok].tolist(), g1[ok].tolist(), strict=True))
            after = g1[g1 < m]
            pos.append(after)
            kind.append(np.full(len(after), ZERO))
    p = np.concatenate(pos)
    k = np.concatenate(kind)
    order = np.argsort(p, kind="stable")
    p, k = p[order], k[order]
    last = np.ones(len(p), dtype=bool)
    last[:-1] = p[1:] != p[:-1]
    return _Resets(p[last], k[last], zeroed)


# ------------------------------------------------------------------------ the exact filter
_SERIES_BELOW = 1e-2  # K·Δt under which the coefficients come from their series (error < 1e-14)


def _foh_coefficients(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(1 − e^{−x})/x and (x − 1 + e^{−x})/x², accurate for small x ≥ 0."""
    em1 = np.expm1(-x)
    with np.errstate(divide="ignore", invalid="ignore"):
        phi1 = -em1 / x
        phi2 = (x + em1) / (x * x)
    small = x < _SERIES_BELOW
    if np.any(small):
        xs = x[small]
        phi1[small] = 1.0 - xs / 2.0 + xs * xs / 6.0 - xs**3 / 24.0 + xs**4 / 120.0
        phi2[small] = 0.5 - xs / 6.0 + xs * xs / 24.0 - xs**3 / 120.0 + xs**4 / 720.0
    return phi1, phi2


def _scan(lam: np.ndarray, f: np.ndarray, x0: np.ndarray) -> np.ndarray:
    """x_0 = x0, x_{n+1} = e^{−λ_n}·x_n + f_n, for rows of f (J × L); λ is 1 × L or J × L.

    Blocked closed form: inside a block, x_i = e^{−Λ_i}(x_b + Σ_{j<i} e^{Λ_{j+1}} f_j) with Λ the
    running sum of λ, kept below e^600; the block states are then chained in a short loop.
    """
    rows, steps = f.shape
    out = np.empty((rows, steps + 1), dtype=np.result_type(lam, f, x0))
    out[:, 0] = x0
    if steps == 0:
        return out
    peak = float(np.real(lam).max()) if lam.size else 0.0
    block = int(max(1, min(steps, _MAX_EXPONENT // max(peak, 1e-300))))
    nb = -(-steps // block)
    if nb == 1:  # the common case: one block, no padding, written in place
        g1 = np.exp(np.cumsum(lam, axis=1))
        body = out[:, 1:]
        np.multiply(g1, f, out=body)
        np.cumsum(body, axis=1, out=body)
        body += np.asarray(x0)[:, None]
        body /= g1
        return out
    pad = nb * block - steps
    lam_b = np.pad(lam, ((0, 0), (0, pad))).reshape(lam.shape[0], nb, block)
    f_b = np.pad(f, ((0, 0), (0, pad))).reshape(rows, nb, block)
    g = np.exp(np.cumsum(lam_b, axis=2))
    acc = np.cumsum(g * f_b, axis=2)
    g_end = np.broadcast_to(g[:, :, -1], (rows, nb))
    acc_end = acc[:, :, -1]
    starts = np.empty((rows, nb), dtype=out.dtype)
    x = np.asarray(x0, dtype=out.dtype).copy()
    for b in range(nb):
        starts[:, b] = x
        x = (x + acc_end[:, b]) / g_end[:, b]
    body = (starts[:, :, None] + acc) / g
    out[:, 1:] = body.reshape(rows, nb * block)[:, :steps]
    return out


def _second_order(e: np.ndarray, z_prev: np.ndarray, c: float) -> np.ndarray:
    """z_k = z_{k−1} − c·z_{k−2} + e_k for rows of e (J × L), from z_{−1} = z_prev, z_{−2} = 0.

    Split into the modes μ1, μ2 (roots of μ² − μ + c, complex when c > 1/4), each a first-order
    recursion solved by `_scan`; a critically damped scheme (c ≈ 1/4) is looped directly.
    """
    disc = 1.0 - 4.0 * c
    if abs(disc) < 1e-6:
        out = np.empty_like(e)
        z1, z2 = z_prev.astype(float).copy(), np.zeros(len(z_prev))
        for k in range(e.shape[1]):
            z1, z2 = z1 - c * z2 + e[:, k], z1
            out[:, k] = z1
        return out
    root = np.sqrt(disc) if disc > 0 else np.sqrt(complex(disc))  # real roots: real arithmetic
    mu1, mu2 = (1.0 + root) / 2.0, (1.0 - root) / 2.0
    gap = mu1 - mu2
    lam1 = np.full((1, e.shape[1]), -np.log(mu1))
    lam2 = np.full((1, e.shape[1]), -np.log(mu2))
    u1 = _scan(lam1, e / gap, z_prev / gap)[:, 1:]
    u2 = _scan(lam2, -e / gap, -z_prev / gap)[:, 1:]
    return np.real(mu1 * u1 + mu2 * u2)


def _latest(positions: np.ndarray, m: int) -> np.ndarray:
    """For each of m points, the index of the latest of `positions` at or before it.

    `positions` are sorted, unique, below m, and start with 0.
    """
    return np.repeat(np.arange(len(positions)), np.diff(np.append(positions, m)))


@dataclass
class _Plan:
    """One policy's reset points for every chunk, flattened over the joint rows (exact preset).

    Entries are sorted by chunk, then row, then position; each chunk starts every row with an
    entry at its first point (a reset there, or the state carried in: kind −1). Per entry: its
    flat index row·n + column into the chunk's J × n arrays, its column, kind and the number of
    points it holds (up to the row's next entry), so that one `np.repeat` builds a J × n hold.
    """

    bounds: list[int]  # chunk c's entries are [bounds[c], bounds[c + 1])
    flat: np.ndarray
    col: np.ndarray
    row: np.ndarray
    momentum: np.ndarray  # kind == MOMENTUM
    lead: np.ndarray  # kind == −1
    count: np.ndarray
    group_first: np.ndarray  # chunks × groups: offset of each group's first entry
    group_len: np.ndarray  # chunks × groups: entries of each group
    row_last: np.ndarray  # chunks × rows: offset of each row's last entry


def _plan(resets: list[_Resets], groups: list[_Group], edges: np.ndarray,
          nj: int) -> _Plan | None:
    """The flattened plan of one policy, or None when its layout does not allow one.

    It needs the groups to be contiguous runs of rows in increasing order covering every row,
    and a reset at point 0 of every group (always so: the grid restarts there).
    """
    row0 = 0
    for grp in groups:
        if not isinstance(grp.sel, slice) or grp.sel.start != row0:
            return None
        row0 = grp.sel.stop
    if row0 != nj:
        return None
    m = int(edges[-1])
    starts = edges[:-1]
    lens = np.diff(edges)
    parts: list[tuple[np.ndarray, ...]] = []
    for grp, rs in zip(groups, resets, strict=True):
        if len(rs.pos) == 0 or rs.pos[0] != 0:
            return None
        lead = starts[1:][~np.isin(starts[1:], rs.pos)]
        pos = np.concatenate([rs.pos, lead])
        kind = np.concatenate([rs.kind, np.full(len(lead), -1, dtype=rs.kind.dtype)])
        order = np.argsort(pos, kind="stable")
        pos, kind = pos[order], kind[order]
        count = np.diff(pos, append=m)
        chunk = np.searchsorted(edges, pos, side="right") - 1
        for r in range(grp.sel.start, grp.sel.stop):
            parts.append((np.full(len(pos), r), pos, kind, count, chunk))
    row, pos, kind, count, chunk = (np.concatenate(x) for x in zip(*parts, strict=True))
    order = np.argsort(chunk, kind="stable")  # (chunk, row, position) order
    row, pos, kind, count, chunk = row[order], pos[order], kind[order], count[order], chunk[order]
    col = pos - starts[chunk]
    flat = row * lens[chunk] + col
    nc = len(starts)
    bounds = np.searchsorted(chunk, np.arange(nc + 1))
    # offsets, inside each chunk's entries, of every row's first entry (every row has one)
    key = chunk * nj + row  # sorted
    first = np.searchsorted(key, np.arange(nc * nj + 1))
    row_first = first[:-1].reshape(nc, nj) - bounds[:-1, None]
    row_last = first[1:].reshape(nc, nj) - bounds[:-1, None] - 1
    group_first = row_first[:, [grp.sel.start for grp in groups]]
    group_len = np.diff(group_first, axis=1, append=np.diff(bounds)[:, None])
    return _Plan(bounds.tolist(), flat, col, row, kind == MOMENTUM, kind == -1, count,
                 group_first, group_len, row_last)


# ------------------------------------------------------------------------------- the driver
@dataclass
class _Group:
    """Joint rows that reset together (one chain), with their phases."""

    rows: np.ndarray
    leg: str | None
    sel: slice | np.ndarray = field(init=False)  # the rows, as a slice when contiguous

    def __post_init__(self) -> None:
        r = self.rows
        contiguous = len(r) and np.array_equal(r, np.arange(r[0], r[0] + len(r)))
        self.sel = slice(int(r[0]), int(r[0]) + len(r)) if contiguous else r


class _Run:
    """One replay: inputs prepared per chunk, and the per-policy states carried between chunks."""

    def __init__(self, log: JointLog, robot: RobotModel, config: ObserverConfig,
                 phases: Phases | None, ticks: np.ndarray | None) -> None:
        from mboreplay.dynamics import BatchDynamics

        self.log = log
        self.cfg = config
        joints = config.joints
        if tuple(log.joints) != joints:
            raise ObserverError(f"the configuration names joints {list(joints)}, the log "
                                f"{list(log.joints)}")
        # the compiled pass reads the log's columns and writes σ·p and −σ·β in the log's order
        self.dyn = BatchDynamics(robot, [robot.v_index[n] for n in joints], config.signs,
                                 -config.signs)
        seg_starts, self.gaps = find_gaps(log)
        self.grid = _grid(log, config.rate_hz, ticks, seg_starts)
        self.euler = config.rate_hz is not None
        init = ZERO if self.euler else MOMENTUM
        needs_phases = [p for p in config.policies if p != "none"]
        if needs_phases and phases is None:
            raise ObserverError(f"reset policies {needs_phases} need gait phases, and this "
                                "robot has none (no legs): run it with --reset none")
        self.groups: list[_Group] = []
        covered: set[int] = set()
        for chain in robot.chains:
            rows = np.array([log.joint_index(n) for n in chain.joints])
            leg = chain.name if phases is not None and chain.name in phases.legs else None
            self.groups.append(_Group(rows, leg))
            covered.update(rows.tolist())
        rest = [i for i in range(len(joints)) if i not in covered]
        if rest:
            self.groups.append(_Group(np.array(rest), None))
        self.resets: dict[str, list[_Resets]] = {}
        for pol in config.policies:
            self.resets[pol] = []
            for grp in self.groups:
                lo = td = None
                if grp.leg is not None and phases is not None:
                    lo, td = phases.legs[grp.leg].lift_off_s, phases.legs[grp.leg].touchdown_s
                self.resets[pol].append(_resets(pol, self.grid.t, self.grid.restarts, init,
                                                lo, td, config.window_s))
        self.phases = phases
        self._cuts: dict[str, list[list[int]]] = {}  # set by run()
        self._plans: dict[str, _Plan | None] = {}

    def inputs(self, a: int, b: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """p, u = τ + τ_f − β (observer convention, J × n) and t for grid points [a, b)."""
        log, cfg = self.log, self.cfg
        if self.grid.kind == "samples":
            q, qd, tau = log.q[a:b].T, log.qd[a:b].T, log.tau[a:b].T
        else:
            rows = self.grid.sample[a:b]
            q, qd, tau = (np.take(x, rows, axis=0).T for x in (log.q, log.qd, log.tau))
        p, u = self.dyn.momentum_beta_rows(q, qd)  # σ·p and −σ·β
        u += tau * (cfg.torque_factor * cfg.signs)[:, None]
        fr = cfg.friction
        if np.any(fr.coulomb) or np.any(fr.viscous):
            qd_o = qd * cfg.signs[:, None]
            if np.any(fr.coulomb):
                u += fr.coulomb[:, None] * np.sign(qd_o)
            if np.any(fr.viscous):
                u += fr.viscous[:, None] * qd_o
        return p, u, self.grid.t[a:b]

    def run(self) -> dict[str, np.ndarray]:
        """τ̂_ext per policy, J × M."""
        m = len(self.grid.t)
        nj = len(self.cfg.joints)
        out = {pol: _aligned_empty(nj, m) for pol in self.cfg.policies}
        state: dict[str, Any] = {}
        # each (policy, group)'s reset slice for every chunk, found once rather than per chunk
        edges = np.append(np.arange(0, m, _CHUNK), m)
        self._cuts = {pol: [np.searchsorted(rs.pos, edges).tolist() for rs in self.resets[pol]]
                      for pol in self.cfg.policies}
        if not self.euler:
            self._plans = {pol: _plan(self.resets[pol], self.groups, edges, nj)
                           for pol in self.cfg.policies}
        for ci, a in enumerate(range(0, m, _CHUNK)):
            b = min(m, a + _CHUNK)
            p, u, t = self.inputs(a, b)
            if self.euler:
                self._euler_chunk(a, p, u, out, state)
            else:
                self._exact_chunk(ci, a, p, u, t, out, state)
        for pol in self.cfg.policies:
            res = out[pol]
            for grp, rs in zip(self.groups, self.resets[pol], strict=True):
                if rs.zeroed:  # every index of the windows (overlaps repeat: harmless)
                    starts, ends = np.array(rs.zeroed, dtype=np.int64).T
                    length = ends - starts
                    into = np.repeat(starts - np.cumsum(length) + length, length)
                    into += np.arange(len(into))
                    res[np.ix_(grp.rows, into)] = 0.0
            if not self.grid.valid.all():
                res[:, ~self.grid.valid] = np.nan
        return out

    def _chunk_resets(self, pol: str, gi: int, a: int, n: int, offset: int) -> tuple[
            np.ndarray, np.ndarray]:
        """Reset positions (chunk-relative, shifted by `offset`) and kinds inside [a, a + n)."""
        rs = self.resets[pol][gi]
        if pol in self._cuts and a % _CHUNK == 0 and n == min(_CHUNK, len(self.grid.t) - a):
            cut = self._cuts[pol][gi]
            lo, hi = cut[a // _CHUNK], cut[a // _CHUNK + 1]
        else:
            lo, hi = np.searchsorted(rs.pos, [a, a + n])
        return rs.pos[lo:hi] - a + offset, rs.kind[lo:hi]

    # -- exact: x_{n+1} = e^{−KΔ}x_n + (b0 − b1)·w_n + b1·w_{n+1}, w = u + K·p, x = p̂ ----------
    def _exact_chunk(self, ci: int, a: int, p: np.ndarray, u: np.ndarray, t: np.ndarray,
                     out: dict[str, np.ndarray], state: dict[str, Any]) -> None:
        """One chunk of the exact preset, all policies; results go straight into `out`.

        y, the reset-free p̂ from the reference policy's state, is y_i = S_i/g_i with
        g = e^{ΣKΔ} and S the running sum of g·f (its start folded in); it is only formed where
        needed. A policy whose latest reset r set p̂ to v_r has p̂_n = y_n + (v_r − y_r)·g_r/g_n,
        so its output is r_n = K(p_n − y_n) − K·(v_r − y_r)·g_r/g_n.
        """
        gain = self.cfg.gain
        k = gain[:, None]
        w = u  # w = u + K·p, formed below (with the closed form, a few rows at a time)
        n = len(t)
        uniform = bool(np.all(gain == gain[0]))
        kk = gain[:1, None] if uniform else k
        pols = self.cfg.policies
        ref = pols[0]
        starts: dict[str, np.ndarray] = {}
        if a > 0:  # the step from the previous chunk's last point: each policy's state at 0
            rs = self.grid.restarts
            i = int(np.searchsorted(rs, a))
            # a restart at the chunk's first point overrides this step: never integrate a gap
            d = 0.0 if i < len(rs) and rs[i] == a else float(t[0] - state["t"])
            xd = kk[:, 0] * d
            c1, c2 = _foh_coefficients(np.atleast_1d(xd))
            f0 = d * (c1 - c2) * state["w"] + d * c2 * (u[:, 0] + gain * p[:, 0])
            starts = {pol: np.exp(-xd) * state[pol] + f0 for pol in pols}
        dt = np.diff(t)
        rs = self.grid.restarts
        into = rs[(rs > a) & (rs < a + n)] - a - 1
        dt[into] = 0.0  # steps into a restart are overridden: never integrate across a gap
        x = kk * dt[None, :]
        phi1, phi2 = _foh_coefficients(x)
        b1 = dt[None, :] * phi2
        b01 = dt[None, :] * phi1 - b1
        x0 = starts[ref] if starts else np.zeros(len(gain))
        r_y = out[ref][:, a:a + n]  # K(p − y): the reference policy's output without resets
        if float(np.max(x, initial=0.0)) * (n - 1) < _MAX_EXPONENT:  # one block: fused
            g = np.ones((x.shape[0], n))
            np.exp(np.cumsum(x, axis=1), out=g[:, 1:])
            big_s = _aligned_empty(len(gain), n, shift=1)  # the passes work on [:, 1:]
            big_s[:, 0] = x0
            gb01 = np.multiply(g[:, 1:], b01, out=_aligned_empty(g.shape[0], n - 1))
            gb1 = np.multiply(g[:, 1:], b1, out=_aligned_empty(g.shape[0], n - 1))
            inv_g = 1.0 / g
            kig = kk * inv_g  # one row when the gain is uniform
            kp_rows = _aligned_empty(min(_ROWS, len(gain)), n)
            f_rows = _aligned_empty(min(_ROWS, len(gain)), n)[:, :-1]  # rows 64 bytes apart
            for r0 in range(0, len(gain), _ROWS):  # a few rows at a time: they stay in cache
                rs_ = slice(r0, r0 + _ROWS)
                gr = slice(None) if uniform else rs_
                kp = np.multiply(k[rs_], p[rs_], out=kp_rows[:len(gain) - r0])
                w[rs_] += kp
                body = big_s[rs_, 1:]
                np.multiply(gb01[gr], w[rs_, :-1], out=body)
                body += np.multiply(gb1[gr], w[rs_, 1:], out=f_rows[:len(gain) - r0])
                body[:, 0] += x0[rs_]
                np.cumsum(body, axis=1, out=body)
                np.multiply(big_s[rs_], kig[gr], out=r_y[rs_])
                np.subtract(kp, r_y[rs_], out=r_y[rs_])

            def y_at(rows: slice | np.ndarray, cols: np.ndarray) -> np.ndarray:
                ig = inv_g if uniform else inv_g[rows]
                return big_s[rows][:, cols] * ig[:, cols]
        else:
            kp = k * p
            w += kp
            f = b01 * w[:, :-1]
            f += b1 * w[:, 1:]
            y = _scan(x, f, x0)
            g = None
            np.multiply(k, y, out=r_y)
            np.subtract(kp, r_y, out=r_y)

            def y_at(rows: slice | np.ndarray, cols: np.ndarray) -> np.ndarray:
                return y[rows][:, cols]
        span = float(np.max(gain)) * float(t[-1] - t[0])
        anchor = None
        if g is None and span < _MAX_EXPONENT:
            anchor = np.exp(-kk * (t - t[0])[None, :])
        y_last = y_at(slice(None), np.array([n - 1]))[:, 0]
        if g is not None and all(self._plans.get(pol) is not None for pol in pols):
            for pol in (*pols[1:], ref):  # ref last: its corrections overwrite r_y in place
                state[pol] = self._flat_corrections(
                    self._plans[pol], ci, pol == ref, out[pol][:, a:a + n], r_y, p, big_s, g,
                    inv_g, starts.get(pol), y_last, t)
            state["t"], state["w"] = t[-1], w[:, -1].copy()
            return
        cuts = self._cuts
        for pol in (*pols[1:], ref):  # ref last: its corrections overwrite r_y in place
            res = out[pol][:, a:a + n]
            done = np.zeros(len(gain), dtype=bool)
            x_last = y_last.copy()
            for gi, grp in enumerate(self.groups):
                sel = grp.sel
                lo, hi = cuts[pol][gi][ci], cuts[pol][gi][ci + 1]
                rs = self.resets[pol][gi]
                pos, kinds = rs.pos[lo:hi] - a, rs.kind[lo:hi]
                lead = bool(starts) and (hi == lo or pos[0] != 0)
                if lead and hi == lo and pol == ref:
                    continue  # carried in from the reference state itself: no deviation
                if lead:
                    pos = np.concatenate(([0], pos))
                    kinds = np.concatenate(([-1], kinds))
                p_sel = p[sel]
                vals = np.where(kinds == MOMENTUM, p_sel[:, pos], 0.0)
                if lead:
                    vals[:, 0] = starts[pol][sel]
                dev = vals - y_at(sel, pos)
                if not dev.any():
                    continue
                ends = np.empty(len(pos) + 1, dtype=pos.dtype)
                ends[:-1] = pos
                ends[-1] = n
                counts = ends[1:] - pos  # points held by each reset, up to the next
                ka = kk if uniform else kk[sel]
                if g is not None:  # the decay g_r/g_n, with K folded into the reset terms
                    g_rows = g if uniform else g[sel]
                    corr = np.repeat(dev * (ka * g_rows[:, pos]), counts, axis=1)
                    corr *= inv_g if uniform else inv_g[sel]
                elif anchor is not None:
                    a_rows = anchor if uniform else anchor[sel]
                    corr = np.repeat(dev * (ka / a_rows[:, pos]), counts, axis=1)
                    corr *= a_rows
                else:
                    corr = np.repeat(dev * ka, counts, axis=1)
                    corr *= np.exp(-ka * (t - np.repeat(t[pos], counts))[None, :])
                block = res[sel] if isinstance(sel, slice) else corr
                np.subtract(r_y[sel], corr, out=block)
                block[:, pos] = k[sel] * (p_sel[:, pos] - vals)  # exact at the resets
                if not isinstance(sel, slice):
                    res[sel] = block
                last_pos = pos[-1]
                x_last[sel] = y_last[sel] + dev[:, -1] * np.exp(
                    -ka[:, 0] * (t[-1] - t[last_pos]))
                done[grp.rows] = True
            if pol != ref:
                for grp in self.groups:
                    if not done[grp.rows].any():
                        res[grp.sel] = r_y[grp.sel]
            state[pol] = x_last
        state["t"], state["w"] = t[-1], w[:, -1].copy()

    def _flat_corrections(self, plan: _Plan, ci: int, is_ref: bool, res: np.ndarray,
                          r_y: np.ndarray, p: np.ndarray, big_s: np.ndarray, g: np.ndarray,
                          inv_g: np.ndarray, start: np.ndarray | None, y_last: np.ndarray,
                          t: np.ndarray) -> np.ndarray:
        """One policy's output for a fused chunk, all groups at once; returns its end state.

        The same arithmetic as the group-by-group loop (`_exact_chunk`), on the plan's entries:
        the deviation v_r − y_r at every reset, its decayed effect held by one `np.repeat`, and
        the exact value written at the resets of every group with a nonzero deviation.
        """
        gain = self.cfg.gain
        nj, n = r_y.shape
        uniform = g.shape[0] == 1
        lo, hi = plan.bounds[ci], plan.bounds[ci + 1]
        flat, cols, rows = plan.flat[lo:hi], plan.col[lo:hi], plan.row[lo:hi]
        p_at = p.ravel().take(flat)
        vals = np.where(plan.momentum[lo:hi], p_at, 0.0)
        if start is not None:
            lead = np.flatnonzero(plan.lead[lo:hi])
            vals[lead] = start[rows[lead]]
        ig_at = inv_g[0].take(cols) if uniform else inv_g.ravel().take(flat)
        dev = vals - big_s.ravel().take(flat) * ig_at
        active = np.logical_or.reduceat(dev != 0, plan.group_first[ci])
        if not active.any():
            if not is_ref:
                np.copyto(res, r_y)
            return y_last.copy()
        ka = gain[:1] if uniform else gain.take(rows)
        g_at = g[0].take(cols) if uniform else g.ravel().take(flat)
        hold = np.repeat(dev * (ka * g_at), plan.count[lo:hi]).reshape(nj, n)
        hold *= inv_g
        np.subtract(r_y, hold, out=res)  # res is r_y itself for the reference policy
        exact = gain.take(rows) * (p_at - vals)  # exact at the resets
        if active.all():
            res[rows, cols] = exact
        else:
            on = np.repeat(active, plan.group_len[ci])
            res[rows[on], cols[on]] = exact[on]
        last = plan.row_last[ci]
        ka_rows = gain[:1] if uniform else gain
        moved = y_last + dev[last] * np.exp(-ka_rows * (t[-1] - t[cols[last]]))
        row_on = np.repeat(active, [grp.sel.stop - grp.sel.start for grp in self.groups])
        return np.where(row_on, moved, y_last)

    # -- quad-sdk: p̂_{k+1} = p̂_k + h(u_k + ρ_k), ρ_{k+1} = r_k = K(p_k − p̂_k) ------------------
    def _phi_table(self, gain: float, n: int) -> tuple[np.ndarray, np.ndarray]:
        """p̂ deviation m ticks after a state deviation (δp̂, δρ) = (1, 0) and (0, 1), m = 0..n.

        With no input, δp̂_{m+1} = δp̂_m − hK·δp̂_{m−1}: the first row of A^m for
        A = [[1, h], [−K, 0]]. Values below 1e-300 are cut to zero (and the rest with them).
        """
        h = 1.0 / float(self.cfg.rate_hz)  # type: ignore[arg-type]
        c = h * gain
        phi = np.zeros((2, n + 1))
        phi[:, 0] = (1.0, 0.0)
        if n >= 1:
            phi[:, 1] = (1.0, h)
        for m in range(1, n):
            phi[:, m + 1] = phi[:, m] - c * phi[:, m - 1]
            if abs(phi[0, m + 1]) < _TINY_PHI and abs(phi[1, m + 1]) < _TINY_PHI:
                phi[:, m + 1] = 0.0
                break
        return phi[0], phi[1]

    def _euler_chunk(self, a: int, p: np.ndarray, u: np.ndarray,
                     out: dict[str, np.ndarray], state: dict[str, Any]) -> None:
        cfg = self.cfg
        h = 1.0 / float(cfg.rate_hz)  # type: ignore[arg-type]
        nj, n = p.shape
        ref = cfg.policies[0]
        s_p, s_rho = state.get(ref, (np.zeros(nj), np.zeros(nj)))
        # reset-free response y from (s_p, s_rho), per distinct gain
        y = np.empty((nj, n))
        y[:, 0] = s_p
        tables: dict[float, tuple[np.ndarray, np.ndarray]] = state.setdefault("tables", {})
        for gain in np.unique(cfg.gain):
            rows = np.flatnonzero(cfg.gain == gain)
            if n > 1:  # z_k = p̂_{k+1}: z_k = z_{k−1} − hK·z_{k−2} + e_k
                e = h * u[rows, :-1]
                e[:, 0] += h * s_rho[rows]
                e[:, 1:] += (h * gain) * p[rows, :-2]
                y[rows, 1:] = _second_order(e, s_p[rows], h * float(gain))
            if gain not in tables or len(tables[gain][0]) < n + 1:
                tables[gain] = self._phi_table(float(gain), max(n, _CHUNK))
        rho_y = np.empty((nj, n))  # ρ of the reset-free response at each point
        rho_y[:, 0] = s_rho
        rho_y[:, 1:] = cfg.gain[:, None] * (p[:, :-1] - y[:, :-1])
        for pol in (*cfg.policies[1:], ref):  # ref last: its corrections may overwrite y
            xp = y if pol == ref else y.copy()
            carried = state.get(pol, (np.zeros(nj), np.zeros(nj)))
            rho_last = rho_y[:, -1].copy()
            for gi, grp in enumerate(self.groups):
                rows = grp.rows
                pos, kinds = self._chunk_resets(pol, gi, a, n, 0)
                if len(pos) == 0 or pos[0] != 0:
                    pos = np.concatenate([[0], pos])
                    kinds = np.concatenate([[-1], kinds])
                vp = np.where(kinds[None, :] == MOMENTUM, p[np.ix_(rows, pos)], 0.0)
                vr = np.zeros_like(vp)
                if kinds[0] == -1:
                    vp[:, 0], vr[:, 0] = carried[0][rows], carried[1][rows]
                dp = vp - y[np.ix_(rows, pos)]
                dr = vr - rho_y[np.ix_(rows, pos)]
                if not (np.any(dp) or np.any(dr)):
                    continue
                which = _latest(pos, n)
                dist = np.arange(n) - pos[which]
                for gain in np.unique(cfg.gain[rows]):
                    sub = np.flatnonzero(cfg.gain[rows] == gain)
                    phi1, phi2 = tables[gain]
                    d = np.minimum(dist, len(phi1) - 1)
                    rr = rows[sub]
                    corr = np.take(dp[sub], which, axis=1) * np.take(phi1, d)
                    corr += np.take(dr[sub], which, axis=1) * np.take(phi2, d)
                    corr += y[rr]
                    corr[:, pos] = vp[sub]  # exactly the reset value there
                    xp[rr] = corr
                if dist[-1] == 0:  # the chunk's last tick is a reset: ρ is the reset value
                    rho_last[rows] = vr[:, -1]
                else:
                    rho_last[rows] = cfg.gain[rows] * (p[rows, -2] - xp[rows, -2])
            r = cfg.gain[:, None] * (p - xp)
            out[pol][:, a:a + n] = r
            # the state entering the next chunk's first tick
            state[pol] = (xp[:, -1] + h * (u[:, -1] + rho_last), r[:, -1].copy())


def observe(
    log: JointLog,
    robot: RobotModel,
    config: ObserverConfig,
    phases: Phases | None = None,
    *,
    ticks: str = "auto",
) -> Estimate:
    """Run the observer over a log for every policy of `config` (see the module docstring).

    `ticks` (fixed-rate presets only): "logged" uses the stamps of the log's logged observer
    (the robot's own ticks), "uniform" a grid at the rate from the first sample, "auto" the
    first when the log has them.
    """
    tick_t = None
    if config.rate_hz is not None and ticks in ("auto", "logged"):
        logged = log.stream("observer_logged")
        if logged is not None and len(logged):
            tick_t = logged.t
        elif ticks == "logged":
            raise ObserverError("ticks=logged needs the observer_logged stream")
    elif ticks not in ("auto", "logged", "uniform"):
        raise ConfigError(f"ticks: {ticks!r}; choose auto, logged or uniform")
    if len(log) < 2:
        raise ObserverError(f"{log.meta.get('path', 'the log')}: {len(log)} joint samples; "
                            "the observer needs at least 2")
    run = _Run(log, robot, config, phases, tick_t)
    res = run.run()
    grid = run.grid
    stance = phases.stance(grid.t) if phases is not None else {}
    return Estimate(
        t=grid.t,
        joints=config.joints,
        tau_ext={pol: r.T for pol, r in res.items()},
        sample=grid.sample,
        valid=grid.valid,
        restarts=grid.restarts,
        gaps=run.gaps,
        grid=grid.kind,
        config=config,
        stance=stance,
        legs={g.leg: tuple(config.joints[i] for i in g.rows) for g in run.groups if g.leg},
    )

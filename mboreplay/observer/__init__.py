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
(JointLog.meta.gaps, or mboreplay.timegrid's gap rule): every policy restarts after it, and
the restarts are reported.

The package, in the order of a replay:
- `config`: presets, ObserverConfig, make_config, the Quad-SDK constants;
- `grid`: the output grid (every sample, or fixed-rate ticks), its validity and restarts;
- `resets`: each policy's reset points per chain, and their flattened plan;
- `kernels`: the closed forms (first-order hold coefficients, the scan, the Euler scheme's
  second-order recursion and homogeneous response);
- `run`: what both runners share (inputs per chunk from mboreplay.dynamics, chains, resets);
- `exact`, `euler`: the two runners;
- `estimate`: `observe()` and its result, Estimate.

This package shares no code with the simulation bench's online estimator on purpose: their
agreement on bench logs is a test of both.
"""

from mboreplay.errors import ObserverError
from mboreplay.observer.config import (
    DEFAULT_GAIN,
    DEFAULT_WINDOW_S,
    POLICIES,
    PRESETS,
    QUAD_SDK_FRICTION_F,
    QUAD_SDK_FRICTION_V,
    QUAD_SDK_RATE_HZ,
    QUAD_SDK_SIGNS,
    QUAD_SDK_TORQUE_FACTOR,
    Friction,
    ObserverConfig,
    make_config,
    per_joint,
)
from mboreplay.observer.estimate import Estimate, observe

__all__ = [
    "DEFAULT_GAIN",
    "DEFAULT_WINDOW_S",
    "POLICIES",
    "PRESETS",
    "QUAD_SDK_FRICTION_F",
    "QUAD_SDK_FRICTION_V",
    "QUAD_SDK_RATE_HZ",
    "QUAD_SDK_SIGNS",
    "QUAD_SDK_TORQUE_FACTOR",
    "Estimate",
    "Friction",
    "ObserverConfig",
    "ObserverError",
    "make_config",
    "observe",
    "per_joint",
]

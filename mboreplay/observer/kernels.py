"""The observer's numerical kernels: closed forms of the linear recursions it is made of.

Between resets the observer is a linear filter, so a whole chunk of samples is solved at once:
- `foh_coefficients`, `foh_weights`: the exact discretisation of ẋ = −K·x + w with w linear
  between samples (first-order hold), used by the exact runner and by the truth filter of
  mboreplay.metrics;
- `scan`: the first-order recursion x_{n+1} = e^{−λ_n}·x_n + f_n, in blocked closed form;
- `second_order`: the fixed-step Euler scheme's two-term recursion, split into two `scan`s;
- `euler_phi_table`: that scheme's homogeneous response, by which a reset's deviation decays.
"""

from __future__ import annotations

import numpy as np

#: Largest K·Δt sum inside one block of a closed form (e^600 < 1e308).
MAX_EXPONENT = 600.0
#: The Euler homogeneous response is cut where it falls below this.
TINY_PHI = 1e-300
_SERIES_BELOW = 1e-2  # K·Δt under which the coefficients come from their series (error < 1e-14)


def foh_coefficients(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(1 − e^{−x})/x and (x − 1 + e^{−x})/x², accurate for small x ≥ 0.

    With x = K·Δt, one exact step of ẋ = −K·x + w for w linear between samples is
    x_{n+1} = e^{−x}·x_n + Δt·(φ1 − φ2)·w_n + Δt·φ2·w_{n+1}.
    """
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


def foh_weights(gain: np.ndarray, dt: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The exact steps of ẋ = −K·x + w for w linear between samples, as (λ, b0 − b1, b1).

    For gains K (rows × 1) and steps Δt (1 × L): x_{n+1} = e^{−λ_n}·x_n + (b0 − b1)_n·w_n +
    b1_n·w_{n+1} with λ = K·Δt (the form `scan` takes).
    """
    lam = gain * dt
    phi1, phi2 = foh_coefficients(lam)
    b1 = dt * phi2
    b01 = dt * phi1 - b1
    return lam, b01, b1


def scan(lam: np.ndarray, f: np.ndarray, x0: np.ndarray) -> np.ndarray:
    """x_0 = x0, x_{n+1} = e^{−λ_n}·x_n + f_n, for rows of f (J × L); λ is 1 × L or J × L.

    Returns J × (L + 1). Blocked closed form: inside a block, x_i = e^{−Λ_i}(x_b + Σ_{j<i}
    e^{Λ_{j+1}} f_j) with Λ the running sum of λ, kept below e^600; the block states are then
    chained in a short loop.
    """
    rows, steps = f.shape
    out = np.empty((rows, steps + 1), dtype=np.result_type(lam, f, x0))
    out[:, 0] = x0
    if steps == 0:
        return out
    peak = float(np.real(lam).max()) if lam.size else 0.0
    block = int(max(1, min(steps, MAX_EXPONENT // max(peak, 1e-300))))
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
    blocks = (starts[:, :, None] + acc) / g
    out[:, 1:] = blocks.reshape(rows, nb * block)[:, :steps]
    return out


def second_order(e: np.ndarray, z_prev: np.ndarray, c: float) -> np.ndarray:
    """z_k = z_{k−1} − c·z_{k−2} + e_k for rows of e (J × L), from z_{−1} = z_prev, z_{−2} = 0.

    Split into the modes μ1, μ2 (roots of μ² − μ + c, complex when c > 1/4), each a first-order
    recursion solved by `scan`; a critically damped scheme (c ≈ 1/4) is looped directly.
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
    u1 = scan(lam1, e / gap, z_prev / gap)[:, 1:]
    u2 = scan(lam2, -e / gap, -z_prev / gap)[:, 1:]
    return np.real(mu1 * u1 + mu2 * u2)


def euler_phi_table(gain: float, step_s: float, n: int) -> tuple[np.ndarray, np.ndarray]:
    """p̂ deviation m ticks after a state deviation (δp̂, δρ) = (1, 0) and (0, 1), m = 0..n.

    For the fixed-step scheme p̂_{k+1} = p̂_k + h(u_k + ρ_k), ρ_{k+1} = K(p_k − p̂_k) with
    h = `step_s` and K = `gain`: with no input, δp̂_{m+1} = δp̂_m − hK·δp̂_{m−1}, the first row
    of A^m for A = [[1, h], [−K, 0]]. Values below 1e-300 are cut to zero (and the rest with
    them).
    """
    c = step_s * gain
    phi = np.zeros((2, n + 1))
    phi[:, 0] = (1.0, 0.0)
    if n >= 1:
        phi[:, 1] = (1.0, step_s)
    for m in range(1, n):
        phi[:, m + 1] = phi[:, m] - c * phi[:, m - 1]
        if abs(phi[0, m + 1]) < TINY_PHI and abs(phi[1, m + 1]) < TINY_PHI:
            phi[:, m + 1] = 0.0
            break
    return phi[0], phi[1]

"""Compiled (numba) kernels of the plant: actuator saturation, friction, the integrators.

What makes the plant a plant; the model kernels (closed-chain kinematics, forces) are in
``hexapod_kinematics.dynamics.kernels`` and the primitives (SO(3) exp, cross products, 6x6 solve)
in ``hexapod_kinematics.primitives``. Kernels return an integer status and write into caller-owned
arrays, as there.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from hexapod_kinematics.dynamics.kernels import ERR_FORCE_NONFINITE, OK
from hexapod_kinematics.primitives import cross, exp_left, solve6


@njit(cache=True)
def _log_cosh(x):
    """log cosh x without cancellation near 0 (log1p(2 sinh²(x/2))) or overflow for large x."""
    ax = abs(x)
    if ax < 1.0:
        s = math.sinh(0.5 * ax)
        return math.log1p(2.0 * s * s)
    return ax + math.log1p(math.exp(-2.0 * ax)) - math.log(2.0)


@njit(cache=True)
def _friction_objective(W, W0, MW, jinv, dt, viscous, coulomb, v_reg):
    """Φ(W) = ½ (W − W0)ᵀ M_W (W − W0) + dt Σ ψ_i(j_i·W), ψ = ½ b u² + F_c v_c log cosh(u/v_c)."""
    phi = 0.0
    for r in range(6):
        s = 0.0
        for c in range(6):
            s += MW[r, c] * (W[c] - W0[c])
        phi += 0.5 * (W[r] - W0[r]) * s
    for i in range(6):
        u = 0.0
        for c in range(6):
            u += jinv[i, c] * W[c]
        phi += dt * (0.5 * viscous[i] * u * u + coulomb[i] * v_reg * _log_cosh(u / v_reg))
    return phi


@njit(cache=True)
def friction_correction(dt, MW, jinv, W, viscous, coulomb, v_reg, W_out, f_out):
    """Backward-Euler friction over dt at a fixed pose, solved exactly (damped Newton).

    Leg friction f_fr(ρ̇) = −b ρ̇ − F_c tanh(ρ̇/v_c) (regularised Coulomb), ρ̇ = J⁻¹ W. The step
    M_W (W⁺ − W) = dt J⁻ᵀ f_fr(J⁻¹ W⁺) is the minimiser of the strictly convex Φ above (a
    proximal step), so it is stable for any dt and any v_c, and never adds kinetic energy
    (|W⁺|_M ≤ |W|_M). Newton with Armijo backtracking from W; at most 100 iterations.
    W_out (6,) = W⁺; f_out (6,) N = f_fr(J⁻¹ W⁺), the friction force over the step.
    """
    Wk = np.empty(6)
    for c in range(6):
        Wk[c] = W[c]
    H = np.empty((6, 6))
    grad = np.empty(6)
    step = np.empty(6)
    trial = np.empty(6)
    phi = _friction_objective(Wk, W, MW, jinv, dt, viscous, coulomb, v_reg)
    ke = 0.0
    for r in range(6):
        for c in range(6):
            ke += 0.5 * W[r] * MW[r, c] * W[c]
    tol = 1e-22 * (abs(phi) + ke) + 1e-300
    for _ in range(100):
        for r in range(6):
            s = 0.0
            for c in range(6):
                s += MW[r, c] * (Wk[c] - W[c])
                H[r, c] = MW[r, c]
            grad[r] = s
        for i in range(6):
            u = 0.0
            for c in range(6):
                u += jinv[i, c] * Wk[c]
            th = math.tanh(u / v_reg)
            d1 = dt * (viscous[i] * u + coulomb[i] * th)  # dt ψ'
            d2 = dt * (viscous[i] + coulomb[i] / v_reg * (1.0 - th * th))  # dt ψ''
            for r in range(6):
                grad[r] += d1 * jinv[i, r]
                for c in range(6):
                    H[r, c] += d2 * jinv[i, r] * jinv[i, c]
        st = solve6(H, grad, step)
        if st != OK:
            return st
        dec = 0.0  # Newton decrement² = gradᵀ H⁻¹ grad
        big_step, big_w = 0.0, 0.0
        for r in range(6):
            dec += grad[r] * step[r]
            big_step = max(big_step, abs(step[r]))
            big_w = max(big_w, abs(Wk[r]), abs(W[r]))
        if dec <= tol or big_step <= 1e-13 * big_w:
            break
        t = 1.0
        accepted = False
        for _ls in range(40):
            for c in range(6):
                trial[c] = Wk[c] - t * step[c]
            phi_t = _friction_objective(trial, W, MW, jinv, dt, viscous, coulomb, v_reg)
            if phi_t <= phi - 0.25 * t * dec:
                accepted = True
                break
            t *= 0.5
        if not accepted:
            break  # at the rounding floor
        for c in range(6):
            Wk[c] = trial[c]
        phi = phi_t
    for c in range(6):
        W_out[c] = Wk[c]
    for i in range(6):
        u = 0.0
        for c in range(6):
            u += jinv[i, c] * Wk[c]
        f_out[i] = -viscous[i] * u - coulomb[i] * math.tanh(u / v_reg)
    return OK


@njit(cache=True)
def pose_update(dt, p, R, W, p_out, R_out):
    """p_out = p + dt V, R_out = exp(dt Ω) R (exact exponential map, base-frame Ω)."""
    for r in range(3):
        p_out[r] = p[r] + dt * W[r]
    exp_left(dt * W[3], dt * W[4], dt * W[5], R, R_out)


@njit(cache=True)
def dexp_inv(xi, om, out):
    """out = dexp⁻¹_ξ(Ω) = Ω − ½ ξ × Ω + (1/12) ξ × (ξ × Ω) (RKMK, exact to O(|ξ|³))."""
    c0, c1, c2 = cross(xi[0], xi[1], xi[2], om[0], om[1], om[2])
    d0, d1, d2 = cross(xi[0], xi[1], xi[2], c0, c1, c2)
    out[0] = om[0] - 0.5 * c0 + d0 / 12.0
    out[1] = om[1] - 0.5 * c1 + d1 / 12.0
    out[2] = om[2] - 0.5 * c2 + d2 / 12.0


@njit(cache=True)
def rk_stage_state(h, p, R, W, K, s, ps, Rs, Ws, xis):
    """RKMK stage s state from stage s−1 slopes K[s−1] (12,) = [ṗ, ξ̇, Ẇ]: ξ_s = h K^ξ,
    R_s = exp(ξ_s) R, p_s = p + h K^p, W_s = W + h K^W (h = 0 for the first stage)."""
    for r in range(3):
        if s == 0:
            xis[r] = 0.0
            ps[r] = p[r]
        else:
            xis[r] = h * K[s - 1, 3 + r]
            ps[r] = p[r] + h * K[s - 1, r]
    for c in range(6):
        Ws[c] = W[c] if s == 0 else W[c] + h * K[s - 1, 6 + c]
    exp_left(xis[0], xis[1], xis[2], R, Rs)


@njit(cache=True)
def rk_stage_slopes(xis, Ws, Wds, K, s):
    """K[s] = [V_s, dexp⁻¹_{ξ_s}(Ω_s), Ẇ_s]."""
    om = np.empty(3)
    out = np.empty(3)
    for r in range(3):
        K[s, r] = Ws[r]
        om[r] = Ws[3 + r]
    dexp_inv(xis, om, out)
    for r in range(3):
        K[s, 3 + r] = out[r]
    for c in range(6):
        K[s, 6 + c] = Wds[c]


@njit(cache=True)
def rk4_finish(dt, p, R, W, K, p_out, R_out, W_out):
    """Combine the four RKMK4 slopes: y + dt/6 (K0 + 2 K1 + 2 K2 + K3) on (p, ξ, W)."""
    xi = np.empty(3)
    for r in range(3):
        p_out[r] = p[r] + dt / 6.0 * (K[0, r] + 2.0 * K[1, r] + 2.0 * K[2, r] + K[3, r])
        xi[r] = dt / 6.0 * (K[0, 3 + r] + 2.0 * K[1, 3 + r] + 2.0 * K[2, 3 + r] + K[3, 3 + r])
    for c in range(6):
        W_out[c] = W[c] + dt / 6.0 * (
            K[0, 6 + c] + 2.0 * K[1, 6 + c] + 2.0 * K[2, 6 + c] + K[3, 6 + c]
        )
    exp_left(xi[0], xi[1], xi[2], R, R_out)


@njit(cache=True)
def saturate(cmd, force_max, out):
    """out = clip(cmd, −force_max, force_max) (6,); ERR_FORCE_NONFINITE on NaN/Inf input."""
    s = 0.0
    for i in range(6):
        s += cmd[i]
    if not math.isfinite(s):
        return ERR_FORCE_NONFINITE
    for i in range(6):
        out[i] = min(force_max[i], max(-force_max[i], cmd[i]))
    return OK


@njit(cache=True)
def velocity_update(dt, W, Wd, out):
    """out = W + dt Ẇ (6,)."""
    for c in range(6):
        out[c] = W[c] + dt * Wd[c]

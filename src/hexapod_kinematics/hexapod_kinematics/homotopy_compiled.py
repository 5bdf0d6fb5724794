"""Compiled kernels of the all-solutions direct kinematics: Study-parameter equations and a
predictor-corrector path tracker in complex arithmetic (numba, complex128).

The model, the homotopies and why they give every solution are in ``assembly_modes``; this
module is the arithmetic. Unknowns: z = (x0, x1, x2, x3, y0, y1, y2, y3) ∈ C⁸, the Study
parameters of the platform pose (x the rotation quaternion, y = ½ t x with t the translation),
taken projectively on the affine chart v·z = 1. Equations, with a_i, b_i ∈ C³ and r_i = ρ_i²:

    F_i(z) = c_i N − 2 aᵢᵀ R̃(x) b_i + 4 y·y + 4 [y0 x⃗·(a_i − b_i) − x0 y⃗·(a_i − b_i)
             + y⃗·(x⃗ × (a_i + b_i))],   i = 1..6
    S(z)   = x·y                     (Study quadric: t is a pure quaternion)
    v·z − 1                          (the chart)

with N = x·x, c_i = a_i·a_i + b_i·b_i − r_i and R̃(x) = N R(x) the rotation matrix of the
quaternion x without its division by N. F_i = N (‖R b_i + t − a_i‖² − ρ_i²): the leg equation
of Merlet eq. 3.10 multiplied by N, a quadric in z (``assembly_modes`` docstring). All products
are the complex bilinear ones (no conjugation), so the equations are polynomials in z.

Two homotopies share the tracker (``mode``):

* ``MODE_PARAMETER``: H(z, t) = F(z; p(s(t))) with p(s) = P0 + s dP (dP = P1 − P0) and
  s(t) = γ t / (1 + (γ − 1) t), the gamma trick for parameter homotopies: s(1) = 1 (the start
  instance P1, whose solutions are known), s(0) = 0 (the target P0); a random complex γ makes the
  path in the parameter line miss its finitely many singular points with probability one.
* ``MODE_TOTAL_DEGREE``: H(z, t) = (1 − t) F(z; P0) + γ t G(z), G_k = z_k² − z_0² (k = 1..7),
  whose 2⁷ = 128 solutions z = (1, ±1, ..., ±1) (scaled onto the chart) are the start points.

Tracker: t from 1 to 0; a 4th-order Runge-Kutta predictor on dz/dt = −H_z⁻¹ H_t, a Newton
corrector at the new t (at most ``MAX_CORRECTOR`` iterations, each correction smaller than
``CONTRACTION`` times the last, converged below the tracking tolerance), the step halved on a
failed correction and doubled after ``GROW_AFTER`` successes. Paths whose endpoint is singular
(they go to x = 0, no displacement, or merge) slow down near t = 0; they are followed down to
``t_min`` and then classified by the caller from the endpoint Newton (``refine``).

The 8x8 complex solve (partial pivoting) is written by hand, as the real 6x6 of ``primitives``
(inside numba, ``np.linalg`` would need scipy's LAPACK bindings).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from hexapod_kinematics.primitives import cross, solve_complex

N_VARS = 8
N_LEGS = 6
N_PARAMS = 7  # per leg: a (3), b (3), r = ρ² (1)

MODE_PARAMETER = 0
MODE_TOTAL_DEGREE = 1

# Path status codes (``track_paths``).
PATH_REACHED = 0  # tracked to t = 0
PATH_TMIN = 1  # stopped at t_min: singular or infinite endpoint (the caller decides)
PATH_STEP_FAILED = 2  # step size fell below h_min before t_min
PATH_MAX_STEPS = 3
PATH_NONFINITE = 4
PATH_STATUS = ('reached', 't_min', 'step_failed', 'max_steps', 'nonfinite')

# Tracker settings (``settings`` array indices).
S_H0 = 0  # first step in t
S_HMAX = 1
S_HMIN = 2
S_TMIN = 3
S_TOL = 4  # corrector tolerance, relative to 1 + ‖z‖∞
S_MAX_STEPS = 5
N_SETTINGS = 6
MAX_CORRECTOR = 3
CONTRACTION = 0.25
GROW_AFTER = 4


def default_settings() -> np.ndarray:
    """The tracker settings used by ``assembly_modes`` (float64, ``N_SETTINGS``)."""
    s = np.zeros(N_SETTINGS)
    s[S_H0] = 0.02
    s[S_HMAX] = 0.1
    s[S_HMIN] = 1e-13
    s[S_TMIN] = 1e-11
    s[S_TOL] = 1e-10
    s[S_MAX_STEPS] = 20000
    return s


@njit(cache=True)
def leg_equation(z, P, i, grad):
    """F_i(z) (module docstring) for leg i of the parameters P (6, 7); its gradient in z into
    ``grad`` (8,)."""
    x0, x1, x2, x3 = z[0], z[1], z[2], z[3]
    y0, y1, y2, y3 = z[4], z[5], z[6], z[7]
    a0, a1, a2 = P[i, 0], P[i, 1], P[i, 2]
    b0, b1, b2 = P[i, 3], P[i, 4], P[i, 5]
    r = P[i, 6]
    xx = x1 * x1 + x2 * x2 + x3 * x3
    N = x0 * x0 + xx
    c = a0 * a0 + a1 * a1 + a2 * a2 + b0 * b0 + b1 * b1 + b2 * b2 - r
    ab = a0 * b0 + a1 * b1 + a2 * b2
    xa = x1 * a0 + x2 * a1 + x3 * a2
    xb = x1 * b0 + x2 * b1 + x3 * b2
    # x⃗ × b and a·(x⃗ × b)
    cb0, cb1, cb2 = cross(x1, x2, x3, b0, b1, b2)
    a_xb = a0 * cb0 + a1 * cb1 + a2 * cb2
    aRb = (x0 * x0 - xx) * ab + 2.0 * xa * xb + 2.0 * x0 * a_xb
    d0, d1, d2 = a0 - b0, a1 - b1, a2 - b2
    s0, s1, s2 = a0 + b0, a1 + b1, a2 + b2
    xs0, xs1, xs2 = cross(x1, x2, x3, s0, s1, s2)  # x⃗ × s
    xd = x1 * d0 + x2 * d1 + x3 * d2
    yd = y1 * d0 + y2 * d1 + y3 * d2
    yy = y0 * y0 + y1 * y1 + y2 * y2 + y3 * y3
    bil = y0 * xd - x0 * yd + y1 * xs0 + y2 * xs1 + y3 * xs2
    F = c * N - 2.0 * aRb + 4.0 * yy + 4.0 * bil
    # b × a (for ∂ aRb / ∂x⃗) and s × y⃗ (for ∂ bil / ∂x⃗)
    ba0, ba1, ba2 = cross(b0, b1, b2, a0, a1, a2)
    sy0, sy1, sy2 = cross(s0, s1, s2, y1, y2, y3)
    grad[0] = 2.0 * c * x0 - 2.0 * (2.0 * x0 * ab + 2.0 * a_xb) - 4.0 * yd
    grad[1] = (
        2.0 * c * x1
        - 2.0 * (-2.0 * x1 * ab + 2.0 * a0 * xb + 2.0 * b0 * xa + 2.0 * x0 * ba0)
        + 4.0 * (y0 * d0 + sy0)
    )
    grad[2] = (
        2.0 * c * x2
        - 2.0 * (-2.0 * x2 * ab + 2.0 * a1 * xb + 2.0 * b1 * xa + 2.0 * x0 * ba1)
        + 4.0 * (y0 * d1 + sy1)
    )
    grad[3] = (
        2.0 * c * x3
        - 2.0 * (-2.0 * x3 * ab + 2.0 * a2 * xb + 2.0 * b2 * xa + 2.0 * x0 * ba2)
        + 4.0 * (y0 * d2 + sy2)
    )
    grad[4] = 8.0 * y0 + 4.0 * xd
    grad[5] = 8.0 * y1 + 4.0 * (-x0 * d0 + xs0)
    grad[6] = 8.0 * y2 + 4.0 * (-x0 * d1 + xs1)
    grad[7] = 8.0 * y3 + 4.0 * (-x0 * d2 + xs2)
    return F


@njit(cache=True)
def leg_equation_dp(z, P, dP, i):
    """The derivative of F_i(z; P + s dP) with respect to s (the parameters' direction dP)."""
    x0, x1, x2, x3 = z[0], z[1], z[2], z[3]
    y0, y1, y2, y3 = z[4], z[5], z[6], z[7]
    a0, a1, a2 = P[i, 0], P[i, 1], P[i, 2]
    b0, b1, b2 = P[i, 3], P[i, 4], P[i, 5]
    xx = x1 * x1 + x2 * x2 + x3 * x3
    N = x0 * x0 + xx
    q = x0 * x0 - xx
    xa = x1 * a0 + x2 * a1 + x3 * a2
    xb = x1 * b0 + x2 * b1 + x3 * b2
    # R̃ b = q b + 2 (x⃗·b) x⃗ + 2 x0 x⃗ × b ;  R̃ᵀ a = q a + 2 (x⃗·a) x⃗ + 2 x0 a × x⃗
    xb0, xb1, xb2 = cross(x1, x2, x3, b0, b1, b2)
    ax0, ax1, ax2 = cross(a0, a1, a2, x1, x2, x3)
    Rb0 = q * b0 + 2.0 * xb * x1 + 2.0 * x0 * xb0
    Rb1 = q * b1 + 2.0 * xb * x2 + 2.0 * x0 * xb1
    Rb2 = q * b2 + 2.0 * xb * x3 + 2.0 * x0 * xb2
    Ra0 = q * a0 + 2.0 * xa * x1 + 2.0 * x0 * ax0
    Ra1 = q * a1 + 2.0 * xa * x2 + 2.0 * x0 * ax1
    Ra2 = q * a2 + 2.0 * xa * x3 + 2.0 * x0 * ax2
    yx0, yx1, yx2 = cross(y1, y2, y3, x1, x2, x3)  # y⃗ × x⃗
    w0 = y0 * x1 - x0 * y1
    w1 = y0 * x2 - x0 * y2
    w2 = y0 * x3 - x0 * y3
    ga0 = 2.0 * N * a0 - 2.0 * Rb0 + 4.0 * (w0 + yx0)
    ga1 = 2.0 * N * a1 - 2.0 * Rb1 + 4.0 * (w1 + yx1)
    ga2 = 2.0 * N * a2 - 2.0 * Rb2 + 4.0 * (w2 + yx2)
    gb0 = 2.0 * N * b0 - 2.0 * Ra0 + 4.0 * (-w0 + yx0)
    gb1 = 2.0 * N * b1 - 2.0 * Ra1 + 4.0 * (-w1 + yx1)
    gb2 = 2.0 * N * b2 - 2.0 * Ra2 + 4.0 * (-w2 + yx2)
    return (
        ga0 * dP[i, 0]
        + ga1 * dP[i, 1]
        + ga2 * dP[i, 2]
        + gb0 * dP[i, 3]
        + gb1 * dP[i, 4]
        + gb2 * dP[i, 5]
        - N * dP[i, 6]
    )


@njit(cache=True)
def target_system(z, P, v, H, J, g):
    """The system at the parameters P: H (8,) = (F_1..F_6, S, v·z − 1), J (8, 8) = ∂H/∂z;
    g (8,) complex scratch."""
    for i in range(N_LEGS):
        H[i] = leg_equation(z, P, i, g)
        for k in range(N_VARS):
            J[i, k] = g[k]
    H[6] = z[0] * z[4] + z[1] * z[5] + z[2] * z[6] + z[3] * z[7]
    for k in range(4):
        J[6, k] = z[k + 4]
        J[6, k + 4] = z[k]
    s = -1.0 + 0.0j
    for k in range(N_VARS):
        s += v[k] * z[k]
        J[7, k] = v[k]
    H[7] = s


@njit(cache=True)
def homotopy(z, t, mode, P0, dP, gamma, v, W, H, J, Ht):
    """H(z, t) (8,), ∂H/∂z (8, 8) and ∂H/∂t (8,) of the homotopy ``mode`` (module docstring);
    W (15, 9) complex scratch: rows 0-5 the parameters at s(t), row 6 a gradient, rows 7-14 the
    augmented matrix of ``solve_complex``; ``track_paths`` allocates it once."""
    g = W[6, :8]
    if mode == MODE_PARAMETER:
        Ps = W[0:6, 0:7]
        den = 1.0 + (gamma - 1.0) * t
        s = gamma * t / den
        ds = gamma / (den * den)
        for i in range(N_LEGS):
            for k in range(N_PARAMS):
                Ps[i, k] = P0[i, k] + s * dP[i, k]
        target_system(z, Ps, v, H, J, g)
        for i in range(N_LEGS):
            Ht[i] = leg_equation_dp(z, Ps, dP, i) * ds
        Ht[6] = 0.0
        Ht[7] = 0.0
        return
    target_system(z, P0, v, H, J, g)
    w = 1.0 - t
    z0 = z[0]
    for k in range(7):
        zk = z[k + 1]
        G = zk * zk - z0 * z0
        Ht[k] = -H[k] + gamma * G
        H[k] = w * H[k] + gamma * t * G
        for j in range(N_VARS):
            J[k, j] = w * J[k, j]
        J[k, k + 1] += gamma * t * 2.0 * zk
        J[k, 0] -= gamma * t * 2.0 * z0
    Ht[7] = 0.0


@njit(cache=True)
def _norm_inf(a):
    m = 0.0
    for k in range(a.shape[0]):
        m = max(m, abs(a[k]))
    return m


@njit(cache=True)
def _velocity(z, t, mode, P0, dP, gamma, v, W, H, J, Ht, out):
    """dz/dt = −H_z⁻¹ H_t into ``out``; returns the solve status."""
    homotopy(z, t, mode, P0, dP, gamma, v, W, H, J, Ht)
    for k in range(N_VARS):
        Ht[k] = -Ht[k]
    return solve_complex(J, Ht, out, N_VARS, W[7:15, :])


@njit(cache=True)
def _correct(z, t, mode, P0, dP, gamma, v, W, H, J, Ht, dz, tol, max_iter):
    """Newton on H(·, t) from z (in place). Returns the iterations used (>= 1), or −1 if the
    corrections do not contract or do not reach ``tol`` (relative to 1 + ‖z‖∞)."""
    last = np.inf
    for it in range(max_iter):
        homotopy(z, t, mode, P0, dP, gamma, v, W, H, J, Ht)
        if solve_complex(J, H, dz, N_VARS, W[7:15, :]) != 0:
            return -1
        step = _norm_inf(dz)
        if not np.isfinite(step) or (it > 0 and not step < CONTRACTION * last):
            return -1
        for k in range(N_VARS):
            z[k] -= dz[k]
        if step <= tol * (1.0 + _norm_inf(z)):
            return it + 1
        last = step
    return -1


@njit(cache=True)
def track_path(z, mode, P0, dP, gamma, v, settings, result, W):
    """Follow one path from t = 1 (z, overwritten with the endpoint) toward t = 0.

    result (3,) float: status (``PATH_*``), steps taken (accepted + rejected), t reached.
    W: the scratch of ``homotopy``."""
    H = np.empty(N_VARS, dtype=np.complex128)
    J = np.empty((N_VARS, N_VARS), dtype=np.complex128)
    Ht = np.empty(N_VARS, dtype=np.complex128)
    k1 = np.empty(N_VARS, dtype=np.complex128)
    k2 = np.empty(N_VARS, dtype=np.complex128)
    k3 = np.empty(N_VARS, dtype=np.complex128)
    k4 = np.empty(N_VARS, dtype=np.complex128)
    zs = np.empty(N_VARS, dtype=np.complex128)
    zn = np.empty(N_VARS, dtype=np.complex128)
    dz = np.empty(N_VARS, dtype=np.complex128)
    h = settings[S_H0]
    h_max = settings[S_HMAX]
    h_min = settings[S_HMIN]
    t_min = settings[S_TMIN]
    tol = settings[S_TOL]
    max_steps = int(settings[S_MAX_STEPS])
    t = 1.0
    steps = 0
    successes = 0
    status = PATH_REACHED
    while t > 0.0:
        if steps >= max_steps:
            status = PATH_MAX_STEPS
            break
        if t <= t_min:
            status = PATH_TMIN
            break
        dt = min(h, t)
        t_new = t - dt
        if t_new < 1e-3 * t_min:
            t_new = 0.0
            dt = t
        steps += 1
        ok = _velocity(z, t, mode, P0, dP, gamma, v, W, H, J, Ht, k1) == 0
        if ok:
            for k in range(N_VARS):
                zs[k] = z[k] - 0.5 * dt * k1[k]
            ok = _velocity(zs, t - 0.5 * dt, mode, P0, dP, gamma, v, W, H, J, Ht, k2) == 0
        if ok:
            for k in range(N_VARS):
                zs[k] = z[k] - 0.5 * dt * k2[k]
            ok = _velocity(zs, t - 0.5 * dt, mode, P0, dP, gamma, v, W, H, J, Ht, k3) == 0
        if ok:
            for k in range(N_VARS):
                zs[k] = z[k] - dt * k3[k]
            ok = _velocity(zs, t_new, mode, P0, dP, gamma, v, W, H, J, Ht, k4) == 0
        if ok:
            for k in range(N_VARS):
                zn[k] = z[k] - dt * (k1[k] + 2.0 * k2[k] + 2.0 * k3[k] + k4[k]) / 6.0
            ok = (
                _correct(zn, t_new, mode, P0, dP, gamma, v, W, H, J, Ht, dz, tol, MAX_CORRECTOR)
                > 0
            )
        if ok:
            for k in range(N_VARS):
                z[k] = zn[k]
            t = t_new
            successes += 1
            if successes >= GROW_AFTER:
                h = min(2.0 * h, h_max)
                successes = 0
        else:
            successes = 0
            h *= 0.5
            if h < h_min and t > t_min:
                status = PATH_STEP_FAILED
                break
    for k in range(N_VARS):
        if not np.isfinite(z[k].real) or not np.isfinite(z[k].imag):
            status = PATH_NONFINITE
    result[0] = status
    result[1] = steps
    result[2] = t


@njit(cache=True)
def track_paths(Z, mode, P0, dP, gamma, v, settings, results):
    """``track_path`` for every row of Z (n, 8), in place; results (n, 3)."""
    W = np.zeros((15, 9), dtype=np.complex128)
    for p in range(Z.shape[0]):
        track_path(Z[p], mode, P0, dP, gamma, v, settings, results[p], W)


@njit(cache=True)
def refine(Z, P, v, max_iter, out):
    """Newton on the target system at P from each row of Z (n, 8), in place.

    out (n, 4) float: iterations, last correction ‖Δz‖∞ (relative to 1 + ‖z‖∞), max |H|, and 1.0
    if the Jacobian at the result is numerically singular."""
    H = np.empty(N_VARS, dtype=np.complex128)
    J = np.empty((N_VARS, N_VARS), dtype=np.complex128)
    dz = np.empty(N_VARS, dtype=np.complex128)
    W = np.zeros((15, 9), dtype=np.complex128)
    g = W[6, :8]
    M = W[7:15, :]
    for p in range(Z.shape[0]):
        z = Z[p]
        last = np.inf
        iterations = 0
        singular = 0.0
        while iterations < max_iter:
            iterations += 1
            target_system(z, P, v, H, J, g)
            if solve_complex(J, H, dz, N_VARS, M) != 0:
                singular = 1.0
                break
            step = _norm_inf(dz) / (1.0 + _norm_inf(z))
            for k in range(N_VARS):
                z[k] -= dz[k]
            last = step
            if not step > 1e-15:
                break
        target_system(z, P, v, H, J, g)
        if solve_complex(J, H, dz, N_VARS, M) != 0:
            singular = 1.0
        out[p, 0] = iterations
        out[p, 1] = last
        out[p, 2] = _norm_inf(H)
        out[p, 3] = singular


@njit(cache=True)
def leg_residuals(Z, P, out):
    """|F_i(z)| / |x·x| for every row of Z (n, 8) and leg i: out (n, 6) = |ρ_i(z)² − ρ_i²| in the
    units² of P (for a real pose, the leg-length error times ρ_i(z) + ρ_i)."""
    g = np.empty(N_VARS, dtype=np.complex128)
    for p in range(Z.shape[0]):
        z = Z[p]
        N = z[0] * z[0] + z[1] * z[1] + z[2] * z[2] + z[3] * z[3]
        for i in range(N_LEGS):
            out[p, i] = abs(leg_equation(z, P, i, g)) / abs(N)

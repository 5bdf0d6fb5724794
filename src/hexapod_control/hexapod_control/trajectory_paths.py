"""Planned platform motions as ``hexapod_kinematics.path.Path`` objects, and the SO(3) mapping.

Every motion is planned in six coordinates q = (p, φ): p (3,) m is the position of the platform
origin C in the base frame, and φ (3,) rad is a rotation vector *relative to the orientation R₀
at the start of the motion (or of the waypoint interval)*, expressed in the base frame:

    R(t) = exp(φ(t)^) R₀,    φ(0) = 0,    φ(T) = log(R_target R₀ᵀ).

(φ = R₀ θ where θ = log(R₀ᵀ R_target) is the rotation vector of the start-to-target rotation in
the start platform frame; the base-frame form puts the rotational limits on base axes, like the
translational ones.) Large rotations are exact: R(T) = R_target up to rounding for any angle
< π, with no Euler-angle interpolation.

Twist and acceleration output (base frame, DESIGN.md): V_C = ṗ, a_C = p̈ and

    Ω = J_l(φ) φ̇,                                   (left Jacobian of SO(3))
    α = Ω̇ = J_l(φ) φ̈ + (d/dt J_l(φ)) φ̇,

with J_l(φ) = I + a(θ) φ^ + b(θ) φ^², a = (1 − cos θ)/θ², b = (θ − sin θ)/θ³, θ = ‖φ‖
(Barfoot, *State Estimation for Robotics*, eq. 7.86; Solà et al., *A micro Lie theory*, eq. 145).
This is exact for every motion, including one preempted while rotating, where φ(t) does not keep
a fixed axis. Two facts make it work:

* J_l(0) = I and (d/dt J_l)(0) φ̇ = ½ φ̇ × φ̇ = 0, so at the start of a motion Ω = φ̇ and α = φ̈:
  the planner takes the current (Ω, α) as the initial (φ̇, φ̈) and the reference is continuous
  in pose, twist and acceleration across every command boundary.
* When φ(t) keeps a fixed axis (every move from rest, by Ruckig's phase synchronisation),
  J_l(φ) φ̇ = φ̇ and the extra term vanishes, so Ω = φ̇, α = φ̈ exactly and the per-axis rotational
  limits hold for Ω itself. Otherwise the per-axis limits hold for φ̇, φ̈, φ⃛ and Ω differs from φ̇
  by at most (θ/2)‖φ̇‖ per component (‖J_l(φ) − I‖₂ ≤ θ/2: on the plane ⊥ φ, J_l acts as the
  complex mean (1/θ)∫₀^θ e^{is} ds, whose distance to 1 is at most the mean of 2 sin(s/2) ≤ s).

Speed bound (``Path.speed_bound``), a proof rather than an estimate:
  ‖V_C‖ ≤ (Σ_i sup|ṗ_i|²)^½ and ‖Ω‖ = ‖J_l(φ) φ̇‖ ≤ ‖φ̇‖ ≤ (Σ_i sup|φ̇_i|²)^½, because the
  singular values of J_l(φ) are 1 (along φ) and 2|sin(θ/2)|/θ ≤ 1 (twice, on the plane ⊥ φ).
  The per-axis sups are exact maxima of the piecewise-polynomial velocity (Ruckig: per phase of
  constant jerk, v is quadratic; waypoints: Bernstein-coefficient bounds of the quartic velocity),
  inflated by a relative 1e-9 for rounding.

Three path types: ``HoldPath`` (at rest), ``RuckigPath`` (a Ruckig trajectory: point-to-point
moves and halts) and ``WaypointPath`` (quintic Hermite interpolation through timed waypoints).
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence

import numpy as np

from hexapod_kinematics.path import GENERAL, STRAIGHT, PathSample, PathSegment
from hexapod_kinematics.rotations import log_so3

SPEED_BOUND_INFLATION = 1e-9
"""Relative margin added to the exact per-axis velocity maxima against rounding."""
STRAIGHT_TOLERANCE = 1e-10
"""m: a segment is STRAIGHT only if its proven distance to the line p_start→p_end is below this."""
ROTATION_SNAP = 1e-12
"""rad: a relative rotation smaller than this is taken as none (the orientation is held)."""

_SERIES_LIMIT2 = 0.25  # θ² below which the series of a, b, a'/θ, b'/θ are used (θ < 0.5)


def _series(coefficients: Sequence[float], t2: float) -> float:
    out = 0.0
    for c in reversed(coefficients):
        out = out * t2 + c
    return out


# a(θ) = Σ (−1)^k θ^2k/(2k+2)!, b(θ) = Σ (−1)^k θ^2k/(2k+3)!, and their derivatives over θ.
_A = [(-1) ** k / math.factorial(2 * k + 2) for k in range(8)]
_B = [(-1) ** k / math.factorial(2 * k + 3) for k in range(8)]
_DA = [(-1) ** k * 2 * k / math.factorial(2 * k + 2) for k in range(1, 9)]
_DB = [(-1) ** k * 2 * k / math.factorial(2 * k + 3) for k in range(1, 9)]
_SINC = [(-1) ** k / math.factorial(2 * k + 1) for k in range(8)]
# 1/θ² − cot(θ/2)/(2θ) = 1/12 + θ²/720 + θ⁴/30240 + θ⁶/1209600 + ...
_GINV = [1.0 / 12.0, 1.0 / 720.0, 1.0 / 30240.0, 1.0 / 1209600.0, 1.0 / 47900160.0]
# Per-tick path, unrolled to θ^12; at θ = 0.5 the first neglected term of each series is below
# 1e-16 of its value.
_A0, _A1, _A2, _A3, _A4, _A5, _A6 = _A[:7]
_B0, _B1, _B2, _B3, _B4, _B5, _B6 = _B[:7]
_DA0, _DA1, _DA2, _DA3, _DA4, _DA5, _DA6 = _DA[:7]
_DB0, _DB1, _DB2, _DB3, _DB4, _DB5, _DB6 = _DB[:7]
_S0, _S1, _S2, _S3, _S4, _S5, _S6 = _SINC[:7]


def jl_coefficients(theta2: float) -> tuple[float, float, float, float]:
    """(a, b, a'(θ)/θ, b'(θ)/θ) of J_l = I + a φ^ + b φ^² at θ² = ``theta2`` (rad²).

    a = (1 − cos θ)/θ², b = (θ − sin θ)/θ³; series below θ = 0.5 (truncation < 2e-16 relative),
    where the closed forms of the derivatives lose digits to cancellation.
    """
    x = theta2
    if x < _SERIES_LIMIT2:
        return (
            _A0 + x * (_A1 + x * (_A2 + x * (_A3 + x * (_A4 + x * (_A5 + x * _A6))))),
            _B0 + x * (_B1 + x * (_B2 + x * (_B3 + x * (_B4 + x * (_B5 + x * _B6))))),
            _DA0 + x * (_DA1 + x * (_DA2 + x * (_DA3 + x * (_DA4 + x * (_DA5 + x * _DA6))))),
            _DB0 + x * (_DB1 + x * (_DB2 + x * (_DB3 + x * (_DB4 + x * (_DB5 + x * _DB6))))),
        )
    th = math.sqrt(x)
    s, c = math.sin(th), math.cos(th)
    t3 = x * th
    t4 = x * x
    return (
        (1.0 - c) / x,
        (th - s) / t3,
        s / t3 - 2.0 * (1.0 - c) / t4,
        (1.0 - c) / t4 - 3.0 * (th - s) / (t4 * th),
    )


def omega_alpha(phi, phid, phidd) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """(Ω, α) of R(t) = exp(φ(t)^) R₀ from (φ, φ̇, φ̈), each a 3-sequence; base frame, rad/s, rad/s².

    Ω = J_l(φ) φ̇ and α = J_l(φ) φ̈ + ȧ (φ×φ̇) + ḃ φ×(φ×φ̇) + b φ̇×(φ×φ̇), with ȧ = (a'/θ)(φ·φ̇) and
    ḃ = (b'/θ)(φ·φ̇) (the derivative of J_l = I + a φ^ + b φ^² along the motion, applied to φ̇).
    Plain floats, unrolled: this runs once per tick.
    """
    x, y, z = phi[0], phi[1], phi[2]
    u, v, w = phid[0], phid[1], phid[2]
    f, g, h = phidd[0], phidd[1], phidd[2]
    a, b, da, db = jl_coefficients(x * x + y * y + z * z)
    # c1 = φ × φ̇, c2 = φ × c1, d1 = φ × φ̈, d2 = φ × d1, e = φ̇ × c1
    c1x, c1y, c1z = y * w - z * v, z * u - x * w, x * v - y * u
    c2x, c2y, c2z = y * c1z - z * c1y, z * c1x - x * c1z, x * c1y - y * c1x
    d1x, d1y, d1z = y * h - z * g, z * f - x * h, x * g - y * f
    d2x, d2y, d2z = y * d1z - z * d1y, z * d1x - x * d1z, x * d1y - y * d1x
    ex, ey, ez = v * c1z - w * c1y, w * c1x - u * c1z, u * c1y - v * c1x
    sdot = x * u + y * v + z * w
    ka, kb = da * sdot, db * sdot
    omega = (u + a * c1x + b * c2x, v + a * c1y + b * c2y, w + a * c1z + b * c2z)
    alpha = (
        f + a * d1x + b * d2x + ka * c1x + kb * c2x + b * ex,
        g + a * d1y + b * d2y + ka * c1y + kb * c2y + b * ey,
        h + a * d1z + b * d2z + ka * c1z + kb * c2z + b * ez,
    )
    return omega, alpha


def left_jacobian(phi) -> np.ndarray:
    """(3, 3) J_l(φ): Ω = J_l(φ) φ̇ for R = exp(φ^) R₀ (base-frame angular velocity)."""
    phi = np.asarray(phi, dtype=float)
    a, b, _, _ = jl_coefficients(float(phi @ phi))
    W = _hat(phi)
    return np.eye(3) + a * W + b * (W @ W)


def left_jacobian_inverse(phi) -> np.ndarray:
    """(3, 3) J_l(φ)⁻¹ = I − ½ φ^ + (1/θ² − cot(θ/2)/(2θ)) φ^², valid for θ = ‖φ‖ < 2π."""
    phi = np.asarray(phi, dtype=float)
    t2 = float(phi @ phi)
    if t2 < 0.01:
        g = _series(_GINV, t2)
    else:
        th = math.sqrt(t2)
        g = 1.0 / t2 - 1.0 / (2.0 * th * math.tan(0.5 * th))
    W = _hat(phi)
    return np.eye(3) - 0.5 * W + g * (W @ W)


def _hat(v) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def exp_rotation(phi) -> np.ndarray:
    """(3, 3) exp(φ^) by Rodrigues, from a 3-sequence of floats (rad); series near 0."""
    x, y, z = phi[0], phi[1], phi[2]
    t2 = x * x + y * y + z * z
    if t2 < _SERIES_LIMIT2:
        A = _S0 + t2 * (_S1 + t2 * (_S2 + t2 * (_S3 + t2 * (_S4 + t2 * (_S5 + t2 * _S6)))))
        B = _A0 + t2 * (_A1 + t2 * (_A2 + t2 * (_A3 + t2 * (_A4 + t2 * (_A5 + t2 * _A6)))))
    else:
        th = math.sqrt(t2)
        A = math.sin(th) / th
        B = (1.0 - math.cos(th)) / t2
    xx, yy, zz, xy, xz, yz = x * x, y * y, z * z, x * y, x * z, y * z
    return np.array(
        [
            [1.0 - B * (yy + zz), B * xy - A * z, B * xz + A * y],
            [B * xy + A * z, 1.0 - B * (xx + zz), B * yz - A * x],
            [B * xz - A * y, B * yz + A * x, 1.0 - B * (xx + yy)],
        ]
    )


def relative_rotation_vector(R_from: np.ndarray, R_to: np.ndarray) -> np.ndarray:
    """(3,) φ with exp(φ^) R_from = R_to, base frame, ‖φ‖ ≤ π; exactly 0 below ROTATION_SNAP."""
    phi = log_so3(R_to @ R_from.T)
    if float(phi @ phi) < ROTATION_SNAP * ROTATION_SNAP:
        return np.zeros(3)
    return phi


def _sample(p, R, v, omega, a, alpha) -> PathSample:
    return PathSample(
        position=np.array(p, dtype=float),
        rotation=R,
        twist=np.array((*v, *omega), dtype=float),
        acceleration=np.array((*a, *alpha), dtype=float),
    )


def _copy(sample: PathSample) -> PathSample:
    return PathSample(
        sample.position.copy(),
        sample.rotation.copy(),
        sample.twist.copy(),
        sample.acceleration.copy(),
    )


def at_rest(p: np.ndarray, R: np.ndarray) -> PathSample:
    """A PathSample at pose (p, R) with zero twist and acceleration."""
    return PathSample(np.array(p, dtype=float), np.array(R, dtype=float), np.zeros(6), np.zeros(6))


class HoldPath:
    """At rest at one pose: duration 0, one STRAIGHT (degenerate) segment, speed bound (0, 0)."""

    kind = 'hold'

    def __init__(self, p: np.ndarray, R: np.ndarray) -> None:
        self._end = at_rest(p, R)
        self._segments = (
            PathSegment(
                0.0, 0.0, STRAIGHT, self._end.position, self._end.position, self._end.rotation
            ),
        )

    @property
    def duration(self) -> float:
        return 0.0

    @property
    def segments(self) -> Sequence[PathSegment]:
        return self._segments

    @property
    def speed_bound(self) -> tuple[float, float]:
        return (0.0, 0.0)

    def sample(self, t: float) -> PathSample:
        return _copy(self._end)


# --- Ruckig trajectories -----------------------------------------------------------------------


def _profile_pieces(profile):
    """(duration, jerk, start acceleration, start velocity) of each constant-jerk phase."""
    pieces = []
    for sub in (profile.brake, profile, profile.accel):
        ts, js, accs, vels = sub.t, sub.j, sub.a, sub.v
        for k in range(len(ts)):
            if ts[k] > 0.0:
                pieces.append((ts[k], js[k], accs[k], vels[k]))
    return pieces


def _velocity_sup(profile) -> float:
    """Exact max |v| of one DOF's Ruckig profile: v is quadratic in each phase of constant jerk."""
    sup = abs(profile.v[0]) if len(profile.v) else 0.0
    for T, j, a0, v0 in _profile_pieces(profile):
        sup = max(sup, abs(v0), abs(v0 + a0 * T + 0.5 * j * T * T))
        if j != 0.0:
            tau = -a0 / j
            if 0.0 < tau < T:
                sup = max(sup, abs(v0 - 0.5 * a0 * a0 / j))
    return sup


def _straightness_error(profiles, q0, q1, v0, a0) -> float:
    """A proven bound (m) on the distance of the translation to the line q0→q1, inf if unknown.

    The three translational profiles are compared with the reference DOF r (largest
    displacement) scaled by c_i = Δ_i/Δ_r: with identical phase durations, the difference
    e_i(t) = p_i − p_i0 − c_i (p_r − p_r0) is piecewise cubic with jerks δj_k, so
    |δa| ≤ |δa₀| + Σ|δj_k| T_k =: A, |δv| ≤ |δv₀| + A T =: V and |e_i| ≤ V T.
    """
    delta = [q1[i] - q0[i] for i in range(3)]
    r = max(range(3), key=lambda i: abs(delta[i]))
    if delta[r] == 0.0:
        # No displacement: straight (a point) only if nothing moves at all.
        moving = any(
            v0[i] != 0.0 or a0[i] != 0.0 or any(p[1] != 0.0 for p in _profile_pieces(profiles[i]))
            for i in range(3)
        )
        return math.inf if moving else 0.0
    ref = _profile_pieces(profiles[r])
    total_t = sum(p[0] for p in ref)
    worst = 0.0
    for i in range(3):
        if i == r:
            continue
        c = delta[i] / delta[r]
        pieces = _profile_pieces(profiles[i])
        if delta[i] == 0.0 and not pieces:
            pieces = [(p[0], 0.0, 0.0, 0.0) for p in ref]
        if len(pieces) != len(ref):
            return math.inf
        A = abs(a0[i] - c * a0[r])
        for (T, j, _, _), (T_ref, j_ref, _, _) in zip(pieces, ref, strict=True):
            if abs(T - T_ref) > 1e-12 * max(1.0, total_t):
                return math.inf
            A += abs(j - c * j_ref) * T
        V = abs(v0[i] - c * v0[r]) + A * total_t
        worst = max(worst, V * total_t)
    return worst


class RuckigPath:
    """A Ruckig trajectory in q = (p, φ) mapped to SE(3): a point-to-point move or a halt.

    ``sample`` is exact: Ruckig's ``Trajectory.at_time`` (the planned jerk-limited polynomials)
    mapped through R = exp(φ^) R₀ and the left Jacobian (module docstring). At and after the end
    it returns the final pose exactly, at rest.
    """

    def __init__(
        self,
        trajectory,
        p_start: np.ndarray,
        R_start: np.ndarray,
        p_end: np.ndarray | None,
        R_end: np.ndarray | None,
        kind: str,
        q0: Sequence[float],
        v0: Sequence[float],
        a0: Sequence[float],
    ) -> None:
        self.kind = kind
        self._traj = trajectory
        self._duration = float(trajectory.duration)
        self._R0 = np.array(R_start, dtype=float)
        q_end = trajectory.at_time(self._duration)[0]
        if p_end is None:
            p_end = np.array(q_end[:3])
        if R_end is None:
            R_end = exp_rotation(q_end[3:]) @ self._R0
        self._end = at_rest(p_end, R_end)
        # speed_bound and segments read Ruckig's profiles (≈50 µs): computed on first use, so a
        # generator that replans every tick without a validator does not pay for them.
        self._p_start = np.array(p_start, dtype=float)
        self._boundary = (list(q0), list(q_end), list(v0), list(a0))
        self._speed_bound: tuple[float, float] | None = None
        self._segments: tuple[PathSegment, ...] | None = None

    def _classify(self) -> PathSegment:
        profiles = self._traj.profiles[0]
        q0, q_end, v0, a0 = self._boundary
        p_start = self._p_start
        rotation_still = all(
            q0[i] == 0.0
            and q_end[i] == 0.0
            and v0[i] == 0.0
            and a0[i] == 0.0
            and all(p[1] == 0.0 for p in _profile_pieces(profiles[i]))
            for i in range(3, 6)
        )
        straight = rotation_still and _straightness_error(profiles, q0, q_end, v0, a0) <= (
            STRAIGHT_TOLERANCE
        )
        if straight:
            # Monotone: C stays between p_start and p_end (no overshoot beyond either end).
            extrema = self._traj.position_extrema
            for i in range(3):
                lo, hi = min(q0[i], q_end[i]), max(q0[i], q_end[i])
                if extrema[i].min < lo - 1e-12 or extrema[i].max > hi + 1e-12:
                    straight = False
        if straight:
            return PathSegment(
                0.0,
                self._duration,
                STRAIGHT,
                np.array(p_start, dtype=float),
                self._end.position.copy(),
                self._R0.copy(),
            )
        return PathSegment(0.0, self._duration, GENERAL)

    @property
    def duration(self) -> float:
        return self._duration

    @property
    def segments(self) -> Sequence[PathSegment]:
        if self._segments is None:
            self._segments = (self._classify(),)
        return self._segments

    @property
    def speed_bound(self) -> tuple[float, float]:
        if self._speed_bound is None:
            sups = [_velocity_sup(p) for p in self._traj.profiles[0]]
            k = 1.0 + SPEED_BOUND_INFLATION
            self._speed_bound = (
                k * math.sqrt(sups[0] ** 2 + sups[1] ** 2 + sups[2] ** 2),
                k * math.sqrt(sups[3] ** 2 + sups[4] ** 2 + sups[5] ** 2),
            )
        return self._speed_bound

    @property
    def end(self) -> PathSample:
        """The final pose, at rest."""
        return _copy(self._end)

    def sample(self, t: float) -> PathSample:
        if t >= self._duration:
            return _copy(self._end)
        q, qd, qdd = self._traj.at_time(t if t > 0.0 else 0.0)
        phi = q[3:]
        omega, alpha = omega_alpha(phi, qd[3:], qdd[3:])
        R = exp_rotation(phi) @ self._R0
        return _sample(q[:3], R, qd[:3], omega, qdd[:3], alpha)


# --- Quintic waypoint interpolation ------------------------------------------------------------


def quintic_coefficients(h, q0, v0, a0, q1, v1, a1) -> np.ndarray:
    """(N, D, 6) coefficients d_k of q(s) = Σ d_k s^k, s = τ/h ∈ [0, 1], matching position,
    velocity and acceleration at both ends (quintic Hermite).

    h (N,) s, the interval lengths; q0, v0, a0, q1, v1, a1 (N, D): the D DOFs' position,
    velocity and acceleration at the start and end of each interval (SI units).
    """
    h = np.asarray(h, dtype=float)[..., None]
    q0, v0, a0, q1, v1, a1 = (np.asarray(x, dtype=float) for x in (q0, v0, a0, q1, v1, a1))
    V0, V1 = v0 * h, v1 * h
    A0, A1 = a0 * h * h, a1 * h * h
    D = q1 - q0
    return np.stack(
        [
            q0,
            V0,
            0.5 * A0,
            10.0 * D - 6.0 * V0 - 4.0 * V1 - 1.5 * A0 + 0.5 * A1,
            -15.0 * D + 8.0 * V0 + 7.0 * V1 + 1.5 * A0 - A1,
            6.0 * D - 3.0 * V0 - 3.0 * V1 - 0.5 * A0 + 0.5 * A1,
        ],
        axis=-1,
    )


def derivative_coefficients(d: np.ndarray, h: np.ndarray, order: int) -> np.ndarray:
    """(N, D, 6 − order) coefficients in s of the ``order``-th derivative in τ of Σ d_k s^k
    (τ = h s), from d (N, D, 6) and h (N,)."""
    out = d
    for _ in range(order):
        n = out.shape[-1]
        out = out[..., 1:] * np.arange(1, n, dtype=float)
    return out / (np.asarray(h, dtype=float)[..., None, None] ** order)


def _bernstein_matrix(n: int) -> np.ndarray:
    """M with b = M a: Bernstein coefficients on [0, 1] of the degree-n power series a."""
    M = np.zeros((n + 1, n + 1))
    for i in range(n + 1):
        for k in range(i + 1):
            M[i, k] = math.comb(i, k) / math.comb(n, k)
    return M


_BERNSTEIN = {n: _bernstein_matrix(n) for n in range(6)}


def bernstein_abs_bound(coeffs: np.ndarray) -> np.ndarray:
    """(...,) an upper bound of |Σ a_k s^k| on s ∈ [0, 1]: the largest |Bernstein coefficient|
    (convex-hull property), exact at the ends."""
    n = coeffs.shape[-1] - 1
    return np.max(np.abs(coeffs @ _BERNSTEIN[n].T), axis=-1)


def polynomial_abs_max(coeffs: Sequence[float]) -> tuple[float, float]:
    """(max |Σ a_k s^k| on s ∈ [0, 1], the s where it occurs): ends and real critical points."""
    c = np.asarray(coeffs, dtype=float)
    if not np.all(np.isfinite(c)):
        return math.inf, 0.0
    candidates = [0.0, 1.0]
    if len(c) > 2:
        dc = c[1:] * np.arange(1, len(c))
        nz = np.nonzero(dc)[0]
        if nz.size:
            dc = dc[: nz[-1] + 1]
            if len(dc) > 1:
                # Every root's real part in (0, 1) is a candidate: evaluating extra real points
                # costs nothing and keeps near-double roots (returned as complex pairs) covered.
                for r in np.roots(dc[::-1]):
                    if 0.0 < r.real < 1.0:
                        candidates.append(float(r.real))
    values = [abs(float(np.polyval(c[::-1], s))) for s in candidates]
    k = int(np.argmax(values))
    return values[k], candidates[k]


class WaypointPath:
    """Quintic Hermite interpolation through timed waypoints, mapped to SE(3).

    Interval k (τ_k ≤ τ ≤ τ_{k+1}, h_k = τ_{k+1} − τ_k) has position p(τ) and relative rotation
    vector φ(τ) (R = exp(φ^) R_k, R_k the orientation at knot k) as quintics in s = (τ − τ_k)/h_k
    with the knots' position, velocity and acceleration at both ends (the planner converts each
    knot's (Ω, α) to (φ̇, φ̈) through J_l⁻¹, so the twist and acceleration are continuous across
    knots). The path ends at rest at the last knot.

    Arrays: ``knots`` (N+1,) s; ``coefficients`` (N, 6, 6): per interval, per DOF (x, y, z, φx,
    φy, φz), the d_k of Σ d_k s^k; ``positions`` (N+1, 3) m and ``rotations`` (N+1, 3, 3) the
    knot poses (the last one is the end pose, returned exactly).
    """

    kind = 'waypoints'

    def __init__(
        self,
        knots: np.ndarray,
        coefficients: np.ndarray,
        positions: np.ndarray,
        rotations: np.ndarray,
    ) -> None:
        self.knots = np.asarray(knots, dtype=float)
        self.coefficients = np.asarray(coefficients, dtype=float)
        self.positions = np.asarray(positions, dtype=float)
        self.rotations = np.asarray(rotations, dtype=float)
        n = len(self.knots) - 1
        h = np.diff(self.knots)
        self._knot_list = self.knots.tolist()
        self._duration = float(self.knots[-1])
        # One (18, 6) matrix per interval: rows = value, d/dτ, d²/dτ² of the 6 DOFs; columns = s^k.
        M = np.zeros((n, 18, 6))
        M[:, 0:6, :] = self.coefficients
        M[:, 6:12, :5] = derivative_coefficients(self.coefficients, h, 1)
        M[:, 12:18, :4] = derivative_coefficients(self.coefficients, h, 2)
        self._M = M
        self._h = h.tolist()
        # The end is the last knot exactly (the last interval reaches it up to rounding).
        self._end = at_rest(positions[-1], self.rotations[-1])
        vel = derivative_coefficients(self.coefficients, h, 1)
        vb = bernstein_abs_bound(vel) * (1.0 + SPEED_BOUND_INFLATION)  # (N, 6)
        self._speed_bound = (
            float(np.max(np.sqrt(np.sum(vb[:, :3] ** 2, axis=1)))),
            float(np.max(np.sqrt(np.sum(vb[:, 3:] ** 2, axis=1)))),
        )
        self._segments = tuple(self._classify(k) for k in range(n))

    def _classify(self, k: int) -> PathSegment:
        t0, t1 = self._knot_list[k], self._knot_list[k + 1]
        d = self.coefficients[k]
        if np.any(d[3:] != 0.0):
            return PathSegment(t0, t1, GENERAL)
        delta = d[:3, 1:].sum(axis=1)
        norm = float(np.linalg.norm(delta))
        if norm == 0.0:
            if np.any(d[:3, 1:] != 0.0):
                return PathSegment(t0, t1, GENERAL)
            error = 0.0
        else:
            u = delta / norm
            lam = u @ d[:3, :]  # coordinate along the line, per power of s
            residual = d[:3, 1:] - np.outer(u, lam[1:])
            error = float(np.sum(np.linalg.norm(residual, axis=0)))  # |s^k| ≤ 1 on [0, 1]
            # Monotone: λ(s) = Σ_{k≥1} lam_k s^k / ‖Δ‖ stays in [0, 1], i.e. |λ − ½| ≤ ½.
            centred = lam / norm
            centred[0] = -0.5
            if polynomial_abs_max(centred)[0] > 0.5 + 1e-12:
                return PathSegment(t0, t1, GENERAL)
        if error > STRAIGHT_TOLERANCE:
            return PathSegment(t0, t1, GENERAL)
        return PathSegment(
            t0,
            t1,
            STRAIGHT,
            self.positions[k].copy(),
            self.positions[k + 1].copy(),
            self.rotations[k].copy(),
        )

    @property
    def duration(self) -> float:
        return self._duration

    @property
    def segments(self) -> Sequence[PathSegment]:
        return self._segments

    @property
    def speed_bound(self) -> tuple[float, float]:
        return self._speed_bound

    @property
    def end(self) -> PathSample:
        return _copy(self._end)

    def sample(self, t: float) -> PathSample:
        if t >= self._duration:
            return _copy(self._end)
        if t < 0.0:
            t = 0.0
        k = bisect.bisect_right(self._knot_list, t) - 1
        k = min(max(k, 0), len(self._h) - 1)
        s = (t - self._knot_list[k]) / self._h[k]
        s2 = s * s
        S = np.array((1.0, s, s2, s2 * s, s2 * s2, s2 * s2 * s))
        y = (self._M[k] @ S).tolist()
        phi = y[3:6]
        omega, alpha = omega_alpha(phi, y[9:12], y[15:18])
        R = exp_rotation(phi) @ self.rotations[k]
        return _sample(y[0:3], R, y[6:9], omega, y[12:15], alpha)


class MappedWaypointPath(WaypointPath):
    """A ``WaypointPath`` rebuilt from its four arrays (e.g. memory-mapped files a planner
    process wrote) for sampling only, in O(1) array work: the per-interval derivative matrix is
    computed when ``sample`` first enters the interval (the same arithmetic as
    ``WaypointPath``, so the same samples bit for bit), and ``segments`` / ``speed_bound`` (the
    validator's) only on demand. A 20,000-waypoint path is ready in about a millisecond instead
    of seconds."""

    def __init__(self, knots, coefficients, positions, rotations) -> None:
        self.knots = np.asarray(knots, dtype=float)
        self.coefficients = np.asarray(coefficients, dtype=float)
        self.positions = np.asarray(positions, dtype=float)
        self.rotations = np.asarray(rotations, dtype=float)
        self._knot_list = self.knots.tolist()
        self._duration = float(self._knot_list[-1])
        self._h = np.diff(self.knots).tolist()
        self._end = at_rest(np.array(self.positions[-1]), np.array(self.rotations[-1]))
        self._k = -1
        self._Mk = None
        self._full = None

    def _interval(self, k: int) -> np.ndarray:
        if k != self._k:
            d = self.coefficients[k : k + 1]
            h = np.array(self._h[k : k + 1])
            M = np.zeros((18, 6))
            M[0:6, :] = d[0]
            M[6:12, :5] = derivative_coefficients(d, h, 1)[0]
            M[12:18, :4] = derivative_coefficients(d, h, 2)[0]
            self._k, self._Mk = k, M
        return self._Mk

    def _whole(self) -> WaypointPath:
        if self._full is None:
            self._full = WaypointPath(
                self.knots, self.coefficients, self.positions, self.rotations
            )
        return self._full

    @property
    def segments(self) -> Sequence[PathSegment]:
        return self._whole().segments

    @property
    def speed_bound(self) -> tuple[float, float]:
        return self._whole().speed_bound

    def sample(self, t: float) -> PathSample:
        if t >= self._duration:
            return _copy(self._end)
        if t < 0.0:
            t = 0.0
        k = bisect.bisect_right(self._knot_list, t) - 1
        k = min(max(k, 0), len(self._h) - 1)
        s = (t - self._knot_list[k]) / self._h[k]
        s2 = s * s
        S = np.array((1.0, s, s2, s2 * s, s2 * s2, s2 * s2 * s))
        y = (self._interval(k) @ S).tolist()
        phi = y[3:6]
        omega, alpha = omega_alpha(phi, y[9:12], y[15:18])
        R = exp_rotation(phi) @ self.rotations[k]
        return _sample(y[0:3], R, y[6:9], omega, y[12:15], alpha)

"""Direct kinematics of the 6-UPS by (quasi-)Newton iteration (Merlet §4.6.1, seed L2595-L2677).

Unknown: the pose (p, R). Equations: ρ_i(p, R) = ρ_i,measured (the IK, Merlet eq. 4.25 and 3.10).
Iteration (Merlet §4.6.1.1, X_{k+1} = X_k + A (Θ − G(X_k))):

    solve  J⁻¹(X_j) [δp; δθ] = ρ_measured − ρ(X_k)       (J⁻¹ rows [n_i, CB_i × n_i], eq. 5.30)
    p ← p + δp,   R ← exp(δθ̂) R                         (exact exponential map)

The increment is the "rotation vector" of Merlet §4.6.1.2 applied on the left (base frame), for
which J⁻¹ is the exact derivative. The rotation is updated by Rodrigues' formula with the standard
cross-product matrix, not eq. 4.27 as printed: its v̂ is the negative of the cross-product matrix
and, used literally, rotates by −α (digest seed-ch1-4 §2.9.2).

- ``method='newton'``: Newton-Raphson, J⁻¹ re-factorised at every iterate (X_j = X_k).
- ``method='quasi_newton'`` (default): the LU factors of J⁻¹ are kept and reused (X_j is an older
  iterate) for at most ``jacobian_refresh`` steps; they are refreshed as soon as convergence slows
  (residual_k > ``refresh_ratio`` · residual_{k−1}, 0.25 by default) and they are carried across
  calls: J⁻¹ is always factorised at each converged result (for the assembly-mode sign), so a
  warm-started call's first step uses the Jacobian of the previous result.

Stopping: max_i |ρ_measured,i − ρ_i(X_k)| ≤ ``tolerance`` (m; 1e-12 by default; the book's tests
use 0.01 cm, seed L2752). Guards (never an exception inside the loop, like LinuxCNC genhexkins'
``max-error`` and ``limit-iterations``): residual above ``max_residual`` or not finite, a step
larger than ``max_translation_step``/``max_rotation_step``, or ``growth_limit`` consecutive
residual increases → 'diverged'; min |U_kk| ≤ ``pivot_tolerance`` · max |U_kk| in the LU factors →
'singular_jacobian'; ``max_iterations`` steps → 'iteration_limit'. With ``check_limits``, a leg
length outside [min − margin, max + margin] gives 'outside_limits' before any iteration (the
default margin is 10 % of the stroke, so lengths slightly outside the limits still solve).

Tracking safety (Merlet §4.6.1.3-4, seed L2675; ``certification`` has the proofs): every
converged result also gets the radius of its ball of guaranteed uniqueness, and ``track(dt)``
certifies it when that ball contains the last certified pose plus the largest motion possible in
``dt`` within ``velocity_max``: then no other solution (no other assembly mode) can be the pose
the platform is at. A refused result is dropped (the warm start goes back to the last certified
pose). ``start`` certifies the first solution by continuation from the home pose.

Warm start from the last good estimate (each converged result, re-orthonormalised); cold start
from the geometry's home pose (``reset()``). A failed solve leaves the estimate untouched and drops
the stored factorisation, so a bad input never corrupts the next warm start.

Backends: ``backend='compiled'`` runs ``dk_compiled.dk_solve`` (numba); ``backend='numpy'`` runs
``NumpyBackend``, the plain reference the tests compare the compiled kernel against. Both do the
same operations in the same order and give the same iterations and results to rounding.

Hot path: ``solve_into(leg_lengths) -> int`` writes into preallocated views (``out_position``,
``out_rotation``, ``out_iterations`` ...) and allocates nothing; ``solve`` wraps it in a
``DKResult``.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from scipy.linalg import lapack

from hexapod_kinematics import certification as _cert
from hexapod_kinematics import dk_compiled as _dkc
from hexapod_kinematics.certification import (
    _inverse_from_lu,
    _radius_from_constants,
    motion_bounds,
    tracking_verdict,
    uniqueness_ball,
    uniqueness_certificate,
)
from hexapod_kinematics.geometry import N_LEGS, HexapodGeometry
from hexapod_kinematics.inverse_kinematics import leg_kinematics, leg_lengths
from hexapod_kinematics.jacobian import inverse_jacobian_from_legs
from hexapod_kinematics.rotations import exp_so3, log_so3

REASONS = _dkc.REASONS
CONVERGED = _dkc.CONVERGED
ITERATION_LIMIT = _dkc.ITERATION_LIMIT
DIVERGED = _dkc.DIVERGED
SINGULAR_JACOBIAN = _dkc.SINGULAR_JACOBIAN
OUTSIDE_LIMITS = _dkc.OUTSIDE_LIMITS
TRACK_CERTIFIED = _dkc.TRACK_CERTIFIED
TRACK_REFUSED = _dkc.TRACK_REFUSED
TRACK_NO_START = _dkc.TRACK_NO_START
TRACK_OFF = _dkc.TRACK_OFF
TRACK_VERDICTS = _dkc.TRACK_VERDICTS
METHODS = ('quasi_newton', 'newton')
_NDARRAY = np.ndarray
_ik_lengths = leg_lengths
_FLOAT64 = np.dtype(np.float64)
BACKENDS = ('compiled', 'numpy')


class DKInputError(ValueError):
    """Malformed input to the direct kinematics (wrong size, NaN/Inf, non-positive length)."""


@dataclasses.dataclass(frozen=True)
class DKResult:
    """The outcome of one direct-kinematics solve.

    position : (3,) float, m, base frame (position of C). rotation : (3, 3), platform to base.
    On failure these are the last iterate (diagnostic only; the solver keeps its last good
    estimate for the next warm start).
    iterations : steps taken. residual : max |ρ_measured − ρ(pose)|, m (NaN for 'outside_limits').
    converged : residual ≤ tolerance. assembly_mode_sign : sign(det J⁻¹) at the result, +1/−1
    (0 if singular or not converged). reason : one of ``REASONS``.
    certified_radius : Kantorovich radius about the result (``certification``), ∞-norm of
    (δp m, δθ rad); NaN if not certified or not computed.
    uniqueness_radius : radius of the ball of guaranteed uniqueness about the result, m in the
    metric (δp, s δθ) of the solver's ``certificate_length`` s; NaN if none.
    """

    position: np.ndarray
    rotation: np.ndarray
    iterations: int
    residual: float
    converged: bool
    assembly_mode_sign: int
    reason: str
    certified_radius: float
    uniqueness_radius: float = math.nan


def _check_rotation(R, field: str) -> np.ndarray:
    R = np.asarray(R, dtype=float)
    if R.shape != (3, 3):
        raise ValueError(f'{field}: expected a (3, 3) rotation matrix, got shape {R.shape}')
    if not np.all(np.isfinite(R)):
        raise ValueError(f'{field}: contains NaN or Inf')
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-9) or np.linalg.det(R) < 0.0:
        raise ValueError(f'{field}: not a rotation matrix (RᵀR ≠ I or det < 0)')
    return R.copy()


def _check_position(p, field: str) -> np.ndarray:
    p = np.asarray(p, dtype=float)
    if p.shape != (3,):
        raise ValueError(f'{field}: expected 3 coordinates, got shape {p.shape}')
    if not np.all(np.isfinite(p)):
        raise ValueError(f'{field}: contains NaN or Inf')
    return p.copy()


class NumpyBackend:
    """Reference implementation in plain numpy/scipy; same state and output as the kernel."""

    def __init__(self, geometry: HexapodGeometry, settings: dict) -> None:
        self.geometry = geometry
        self.s = dict(settings)
        self.radii = np.linalg.norm(geometry.platform_points, axis=1)
        self.margin = np.broadcast_to(np.asarray(settings['limit_margin'], float), (N_LEGS,))
        self.p = np.array(geometry.home_position, dtype=float)
        self.R = np.array(geometry.home_rotation, dtype=float)
        self.lu = None
        self.piv = None
        self.lu_valid = False
        self.lu_age = 0
        self.output = np.zeros(_dkc.OUT_LEN)
        self.tracking = np.full(_dkc.TRACK_LEN, math.nan)
        self.bad_index = -1
        self.cert_valid = False
        self.cert_p = self.p.copy()
        self.cert_R = self.R.copy()

    def set_estimate(self, p: np.ndarray, R: np.ndarray) -> None:
        self.p = np.array(p, dtype=float)
        self.R = np.array(R, dtype=float)
        self.lu_valid = False

    def set_certified(self, p, R, valid: bool) -> None:
        self.cert_p = np.array(p, dtype=float)
        self.cert_R = np.array(R, dtype=float)
        self.cert_valid = bool(valid)

    def get_certified(self) -> tuple[np.ndarray, np.ndarray, bool]:
        return self.cert_p.copy(), self.cert_R.copy(), self.cert_valid

    def track(self, dt: float) -> int:
        """``dk_compiled.dk_track`` in numpy (same verdict, same state change)."""
        s, out = self.s, self.tracking
        out[1:] = math.nan
        out[7] = dt
        if s['translation_speed'] is None or not s['certify']:
            out[1] = TRACK_OFF
            return TRACK_OFF
        if not self.cert_valid:
            out[1] = TRACK_NO_START
            return TRACK_NO_START
        v = tracking_verdict(
            out[0], self.p, self.R, self.cert_p, self.cert_R, dt,
            s['translation_speed'], s['angular_speed'], s['certificate_length'],
        )  # fmt: skip
        out[2:7] = (v.margin, v.need_translation, v.need_rotation, v.dp, v.dtheta)
        if v.certified or s['accept_uncertified']:
            self.cert_p, self.cert_R = self.p.copy(), self.R.copy()
        else:
            self.p, self.R = self.cert_p.copy(), self.cert_R.copy()
            self.lu_valid = False
        code = TRACK_CERTIFIED if v.certified else TRACK_REFUSED
        out[1] = code
        return code

    def get_estimate(self) -> tuple[np.ndarray, np.ndarray]:
        return self.p.copy(), self.R.copy()

    def twist_into(self, rho_dot: np.ndarray, out: np.ndarray) -> bool:
        if not self.lu_valid or self.lu is None:
            return False
        out[:] = lapack.dgetrs(self.lu, self.piv, rho_dot)[0]
        return True

    def _factor(self, legs) -> int:
        """LU of J⁻¹ at ``legs``; sign(det J⁻¹), or 0 if singular (same test as the kernel)."""
        J = inverse_jacobian_from_legs(legs)
        if not np.all(np.isfinite(J)):
            return 0
        lu, piv, _info = lapack.dgetrf(J)  # LAPACK partial pivoting, 0-based pivots
        d = np.abs(np.diag(lu))
        if not np.all(np.isfinite(lu)) or d.min() == 0.0:
            return 0
        if d.min() <= self.s['pivot_tolerance'] * d.max():
            return 0
        self.lu, self.piv = lu, piv
        swaps = int(np.count_nonzero(piv != np.arange(N_LEGS)))
        sign = (-1) ** swaps * int(np.prod(np.sign(np.diag(lu))))
        return sign

    def _output(self, p, R, iterations, residual, sign, radius) -> None:
        self.output[0:3] = p
        self.output[3:12] = R.ravel()
        self.output[12:16] = (iterations, residual, sign, radius)

    def solve_into(self, rho_m: np.ndarray) -> int:
        s = self.s
        g = self.geometry
        rho_m = np.asarray(rho_m, dtype=float)
        if rho_m.shape != (N_LEGS,):
            self.bad_index = rho_m.size
            return _dkc.ERR_SIZE
        bad = np.nonzero(~np.isfinite(rho_m))[0]
        if bad.size:
            self.bad_index = int(bad[0])
            return _dkc.ERR_NONFINITE
        bad = np.nonzero(rho_m <= 0.0)[0]
        if bad.size:
            self.bad_index = int(bad[0])
            return _dkc.ERR_NONPOSITIVE
        self.tracking[0] = math.nan
        p, R = self.p.copy(), self.R.copy()
        if s['check_limits'] and np.any(
            (rho_m < g.leg_length_min - self.margin) | (rho_m > g.leg_length_max + self.margin)
        ):
            self._output(p, R, 0, math.nan, 0, math.nan)
            return OUTSIDE_LIMITS
        newton = s['method'] == 'newton'
        k, growth, prev = 0, 0, math.inf
        legs = leg_kinematics(g, p, R)
        err = rho_m - legs.lengths
        res = float(np.max(np.abs(err))) if np.all(np.isfinite(err)) else math.inf
        while True:
            if not res <= s['max_residual']:
                reason = DIVERGED
                break
            if res <= s['tolerance']:
                reason = CONVERGED
                break
            if k >= s['max_iterations']:
                reason = ITERATION_LIMIT
                break
            if res > prev:
                growth += 1
                if growth >= s['growth_limit']:
                    reason = DIVERGED
                    break
            else:
                growth = 0
            if (
                newton
                or not self.lu_valid
                or self.lu_age >= s['jacobian_refresh']
                or (k > 0 and res > s['refresh_ratio'] * prev)
            ):
                if self._factor(legs) == 0:
                    self.lu_valid = False
                    reason = SINGULAR_JACOBIAN
                    break
                self.lu_valid = True
                self.lu_age = 0
            step = lapack.dgetrs(self.lu, self.piv, err)[0]
            self.lu_age += 1
            if not (
                np.max(np.abs(step[:3])) <= s['max_translation_step']
                and np.max(np.abs(step[3:])) <= s['max_rotation_step']
            ):
                reason = DIVERGED
                break
            p = p + step[:3]
            R = exp_so3(step[3:]) @ R
            prev = res
            k += 1
            legs = leg_kinematics(g, p, R)
            err = rho_m - legs.lengths
            res = float(np.max(np.abs(err))) if np.all(np.isfinite(err)) else math.inf
        if reason != CONVERGED:
            self.lu_valid = False
            self._output(p, R, k, res, 0, math.nan)
            return reason
        sign = self._factor(legs)
        radius = math.nan
        if sign == 0:
            self.lu_valid = False
        else:
            self.lu_valid = True
            self.lu_age = 0
            if s['certify']:
                inv = _inverse_from_lu(self.lu, self.piv)
                A0 = float(np.max(np.sum(np.abs(inv), axis=1)))
                step = lapack.dgetrs(self.lu, self.piv, err)[0]
                B0 = float(np.max(np.abs(step)))
                self.tracking[0] = uniqueness_ball(
                    inv,
                    step,
                    legs.lengths,
                    self.radii,
                    s['certificate_length'],
                    _cert.curvature_terms(legs.directions, legs.platform_arms),
                ).radius
                radius = _radius_from_constants(A0, B0, legs.lengths, self.radii).radius
        # Commit, with one polar step against accumulated rounding: R ← R (3I − RᵀR)/2.
        self.p = p
        self.R = R @ (1.5 * np.eye(3) - 0.5 * (R.T @ R))
        self._output(self.p, self.R, k, res, sign, radius)
        return CONVERGED


class CompiledBackend:
    """The numba kernel and its buffer (``dk_compiled``); the JIT is warmed up here."""

    def __init__(self, geometry: HexapodGeometry, settings: dict) -> None:
        self.buf = _dkc.make_buffer(geometry, settings)
        self.output = self.buf[_dkc.OUT : _dkc.OUT + _dkc.OUT_LEN]
        self.tracking = self.buf[_dkc.OUT_UNIQ : _dkc.OUT_UNIQ + _dkc.TRACK_LEN]
        home = leg_lengths(geometry, geometry.home_position, geometry.home_rotation)
        _dkc.warm_up(self.buf, home)
        self.kernel = _compiled_entry_point(_dkc.dk_solve, self.buf, home)

    @property
    def bad_index(self) -> int:
        return int(self.buf[_dkc.OUT_BAD])

    def set_estimate(self, p: np.ndarray, R: np.ndarray) -> None:
        self.buf[_dkc.EST : _dkc.EST + 3] = p
        self.buf[_dkc.EST + 3 : _dkc.EST + 12] = np.asarray(R, dtype=float).ravel()
        self.buf[_dkc.LU_VALID] = 0.0

    def set_certified(self, p, R, valid: bool) -> None:
        self.buf[_dkc.CERT : _dkc.CERT + 3] = p
        self.buf[_dkc.CERT + 3 : _dkc.CERT + 12] = np.asarray(R, dtype=float).ravel()
        self.buf[_dkc.CERT_VALID] = 1.0 if valid else 0.0

    def get_certified(self) -> tuple[np.ndarray, np.ndarray, bool]:
        c = self.buf[_dkc.CERT : _dkc.CERT + 12]
        return c[:3].copy(), c[3:].reshape(3, 3).copy(), bool(self.buf[_dkc.CERT_VALID])

    def track(self, dt: float) -> int:
        return _dkc.dk_track(self.buf, float(dt))

    def get_estimate(self) -> tuple[np.ndarray, np.ndarray]:
        e = self.buf[_dkc.EST : _dkc.EST + 12]
        return e[:3].copy(), e[3:].reshape(3, 3).copy()

    def solve_into(self, rho_m: np.ndarray) -> int:
        return _dkc.dk_solve(self.buf, np.ascontiguousarray(rho_m, dtype=float))

    def twist_into(self, rho_dot: np.ndarray, out: np.ndarray) -> bool:
        return _dkc.dk_twist(self.buf, rho_dot, out)


def _compiled_entry_point(dispatcher, buf: np.ndarray, sample: np.ndarray):
    """The compiled (float64[::1], float64[::1]) overload's CPython entry point, which skips
    numba's per-call type dispatch (~130 ns here); the dispatcher itself if unavailable. Callers
    must pass exactly C-contiguous 1-D float64 arrays (``DirectKinematics.solve_into`` checks)."""
    try:
        import numba

        sig = (numba.typeof(buf), numba.typeof(np.ascontiguousarray(sample, dtype=float)))
        return dispatcher.overloads[sig].entry_point
    except (AttributeError, KeyError, ImportError):  # pragma: no cover - numba internals moved
        return dispatcher


@dataclasses.dataclass(frozen=True)
class StartResult:
    """The outcome of ``DirectKinematics.start``: certified, the continuation steps taken, the
    fraction t of the way reached, and why it stopped."""

    certified: bool
    steps: int
    t: float
    reason: str


class DirectKinematics:
    """Warm-started (quasi-)Newton direct kinematics of one robot; see the module docstring.

    Parameters (lengths in m, angles in rad)
    ----------
    geometry : the robot. tolerance : on max |ρ_measured − ρ(pose)|. max_iterations : cap.
    method : 'quasi_newton' | 'newton'. jacobian_refresh : quasi-Newton reuse limit (steps).
    refresh_ratio : quasi-Newton refreshes when the residual ratio exceeds it.
    backend : 'compiled' | 'numpy'. check_limits, limit_margin : the 'outside_limits' test
    (margin scalar or (6,), default 10 % of each leg's stroke). certify : Kantorovich radius at
    every result. max_residual, max_translation_step, max_rotation_step, growth_limit : the
    divergence guard (defaults: the longest leg, the longest leg, 1 rad, 3). pivot_tolerance :
    the singular-Jacobian test on the LU pivots.
    velocity_max : (6,) per-axis speed bounds of the platform (x, y, z m/s, rx, ry, rz rad/s),
    the motion bound of the tracking-safety test (``track``, ``start``); None: no test.
    certificate_length : s, m/rad, the metric (δp, s δθ) of the uniqueness ball (default:
    ``certification.certificate_length`` at the home pose for ``velocity_max``).
    accept_uncertified : a refused estimate still becomes the next test's reference.

    An instance owns its state and work buffer: one per thread (or per observer).
    """

    def __init__(
        self,
        geometry: HexapodGeometry,
        *,
        tolerance: float = 1e-12,
        max_iterations: int = 30,
        method: str = 'quasi_newton',
        jacobian_refresh: int = 4,
        refresh_ratio: float = 0.25,
        backend: str = 'compiled',
        check_limits: bool = True,
        limit_margin=None,
        certify: bool = True,
        max_residual: float | None = None,
        max_translation_step: float | None = None,
        max_rotation_step: float = 1.0,
        pivot_tolerance: float = 1e-10,
        growth_limit: int = 3,
        velocity_max=None,
        certificate_length: float | None = None,
        accept_uncertified: bool = False,
    ) -> None:
        if not isinstance(geometry, HexapodGeometry):
            raise TypeError(f'geometry: expected a HexapodGeometry, got {type(geometry).__name__}')
        if method not in METHODS:
            raise ValueError(f'method: expected one of {METHODS}, got {method!r}')
        if backend not in BACKENDS:
            raise ValueError(f'backend: expected one of {BACKENDS}, got {backend!r}')
        longest = float(np.max(geometry.leg_length_max))
        if limit_margin is None:
            limit_margin = 0.1 * geometry.stroke
        margin = np.broadcast_to(np.asarray(limit_margin, dtype=float), (N_LEGS,)).copy()
        if not np.all(np.isfinite(margin)) or np.any(margin < 0.0):
            raise ValueError(f'limit_margin: must be finite and >= 0, got {margin.tolist()}')
        settings = {
            'tolerance': float(tolerance),
            'max_iterations': int(max_iterations),
            'method': method,
            'jacobian_refresh': int(jacobian_refresh),
            'refresh_ratio': float(refresh_ratio),
            'check_limits': bool(check_limits),
            'limit_margin': margin,
            'certify': bool(certify),
            'max_residual': longest if max_residual is None else float(max_residual),
            'max_translation_step': (
                longest if max_translation_step is None else float(max_translation_step)
            ),
            'max_rotation_step': float(max_rotation_step),
            'pivot_tolerance': float(pivot_tolerance),
            'growth_limit': int(growth_limit),
            'translation_speed': None,
            'angular_speed': 0.0,
            'accept_uncertified': bool(accept_uncertified),
        }
        if velocity_max is not None:
            settings['translation_speed'], settings['angular_speed'] = motion_bounds(velocity_max)
        if certificate_length is None:
            certificate_length = (
                _cert.certificate_length(geometry, velocity_max)
                if velocity_max is not None
                else float(np.mean(np.linalg.norm(geometry.platform_points, axis=1)))
            )
        settings['certificate_length'] = float(certificate_length)
        for key in ('tolerance', 'max_residual', 'max_translation_step', 'max_rotation_step'):
            if not (math.isfinite(settings[key]) and settings[key] > 0.0):
                raise ValueError(f'{key}: must be finite and > 0, got {settings[key]}')
        for key in ('max_iterations', 'jacobian_refresh', 'growth_limit'):
            if settings[key] < 1:
                raise ValueError(f'{key}: must be >= 1, got {settings[key]}')
        if not (0.0 < settings['refresh_ratio'] <= 1.0):
            raise ValueError(f'refresh_ratio: must be in (0, 1], got {refresh_ratio}')
        if not (0.0 <= settings['pivot_tolerance'] < 1.0):
            raise ValueError(f'pivot_tolerance: must be in [0, 1), got {pivot_tolerance}')
        s = settings['certificate_length']
        if not (math.isfinite(s) and s > 0.0):
            raise ValueError(f'certificate_length: must be finite and > 0 m/rad, got {s}')
        self.geometry = geometry
        self.settings = settings
        self.backend = backend
        self._impl = (CompiledBackend if backend == 'compiled' else NumpyBackend)(
            geometry, settings
        )
        out = self._impl.output
        self.output = out
        """(16,) float: p (3), R (9, row-major), iterations, residual, sign, certified radius."""
        self.tracking = self._impl.tracking
        """(8,) float: uniqueness radius (m, metric (δp, s δθ)) of the last solve, then of the
        last ``track``: verdict code (``TRACK_*``), margin (m), the translation and rotation
        requirements (m), the distance max_k |Δp_k| (m) and angle (rad) from the last certified
        pose, dt (s)."""
        self.out_position = out[0:3]
        self.out_rotation = out[3:12].reshape(3, 3)
        if backend == 'compiled':
            self._kernel = self._impl.kernel
            self._buf = self._impl.buf
        else:
            numpy_impl = self._impl
            self._kernel = lambda _buf, rho: numpy_impl.solve_into(rho)
            self._buf = None

    # -- state -------------------------------------------------------------------------------
    def reset(self, position=None, rotation=None) -> None:
        """Cold start: the estimate becomes the home pose (or the given pose); the stored
        Jacobian factorisation and the certified pose of the tracking test are dropped (the next
        measurement needs ``start``)."""
        p = self.geometry.home_position if position is None else position
        R = self.geometry.home_rotation if rotation is None else rotation
        p, R = _check_position(p, 'position'), _check_rotation(R, 'rotation')
        self._impl.set_estimate(p, R)
        self._impl.set_certified(p, R, False)

    def restore_certified(self, position, rotation) -> None:
        """Make a pose certified earlier the estimate and the certified pose again (a caller
        undoing a ``start`` whose result it rejects)."""
        p, R = _check_position(position, 'position'), _check_rotation(rotation, 'rotation')
        self._impl.set_estimate(p, R)
        self._impl.set_certified(p, R, True)

    @property
    def certificate_length(self) -> float:
        """s, m/rad: the uniqueness ball and the tracking test use the metric (δp, s δθ)."""
        return self.settings['certificate_length']

    @property
    def tracking_configured(self) -> bool:
        """The tracking test runs (speed bounds given and ``certify``)."""
        return self.settings['translation_speed'] is not None and self.settings['certify']

    @property
    def certified_pose(self) -> tuple[np.ndarray, np.ndarray, bool]:
        """(p (3,) m, R (3, 3), valid): the last certified pose, the tracking test's reference."""
        return self._impl.get_certified()

    @property
    def out_uniqueness_radius(self) -> float:
        return float(self.tracking[0])

    @property
    def out_verdict(self) -> int:
        """The last ``track``'s verdict (``TRACK_*``)."""
        v = self.tracking[1]
        return int(v) if v == v else TRACK_OFF

    @property
    def out_certificate_margin(self) -> float:
        return float(self.tracking[2])

    def track(self, dt: float) -> int:
        """The tracking-safety test of the last converged solve (Merlet §4.6.1.3, seed L2675):
        is its uniqueness ball big enough to hold every pose the platform can have reached in the
        ``dt`` seconds since the last certified pose, moving within ``velocity_max``?

        Returns ``TRACK_CERTIFIED`` (the estimate becomes the reference of the next test),
        ``TRACK_REFUSED`` (the estimate is dropped: the warm start goes back to the last certified
        pose, unless ``accept_uncertified``), ``TRACK_NO_START`` (no certified pose yet: call
        ``start``) or ``TRACK_OFF`` (no ``velocity_max``, or ``certify=False``). Call it only
        after a converged solve. Details in ``tracking``.
        """
        dt = float(dt)
        if not (math.isfinite(dt) and dt >= 0.0):
            raise DKInputError(f'dt: must be finite and >= 0 s, got {dt}')
        return self._impl.track(dt)

    def start(self, leg_lengths, *, max_steps: int = 32) -> StartResult:
        """Certified start (no certified pose yet): continue the solution from the current
        estimate (after ``reset``, the home pose: the platform is taken to start in the assembly
        mode of the home pose) along the straight path in leg space from the estimate's own leg
        lengths to ``leg_lengths`` (6,) m, in steps each certified by the affine-covariant
        Kantorovich theorem about the previous solution (``certification``): for every length
        vector of the step there is one solution within ρ₊ of the previous one, so the solutions
        form one continuous branch, and the Newton result must lie within ρ₊. Steps halve on
        failure and double on success. On success the result is the estimate and the certified
        pose; on failure nothing changes. The measurement itself is not tested against a motion
        bound (there is no earlier sample)."""
        rho_m = self._as_lengths(leg_lengths)
        if rho_m.shape != (N_LEGS,) or not np.all(np.isfinite(rho_m)) or np.any(rho_m <= 0.0):
            raise DKInputError(f'leg_lengths: expected {N_LEGS} finite values > 0, got {rho_m}')
        g = self.geometry
        length = self.certificate_length
        p, R = self.estimate
        p_start, R_start = p.copy(), R.copy()
        rho0 = _ik_lengths(g, p, R)
        t, step, steps, reason = 0.0, 1.0, 0, ''
        while t < 1.0:
            failed = ''
            if steps >= max_steps:
                failed = f'{max_steps} steps did not reach the lengths'
            elif step < 1.0 / 4096:
                failed = reason or 'the step size vanished'
            if failed:
                self._impl.set_estimate(p_start, R_start)
                return StartResult(False, steps, t, failed)
            t1 = min(1.0, t + step)
            target = rho0 + t1 * (rho_m - rho0)
            ball = uniqueness_certificate(g, p, R, target, length)
            if not ball.certified:
                step *= 0.5
                reason = f'no uniqueness ball at t = {t:.4g} (h = {ball.h:.3g})'
                continue
            result = self.solve(target, p, R)
            if not result.converged:
                step *= 0.5
                reason = f'Newton failed at t = {t1:.4g}: {result.reason}'
                continue
            w = log_so3(result.rotation @ R.T)
            distance = max(
                float(np.max(np.abs(result.position - p))), length * float(np.linalg.norm(w))
            )
            if not distance < ball.radius:
                self._impl.set_estimate(p, R)
                step *= 0.5
                reason = f'the solution at t = {t1:.4g} left the uniqueness ball'
                continue
            p, R = result.position, result.rotation
            t, steps = t1, steps + 1
            step = min(1.0, 2.0 * step)
        self._impl.set_certified(p, R, True)
        return StartResult(True, steps, 1.0, 'certified start')

    @property
    def estimate(self) -> tuple[np.ndarray, np.ndarray]:
        """Copies of the current warm-start estimate (p (3,) m, R (3, 3))."""
        return self._impl.get_estimate()

    @property
    def out_iterations(self) -> int:
        return int(self.output[12])

    @property
    def out_residual(self) -> float:
        return float(self.output[13])

    @property
    def out_assembly_mode_sign(self) -> int:
        return int(self.output[14])

    @property
    def out_certified_radius(self) -> float:
        return float(self.output[15])

    # -- solving -----------------------------------------------------------------------------
    def _raise_input(self, code: int, leg_lengths) -> None:
        values = np.asarray(leg_lengths, dtype=float).ravel()
        i = self._impl.bad_index
        if code == _dkc.ERR_SIZE:
            raise DKInputError(f'leg_lengths: expected {N_LEGS} values, got {values.size}')
        if code == _dkc.ERR_NONFINITE:
            raise DKInputError(f'leg_lengths[{i}] (leg_{i + 1}) is not finite: {values[i]}')
        raise DKInputError(f'leg_lengths[{i}] (leg_{i + 1}) = {values[i]} must be > 0')

    def solve_into(self, leg_lengths: np.ndarray) -> int:
        """Hot path: solve from the current estimate; returns the ``REASONS`` index (0 converged).

        leg_lengths : (6,) float64 ndarray, m (anything else is converted first, which costs
        a little). Results are in ``output`` / ``out_position`` / ``out_rotation`` (views,
        overwritten by the next call). Raises ``DKInputError`` (a ``ValueError``) on malformed
        input; never on numeric trouble.
        """
        if (
            type(leg_lengths) is not _NDARRAY
            or leg_lengths.dtype is not _FLOAT64
            or leg_lengths.ndim != 1
            or not leg_lengths.flags.c_contiguous
        ):
            leg_lengths = self._as_lengths(leg_lengths)
        code = self._kernel(self._buf, leg_lengths)
        if code < 0:
            self._raise_input(code, leg_lengths)
        return code

    def twist_into(self, leg_rates: np.ndarray, out: np.ndarray) -> bool:
        """Hot path: the platform twist [V_C m/s, Ω rad/s] (6,) into ``out`` from the leg rates
        ρ̇ (6,) m/s, W = (J⁻¹)⁻¹ ρ̇ with J⁻¹ factorised at the last converged result (Merlet
        eq. 5.40 solved for W). False (``out`` untouched) if the last solve did not converge."""
        rates = np.ascontiguousarray(leg_rates, dtype=float)
        if rates.shape != (N_LEGS,) or not np.all(np.isfinite(rates)):
            raise DKInputError(f'leg_rates: expected {N_LEGS} finite values, got {rates.tolist()}')
        return self._impl.twist_into(rates, out)

    def twist(self, leg_rates) -> np.ndarray:
        """(6,) twist from leg rates at the last converged result (NaN if there is none)."""
        out = np.full(N_LEGS, np.nan)
        self.twist_into(leg_rates, out)
        return out

    @staticmethod
    def _as_lengths(leg_lengths) -> np.ndarray:
        try:
            rho = np.ascontiguousarray(leg_lengths, dtype=float)
        except (TypeError, ValueError) as exc:
            raise DKInputError(f'leg_lengths: not a list of numbers ({exc})') from None
        if rho.ndim != 1:
            raise DKInputError(f'leg_lengths: expected {N_LEGS} values, got shape {rho.shape}')
        return rho

    def solve(self, leg_lengths, position=None, rotation=None) -> DKResult:
        """Solve for the pose with the measured ``leg_lengths`` (6,) m.

        Starts from the last good estimate, or from the guess (position (3,) m and/or rotation
        (3, 3)) when given; the guess becomes the estimate only if the solve converges.
        """
        rho = self._as_lengths(leg_lengths)
        saved = None
        if position is not None or rotation is not None:
            saved = self._impl.get_estimate()
            p = saved[0] if position is None else _check_position(position, 'position')
            R = saved[1] if rotation is None else _check_rotation(rotation, 'rotation')
            self._impl.set_estimate(p, R)
        code = self._kernel(self._buf, rho)
        if code < 0:
            if saved is not None:
                self._impl.set_estimate(*saved)
            self._raise_input(code, rho)
        if code != CONVERGED and saved is not None:
            self._impl.set_estimate(*saved)
        out = self.output
        return DKResult(
            position=out[0:3].copy(),
            rotation=out[3:12].reshape(3, 3).copy(),
            iterations=int(out[12]),
            residual=float(out[13]),
            converged=code == CONVERGED,
            assembly_mode_sign=int(out[14]),
            reason=REASONS[code],
            certified_radius=float(out[15]),
            uniqueness_radius=float(self.tracking[0]),
        )

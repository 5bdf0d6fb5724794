"""Identification of the kinematic model from measured poses and leg readings (Merlet §10.3, the
IK / implicit-loop method, Wampler; Zhuang's per-leg decomposition; digest seed-ch8-11 §4.3, §4.7).

Model per leg i (1-based in names): A_i (3, base frame, m), B_i (3, platform frame, m), the leg
offset o_i (m) and, in the 48-parameter model, the sensor gain κ_i (1 in the 42-parameter model):

    r_ij = ‖p_j + R_j B_i − A_i‖ − (κ_i ρ_ij + o_i)

for pose j = (p_j, R_j) (measured by the tracker) and leg reading ρ_ij: the leg's length
‖A_i B_i‖ is κ_i ρ_ij + o_i (``HexapodGeometry.lengths_from_readings``). Partial derivatives
(digest §4.7), with n_ij the unit vector A_i → B_i at pose j:

    ∂r/∂A_i = −n_ijᵀ,   ∂r/∂B_i = n_ijᵀ R_j,   ∂r/∂o_i = −1,   ∂r/∂κ_i = −ρ_ij.

With the full pose measured, leg i's residuals depend on leg i's parameters only: the
identification Jacobian is block diagonal and each leg is one independent 7- (8-) parameter
least-squares problem (Zhuang), solved by Levenberg-Marquardt (MINPACK's, through scipy) from the
nominal values. It needs N ≥ 7 (8) poses; ≈ 10-20 are usual (Masory, Bai; Zhuang used 12).

Poses whose orientation was not measured (a position-only tracker) bring 3 unknowns each: R_j =
exp(φ_j) R_j⁰ (R_j⁰ from the direct kinematics of the nominal model), ∂r_ij/∂φ_j = ((R_j B_i) ×
n_ij)ᵀ J_l(φ_j) (J_l the left Jacobian of SO(3)). The legs are then coupled through the φ_j and
the problem is solved as one. Without any measured orientation it is rank deficient: a rotation
Q of the platform points about C (B_i → Q B_i, R_j → R_j Qᵀ) leaves every residual unchanged, so
3 directions (δB_i = ω × B_i) are unobservable: rank 39 of 42 (Merlet L5639, digest §4.3); one
pose with its orientation measured fixes them (Tanaka). Here the rank is that of the geometry
columns after projecting out the pose unknowns (the Schur complement), so the count is the book's.

Observability (digest §4.2, §4.6): the SVD of the column-scaled Jacobian. Scaling: every length
parameter in metres (the columns are then dimensionless, ~1), the gain as κ_i ρ̄_i (metres, ρ̄_i the
mean reading), so that the singular values do not depend on units. Rank: singular values above
``RANK_RTOL`` σ_max; condition number σ_max/σ_min; O_1 = (σ_1 ⋯ σ_L)^(1/L) / √N (Borm-Menq, N the
number of poses; the geometric mean of the σ, i.e. Daney's √det(JᵀJ) to the power 1/L); the noise
amplification index σ_min²/σ_max (Nahvi). A rank-deficient problem is not solved: the result
names the unobservable directions.

Uncertainty: cov = σ̂² (JᵀJ)⁻¹ at the solution with σ̂² = Σ r² / (m − n), the residual variance;
the standard deviations are its diagonal. Quality (digest §4.3, Daney): per leg ε_i = max_j |r_ij|
on the fitted poses and on held-out ones (measurement and model error together).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np
from scipy.optimize import least_squares

from hexapod_kinematics.geometry import N_LEGS, HexapodGeometry
from hexapod_kinematics.rotations import exp_so3, hat, rotation_angle_between

MODELS = (42, 48)
"""42: A_i, B_i, one leg offset per leg; 48: plus a sensor gain per leg."""
RANK_RTOL = 1e-9
"""Singular values below this fraction of the largest count as zero (the structural
deficiencies are at rounding level, ~1e-16; the worst observable direction here is ~1e-3)."""
_COORDS = ('x', 'y', 'z')


class CalibrationError(ValueError):
    """The data cannot be calibrated as asked; the message says what is missing."""


def leg_parameter_names(model: int) -> tuple[str, ...]:
    """Names of one leg's parameters: A.x, A.y, A.z, B.x, B.y, B.z, offset (, gain)."""
    names = [f'A.{c}' for c in _COORDS] + [f'B.{c}' for c in _COORDS] + ['offset']
    return tuple(names + (['gain'] if model == 48 else []))


def parameter_names(model: int) -> tuple[str, ...]:
    """Every parameter, leg by leg: 'A1.x', ..., 'offset1', ('gain1',) 'A2.x', ..."""
    out = []
    for i in range(1, N_LEGS + 1):
        for name in leg_parameter_names(model):
            head, dot, tail = name.partition('.')
            out.append(f'{head}{i}{dot}{tail}')
    return tuple(out)


def parameters_per_leg(model: int) -> int:
    """7 for the 42-parameter model, 8 for 48; ``CalibrationError`` for anything else."""
    if model not in MODELS:
        raise CalibrationError(f'model must be one of {MODELS} parameters, got {model!r}')
    return 7 if model == 42 else 8


@dataclasses.dataclass(frozen=True, eq=False)
class PoseSet:
    """Measured poses and leg readings.

    positions : (N, 3) m, base frame (the platform origin C). rotations : (N, 3, 3), platform to
    base (any value where ``orientation_measured`` is False). orientation_measured : (N,) bool.
    readings : (N, 6) the leg sensors' readings (m), leg_1..leg_6.
    """

    positions: np.ndarray
    rotations: np.ndarray
    orientation_measured: np.ndarray
    readings: np.ndarray

    def __post_init__(self) -> None:
        P = np.asarray(self.positions, dtype=float)
        n = P.shape[0] if P.ndim == 2 else -1
        Rs = np.asarray(self.rotations, dtype=float)
        measured = np.asarray(self.orientation_measured, dtype=bool)
        rho = np.asarray(self.readings, dtype=float)
        if P.shape != (n, 3) or Rs.shape != (n, 3, 3) or measured.shape != (n,):
            raise CalibrationError(
                f'poses: positions (N, 3), rotations (N, 3, 3), orientation_measured (N,); got '
                f'{P.shape}, {Rs.shape}, {measured.shape}'
            )
        if rho.shape != (n, N_LEGS):
            raise CalibrationError(f'readings: need shape ({n}, {N_LEGS}), got {rho.shape}')
        for name, arr in (('positions', P), ('readings', rho), ('rotations', Rs[measured])):
            if not np.all(np.isfinite(arr)):
                raise CalibrationError(f'poses: {name} contain NaN or Inf')
        for name, arr in (
            ('positions', P),
            ('rotations', Rs),
            ('orientation_measured', measured),
            ('readings', rho),
        ):
            arr = np.array(arr)
            arr.setflags(write=False)
            object.__setattr__(self, name, arr)

    def __len__(self) -> int:
        return self.positions.shape[0]

    def subset(self, index) -> PoseSet:
        """The poses at ``index`` (an index array or a boolean mask)."""
        return PoseSet(
            self.positions[index],
            self.rotations[index],
            self.orientation_measured[index],
            self.readings[index],
        )

    @property
    def n_unoriented(self) -> int:
        return int(np.count_nonzero(~self.orientation_measured))


# --- the model ---------------------------------------------------------------------------------


def leg_vector(geometry: HexapodGeometry, leg: int) -> np.ndarray:
    """(8,) [A (3), B (3), offset, gain] of leg ``leg`` (0-based) of ``geometry``."""
    return np.concatenate(
        [
            geometry.base_points[leg],
            geometry.platform_points[leg],
            [geometry.leg_offsets[leg], geometry.sensor_gains[leg]],
        ]
    )


def leg_residuals(x: np.ndarray, P: np.ndarray, Rs: np.ndarray, rho: np.ndarray) -> np.ndarray:
    """(N,) m: r_j = ‖p_j + R_j B − A‖ − (κ ρ_j + o) for one leg's x = [A, B, o(, κ)]."""
    gain = x[7] if x.size > 7 else 1.0
    v = P + Rs @ x[3:6] - x[:3]
    return np.sqrt(np.einsum('ni,ni->n', v, v)) - (gain * rho + x[6])


def leg_jacobian(x: np.ndarray, P: np.ndarray, Rs: np.ndarray, rho: np.ndarray) -> np.ndarray:
    """(N, 7|8) ∂r_j/∂x (module docstring), same x as ``leg_residuals``."""
    v = P + Rs @ x[3:6] - x[:3]
    n = v / np.sqrt(np.einsum('ni,ni->n', v, v))[:, None]
    J = np.empty((P.shape[0], x.size))
    J[:, :3] = -n
    J[:, 3:6] = np.einsum('ni,nij->nj', n, Rs)
    J[:, 6] = -1.0
    if x.size > 7:
        J[:, 7] = -rho
    return J


def column_scales(model: int, readings: np.ndarray) -> np.ndarray:
    """(6k,) scale s of each parameter, J_scaled = J diag(s): 1 for lengths (m), 1/ρ̄_i for the
    gain of leg i (a change δκ is the length change δκ ρ̄_i)."""
    k = parameters_per_leg(model)
    s = np.ones((N_LEGS, k))
    if k == 8:
        mean = np.mean(np.abs(readings), axis=0)
        s[:, 7] = np.where(mean > 0.0, 1.0 / np.where(mean > 0.0, mean, 1.0), 1.0)
    return s.ravel()


def left_jacobian(phi: np.ndarray) -> np.ndarray:
    """(3, 3) J_l(φ): d exp(φ) = (J_l dφ)^ exp(φ)."""
    theta2 = float(phi @ phi)
    W = hat(phi)
    if theta2 < 1e-12:
        return np.eye(3) + 0.5 * W + (W @ W) / 6.0
    theta = math.sqrt(theta2)
    return (
        np.eye(3)
        + ((1.0 - math.cos(theta)) / theta2) * W
        + ((theta - math.sin(theta)) / (theta2 * theta)) * (W @ W)
    )


# --- observability -----------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class Observability:
    """SVD of a column-scaled identification Jacobian (module docstring).

    n_parameters, rank; singular_values (n_parameters,) descending (zeros beyond the rows);
    condition σ_max/σ_min (inf when rank deficient); o1 Borm-Menq's O_1 (0 when deficient);
    noise_amplification σ_min²/σ_max (0 when deficient); n_poses; unobservable: one description
    per direction of the null space (empty when of full rank).
    """

    n_parameters: int
    rank: int
    singular_values: np.ndarray
    condition: float
    o1: float
    noise_amplification: float
    n_poses: int
    unobservable: tuple[str, ...] = ()

    @property
    def full_rank(self) -> bool:
        return self.rank == self.n_parameters


def _describe_vector(v: np.ndarray, names: Sequence[str]) -> str:
    v = v / np.max(np.abs(v))
    if v[np.argmax(np.abs(v))] < 0:
        v = -v
    order = np.argsort(-np.abs(v))
    terms = [f'{v[k]:+.3g} {names[k]}' for k in order if abs(v[k]) >= 0.25]
    return ' '.join(terms)


def describe_null_space(
    null: np.ndarray, names: Sequence[str], known: Sequence[tuple[str, np.ndarray]] = ()
) -> tuple[str, ...]:
    """One description per direction of ``null`` (n, d), orthonormal columns: first the ``known``
    directions (description, (n,) vector) that lie in it, then the rest as combinations of the
    parameters (the largest components, scaled to 1; scaled units)."""
    d = null.shape[1]
    if d == 0:
        return ()
    out, matched = [], []
    for description, vector in known:
        u = np.asarray(vector, dtype=float)
        u = u / np.linalg.norm(u)
        if np.linalg.norm(u - null @ (null.T @ u)) < 1e-6:
            out.append(description)
            matched.append(u)
    if matched:
        M = np.array(matched).T
        rank = int(np.linalg.matrix_rank(M, tol=1e-6))
        coeff = null.T @ M  # the matched directions in the null basis
        U, _, _ = np.linalg.svd(coeff, full_matrices=True)
        rest = null @ U[:, rank:]
    else:
        rest = null
    out += [_describe_vector(rest[:, j], names) for j in range(rest.shape[1])]
    return tuple(out)


def observability(
    J_scaled: np.ndarray,
    n_poses: int,
    names: Sequence[str],
    known: Sequence[tuple[str, np.ndarray]] = (),
) -> Observability:
    """Rank, conditioning and O_1 of a column-scaled Jacobian (m, n) of ``n_poses`` poses."""
    n = J_scaled.shape[1]
    _, s, Vt = np.linalg.svd(J_scaled, full_matrices=True)
    sv = np.zeros(n)
    sv[: s.size] = s
    smax = sv[0] if n else 0.0
    rank = int(np.count_nonzero(sv > RANK_RTOL * smax)) if smax > 0.0 else 0
    full = rank == n
    null = Vt[rank:].T
    return Observability(
        n_parameters=n,
        rank=rank,
        singular_values=sv,
        condition=float(smax / sv[-1]) if full else math.inf,
        o1=float(np.exp(np.mean(np.log(sv))) / math.sqrt(n_poses)) if full else 0.0,
        noise_amplification=float(sv[-1] ** 2 / smax) if full else 0.0,
        n_poses=n_poses,
        unobservable=() if full else describe_null_space(null, names, known),
    )


def _platform_rotation_directions(x: np.ndarray, model: int) -> list[tuple[str, np.ndarray]]:
    """The gauge of a position-only calibration: rotating every B_i about C, δB_i = ω × B_i."""
    k = 7 if model == 42 else 8
    out = []
    for axis in range(3):
        w = np.zeros(3)
        w[axis] = 1.0
        v = np.zeros(N_LEGS * k)
        for i in range(N_LEGS):
            v[i * k + 3 : i * k + 6] = np.cross(w, x[i * k + 3 : i * k + 6])
        out.append(
            (
                f'rotation of B_1..B_6 about the platform {_COORDS[axis]} axis through C '
                f'(δB_i = e_{_COORDS[axis]} × B_i): no pose has its orientation measured, so the '
                'platform frame can turn freely',
                v,
            )
        )
    return out


def _translation_only_directions(R0: np.ndarray, k: int, leg: int) -> list[tuple[str, np.ndarray]]:
    """A degenerate pose set: the platform never rotated, so A_i and B_i move together."""
    out = []
    for axis in range(3):
        v = np.zeros(k)
        e = np.zeros(3)
        e[axis] = 1.0
        v[:3] = R0 @ e
        v[3:6] = e
        out.append(
            (
                f'A{leg} and B{leg} together (δA = R δB, δB along platform {_COORDS[axis]}): the '
                'orientation is the same at every pose',
                v,
            )
        )
    return out


# --- identification ----------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class LegCalibration:
    """One leg's result (parameters in SI: m, gain dimensionless).

    leg : 1..6. names : its parameter names. nominal, identified, std : (k,) (identified and
    std NaN when not identifiable; std NaN without redundancy). observability : of its
    (projected) columns. sigma : residual standard deviation estimate, m. rms_fit, eps_fit :
    RMS and max |r| on the fitted poses, m (Daney's ε_i). eps_holdout : max |r| on the held-out
    poses with orientation (None without any).
    """

    leg: int
    names: tuple[str, ...]
    nominal: np.ndarray
    identified: np.ndarray
    std: np.ndarray
    observability: Observability
    sigma: float
    rms_fit: float
    eps_fit: float
    eps_holdout: float | None


@dataclasses.dataclass(frozen=True)
class Calibration:
    """The identification (``identify``).

    model : 42 or 48. n_fit, n_holdout, n_unoriented : pose counts (unoriented: fitted poses
    without orientation). legs : 6 ``LegCalibration``. observability : of all the geometry
    parameters (after projecting out the pose unknowns). geometry : the identified
    ``HexapodGeometry`` (the nominal limits and home pose), None when not identifiable.
    covariance : (6k, 6k) of the parameters (SI), None when not identifiable. iterations :
    residual evaluations of the solver(s).
    """

    model: int
    n_fit: int
    n_holdout: int
    n_unoriented: int
    legs: tuple[LegCalibration, ...]
    observability: Observability
    geometry: HexapodGeometry | None
    covariance: np.ndarray | None
    iterations: int

    @property
    def identifiable(self) -> bool:
        return self.geometry is not None


def required_poses(model: int, n_unoriented: int = 0) -> int:
    """Fewest poses for the parameters: k a leg with full poses; with u poses lacking
    orientation, 6 N ≥ 6 k + 3 u equations (and N ≥ k)."""
    k = parameters_per_leg(model)
    if n_unoriented == 0:
        return k
    return max(k, math.ceil((6 * k + 3 * n_unoriented) / 6))


def _covariance(J: np.ndarray, scale: np.ndarray, sigma2: float) -> np.ndarray:
    """σ² (JᵀJ)⁻¹ through the SVD of the scaled J (J diag(scale))."""
    _, s, Vt = np.linalg.svd(J * scale, full_matrices=False)
    inv = (Vt.T / (s * s)) @ Vt
    return sigma2 * inv * np.outer(scale, scale)


def _solve(fun, jac, x0: np.ndarray) -> tuple[np.ndarray, int]:
    result = least_squares(
        fun, x0, jac=jac, method='lm', xtol=1e-15, ftol=1e-15, gtol=1e-15, max_nfev=2000
    )
    if result.status <= 0:
        raise CalibrationError(f'Levenberg-Marquardt did not converge: {result.message}')
    return result.x, int(result.nfev)


def identify(
    fit: PoseSet,
    nominal: HexapodGeometry,
    model: int = 42,
    holdout: PoseSet | None = None,
    initial_rotations: np.ndarray | None = None,
) -> Calibration:
    """Identify the model (42 or 48 parameters) from the poses ``fit`` starting at ``nominal``
    (the 42-parameter model keeps ``nominal``'s sensor gains: 1, unless it was calibrated).

    ``holdout``: poses kept out of the fit, for ε on unseen data. ``initial_rotations`` (N, 3, 3):
    the starting orientations of the poses without a measured one (default: the direct
    kinematics of ``nominal``). Raises ``CalibrationError`` when there are fewer poses than
    parameters; a rank-deficient problem returns a ``Calibration`` with ``geometry`` None and the
    unobservable directions in ``observability.unobservable``.
    """
    k = parameters_per_leg(model)
    n = len(fit)
    u = fit.n_unoriented
    need = required_poses(model, u)
    if n < need:
        what = f'{k} parameters per leg ({N_LEGS * k} in all, one equation per leg and pose)'
        if u:
            what += f' plus 3 orientation unknowns for each of the {u} poses without orientation'
        raise CalibrationError(f'{n} static poses to fit, need at least {need}: {what}')
    gains = nominal.sensor_gains
    if k == 7 and not np.all(gains == 1.0):
        # The 42-parameter model keeps the nominal gains: identify on gain-scaled readings.
        def scaled(poses):
            if poses is None:
                return None
            return PoseSet(poses.positions, poses.rotations, poses.orientation_measured,
                           poses.readings * gains)  # fmt: skip

        unit = dataclasses.replace(nominal, sensor_gains=np.ones(N_LEGS))
        result = identify(scaled(fit), unit, model, scaled(holdout), initial_rotations)
        if result.geometry is None:
            return result
        geometry = dataclasses.replace(result.geometry, sensor_gains=gains)
        return dataclasses.replace(result, geometry=geometry)
    if u == 0:
        return _identify_per_leg(fit, nominal, model, holdout)
    return _identify_coupled(fit, nominal, model, holdout, initial_rotations)


def parameter_vector(geometry: HexapodGeometry, k: int) -> np.ndarray:
    """(6k,) the parameters of ``geometry``, leg by leg ([A, B, offset(, gain)], k = 7 or 8)."""
    return np.concatenate([leg_vector(geometry, i)[:k] for i in range(N_LEGS)])


def _geometry(nominal: HexapodGeometry, x: np.ndarray, k: int) -> HexapodGeometry:
    X = x.reshape(N_LEGS, k)
    return dataclasses.replace(
        nominal,
        base_points=X[:, :3],
        platform_points=X[:, 3:6],
        leg_offsets=X[:, 6],
        sensor_gains=X[:, 7] if k == 8 else np.ones(N_LEGS),
    )


def _holdout_eps(x_leg: np.ndarray, holdout: PoseSet | None, leg: int) -> float | None:
    if holdout is None or not np.any(holdout.orientation_measured):
        return None
    h = holdout.subset(holdout.orientation_measured)
    r = leg_residuals(x_leg, h.positions, h.rotations, h.readings[:, leg])
    return float(np.max(np.abs(r)))


def _unidentified(
    fit, nominal, model, k, obs_legs, obs_all, holdout_n, iterations=0
) -> Calibration:
    names = leg_parameter_names(model)
    nan = np.full(k, math.nan)
    legs = tuple(
        LegCalibration(
            i + 1, names, leg_vector(nominal, i)[:k], nan, nan, obs_legs[i],
            math.nan, math.nan, math.nan, None,
        )
        for i in range(N_LEGS)
    )  # fmt: skip
    return Calibration(
        model, len(fit), holdout_n, fit.n_unoriented, legs, obs_all, None, None, iterations
    )


def _identify_per_leg(fit, nominal, model, holdout) -> Calibration:
    k = parameters_per_leg(model)
    n = len(fit)
    names = leg_parameter_names(model)
    all_names = parameter_names(model)
    scales = column_scales(model, fit.readings).reshape(N_LEGS, k)
    P, Rs = fit.positions, fit.rotations
    x0 = parameter_vector(nominal, k)
    holdout_n = 0 if holdout is None else len(holdout)

    def leg_obs(i: int, x: np.ndarray) -> Observability:
        J = leg_jacobian(x, P, Rs, fit.readings[:, i]) * scales[i]
        leg_names = all_names[i * k : (i + 1) * k]
        return observability(J, n, leg_names, _translation_only_directions(Rs[0], k, i + 1))

    obs0 = [leg_obs(i, x0[i * k : (i + 1) * k]) for i in range(N_LEGS)]
    if not all(o.full_rank for o in obs0):
        J_all = identification_jacobian(x0, fit, k) * scales.ravel()
        return _unidentified(
            fit, nominal, model, k, obs0, observability(J_all, n, all_names), holdout_n
        )
    x = np.empty_like(x0)
    legs, iterations = [], 0
    covariance = np.zeros((N_LEGS * k, N_LEGS * k))
    for i in range(N_LEGS):
        rho = fit.readings[:, i]
        sl = slice(i * k, (i + 1) * k)
        xi, nfev = _solve(
            lambda z, rho=rho: leg_residuals(z, P, Rs, rho),
            lambda z, rho=rho: leg_jacobian(z, P, Rs, rho),
            x0[sl],
        )
        iterations += nfev
        x[sl] = xi
        r = leg_residuals(xi, P, Rs, rho)
        sigma2 = float(r @ r) / (n - k) if n > k else math.nan
        cov = _covariance(leg_jacobian(xi, P, Rs, rho), scales[i], sigma2)
        covariance[sl, sl] = cov
        legs.append(
            LegCalibration(
                leg=i + 1,
                names=names,
                nominal=x0[sl].copy(),
                identified=xi,
                std=np.sqrt(np.diag(cov)),
                observability=leg_obs(i, xi),
                sigma=math.sqrt(sigma2),
                rms_fit=float(np.sqrt(np.mean(r * r))),
                eps_fit=float(np.max(np.abs(r))),
                eps_holdout=_holdout_eps(xi, holdout, i),
            )
        )
    J_all = identification_jacobian(x, fit, k) * scales.ravel()
    return Calibration(
        model=model,
        n_fit=n,
        n_holdout=holdout_n,
        n_unoriented=0,
        legs=tuple(legs),
        observability=observability(J_all, n, all_names),
        geometry=_geometry(nominal, x, k),
        covariance=covariance,
        iterations=iterations,
    )


def identification_jacobian(x: np.ndarray, fit: PoseSet, k: int) -> np.ndarray:
    """(6N, 6k) the whole identification Jacobian at parameters x (6k,), unscaled, rows pose-major
    (j·6 + i); block diagonal in the legs."""
    n = len(fit)
    J = np.zeros((n * N_LEGS, N_LEGS * k))
    for i in range(N_LEGS):
        J[i::N_LEGS, i * k : (i + 1) * k] = leg_jacobian(
            x[i * k : (i + 1) * k], fit.positions, fit.rotations, fit.readings[:, i]
        )
    return J


def initial_orientations(fit: PoseSet, nominal: HexapodGeometry) -> np.ndarray:
    """(N, 3, 3) starting orientations: the measured ones, and for the others the direct
    kinematics of ``nominal`` from the readings, started at the measured position."""
    from hexapod_kinematics.direct_kinematics import DirectKinematics

    dk = DirectKinematics(nominal, backend='numpy', check_limits=False, certify=False)
    out = np.array(fit.rotations, dtype=float)
    for j in np.nonzero(~fit.orientation_measured)[0]:
        lengths = nominal.lengths_from_readings(fit.readings[j])
        result = dk.solve(lengths, position=fit.positions[j], rotation=nominal.home_rotation)
        out[j] = result.rotation if result.converged else nominal.home_rotation
    return out


def _identify_coupled(fit, nominal, model, holdout, initial_rotations) -> Calibration:
    k = parameters_per_leg(model)
    n = len(fit)
    g = N_LEGS * k
    names = leg_parameter_names(model)
    all_names = parameter_names(model)
    free = np.nonzero(~fit.orientation_measured)[0]
    u = free.size
    R0 = initial_orientations(fit, nominal) if initial_rotations is None else initial_rotations
    R0 = np.array(R0, dtype=float)
    P, rho = fit.positions, fit.readings
    scales = column_scales(model, rho)
    holdout_n = 0 if holdout is None else len(holdout)

    def rotations(z: np.ndarray) -> np.ndarray:
        Rs = R0.copy()
        for m, j in enumerate(free):
            Rs[j] = exp_so3(z[g + 3 * m : g + 3 * m + 3]) @ R0[j]
        return Rs

    def fun(z: np.ndarray) -> np.ndarray:
        Rs = rotations(z)
        r = np.empty(n * N_LEGS)
        for i in range(N_LEGS):
            r[i::N_LEGS] = leg_residuals(z[i * k : (i + 1) * k], P, Rs, rho[:, i])
        return r

    def jac(z: np.ndarray) -> np.ndarray:
        Rs = rotations(z)
        fake = PoseSet(P, Rs, np.ones(n, bool), rho)
        J = np.zeros((n * N_LEGS, g + 3 * u))
        J[:, :g] = identification_jacobian(z[:g], fake, k)
        for m, j in enumerate(free):
            Jl = left_jacobian(z[g + 3 * m : g + 3 * m + 3])
            for i in range(N_LEGS):
                b = z[i * k + 3 : i * k + 6]
                w = Rs[j] @ b
                v = P[j] + w - z[i * k : i * k + 3]
                nv = v / np.linalg.norm(v)
                J[j * N_LEGS + i, g + 3 * m : g + 3 * m + 3] = np.cross(w, nv) @ Jl
        return J

    def projected(z: np.ndarray) -> np.ndarray:
        """Geometry columns with the pose unknowns projected out (the Schur complement)."""
        J = jac(z)
        Jg = J[:, :g] * scales
        for m, j in enumerate(free):
            rows = slice(j * N_LEGS, (j + 1) * N_LEGS)
            Q, _ = np.linalg.qr(J[rows, g + 3 * m : g + 3 * m + 3])
            Jg[rows] -= Q @ (Q.T @ Jg[rows])
        return Jg

    def leg_obs(Jg: np.ndarray) -> list[Observability]:
        out = []
        for i in range(N_LEGS):
            cols = slice(i * k, (i + 1) * k)
            out.append(observability(Jg[:, cols], n, all_names[cols]))
        return out

    z0 = np.concatenate([parameter_vector(nominal, k), np.zeros(3 * u)])
    known = _platform_rotation_directions(z0[:g], model) if u == n else []
    Jg0 = projected(z0)
    obs0 = observability(Jg0, n, all_names, known)
    if not obs0.full_rank:
        return _unidentified(fit, nominal, model, k, leg_obs(Jg0), obs0, holdout_n)
    z, nfev = _solve(fun, jac, z0)
    r = fun(z)
    dof = n * N_LEGS - g - 3 * u
    sigma2 = float(r @ r) / dof if dof > 0 else math.nan
    Jg = projected(z)
    cov = _covariance(Jg, np.ones(g), sigma2) * np.outer(scales, scales)
    std = np.sqrt(np.diag(cov))
    obs_legs = leg_obs(Jg)
    legs = []
    for i in range(N_LEGS):
        sl = slice(i * k, (i + 1) * k)
        ri = r[i::N_LEGS]
        legs.append(
            LegCalibration(
                leg=i + 1,
                names=names,
                nominal=z0[sl].copy(),
                identified=z[sl].copy(),
                std=std[sl],
                observability=obs_legs[i],
                sigma=math.sqrt(sigma2) if dof > 0 else math.nan,
                rms_fit=float(np.sqrt(np.mean(ri * ri))),
                eps_fit=float(np.max(np.abs(ri))),
                eps_holdout=_holdout_eps(z[sl], holdout, i),
            )
        )
    return Calibration(
        model=model,
        n_fit=n,
        n_holdout=holdout_n,
        n_unoriented=u,
        legs=tuple(legs),
        observability=observability(Jg, n, all_names),
        geometry=_geometry(nominal, z[:g], k),
        covariance=cov,
        iterations=nfev,
    )


def pose_errors(geometry: HexapodGeometry, poses: PoseSet) -> tuple[np.ndarray, np.ndarray]:
    """((N,) m, (N,) rad): distance and rotation angle between the direct kinematics of
    ``geometry`` on each pose's readings and the measured pose (NaN where the DK fails, and
    for the angle where the orientation was not measured). The accuracy a controller using
    ``geometry`` gets at these poses."""
    from hexapod_kinematics.direct_kinematics import DirectKinematics

    dk = DirectKinematics(geometry, backend='numpy', check_limits=False, certify=False)
    dp = np.full(len(poses), math.nan)
    da = np.full(len(poses), math.nan)
    for j in range(len(poses)):
        lengths = geometry.lengths_from_readings(poses.readings[j])
        guess = poses.rotations[j] if poses.orientation_measured[j] else geometry.home_rotation
        res = dk.solve(lengths, position=poses.positions[j], rotation=guess)
        if not res.converged:
            continue
        dp[j] = float(np.linalg.norm(res.position - poses.positions[j]))
        if poses.orientation_measured[j]:
            da[j] = rotation_angle_between(res.rotation, poses.rotations[j])
    return dp, da

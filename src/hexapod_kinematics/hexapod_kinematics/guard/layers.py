"""The guard's layers at one pose: margins, verdicts, warn flags, and their result types.

Layers, in the fixed evaluation order (cheap and exact first, digest seed-ch5-7 §7.1):

1. ``workspace``: user workspace, a cylinder (radius about a vertical axis, z range) or a box in
   position, plus tilt θ = angle(platform z, base z) and torsion σ (Bonev's tilt-and-torsion
   R = Rz(φ) Ry(θ) Rz(σ − φ), digest §4.2 with the −φ the book's description omits, seed L4245;
   σ = atan2(r21 − r12, r11 + r22) = 2 atan2(q_z, q_w) is the rotation about the platform normal
   left after the shortest tilt).
2. ``leg_stroke``: ρ_min ≤ ρ_i ≤ ρ_max (Merlet eq. 3.10), margin min(ρ − ρ_min, ρ_max − ρ).
3. ``joint_angle``: cone model (digest §4.6), base U joint angle(n_i, a_i) and platform S joint
   angle(−n_i, R m_i) against their half-angles.
4. ``leg_interference``: 15 segment distances A_iB_i–A_jB_j minus r_i + r_j (seed L4575-4577,
   Ericson's segment distance, digest §4.7); pairs sharing a joint are excluded.
5. ``singularity``: (a) assembly mode, the signed σ_min(J_n⁻¹) (sign of det J⁻¹ times the sign at
   the home pose, times σ_min), which is continuous and vanishes exactly where det J⁻¹ changes
   sign (§6.7, seed L4112); (b) conditioning 1/κ₂(J_n⁻¹) − stop, with J_n⁻¹ the inverse Jacobian
   with its rotation columns divided by the characteristic length (``GuardConfig``: why that
   length, and why not the raw κ, seed L3288, L4081-4083); (c) static leg forces holding gravity
   plus the configured external wrench, τ = (J⁻ᵀ)⁻¹ 𝓕 (Merlet eq. 8.2), against leg_force_max.
6. ``actuator_limits``: along the reference, ρ̇ = J⁻¹ W (eq. 5.40), ρ̈ = n·a_B + (‖v_B‖² − ρ̇²)/ρ
   (digest §1.7, corrected eq. 5.51) and the leg forces of the machine's dynamic model: the closed
   chain of ``hexapod_kinematics.dynamics`` (platform with payload, and each leg's cylinder and
   rod with their masses and inertias), the model the controller computes with and the plant
   integrates, evaluated in the kernel (``dynamics.kernels.leg_forces``; equal to Pinocchio's
   inverse dynamics to rounding, ``test_guard_dynamics.py``). Leaving the legs out understates the
   forces by 30-50 % on the demo program (6.11 N against 11.22 N at home with 1.5 m/s² lateral).
   The static-force slot of ``singularity`` stays the platform's statics (its Lipschitz bound is
   derived for it); the legs' weight is in the actuator layer's forces at every sample.

Every margin is in physical units (m, rad, N, m/s, m/s², or dimensionless for the two indices),
positive inside. A slot is violated when its margin is below its stop band (default 0: the limit).

Lipschitz bounds (used by ``validate_path`` and by the runtime brake; implemented in
``kernel.change_bound``; ``test_guard_lipschitz.py`` checks them numerically). For a motion with
twist (V, Ω), v = ‖V‖, ω = ‖Ω‖, b_i = CB_i, v_B,i = V + Ω × b_i, ‖v_B,i‖ ≤ v + ω|b_i|:

* position margin (cylinder, box): |ṁ| ≤ v. Tilt: the platform normal u = R e_z moves at
  |u̇| = |Ω × u| ≤ ω, and the angle to a fixed vector is 1-Lipschitz on the sphere: |θ̇| ≤ ω.
* torsion: with q = (x, y, z, w), σ = 2 atan2(z, w), q̇ = ½ (Ω, 0) ⊗ q gives
  σ̇ = Ω_z + [Ω_x (wy + zx) + Ω_y (zy − wx)]/(z² + w²), so |σ̇| ≤ |Ω_z| + |Ω_xy| tan(θ/2)
  ≤ ω / cos(θ/2), with θ bounded above along the motion by the tilt bound.
* stroke: |ρ̇_i| = |n_i·v_B,i| ≤ v + ω|b_i| (exact).
* base joint: |d angle(n, a)/dt| ≤ |ṅ| = |v_B⊥|/ρ ≤ (v + ω|b|)/ρ_lo; platform joint, measured in
  the platform frame: |d(Rᵀn)/dt| = |ṅ − Ω × n| ≤ (v + ω|b|)/ρ_lo + ω. ρ_lo is a lower bound of ρ
  along the motion (from the stroke bound above).
* interference: the points of leg i, A_i + s l_i, s ∈ [0, 1], move at s v_B,i; the relative
  velocity of two of them is (s − t)V + Ω × (s b_i − t b_j), so |ḋ_ij| ≤ v + ω max(|b_i|, |b_j|,
  |b_i − b_j|) (a minimum over a family of functions with that rate).
* σ_min(J_n⁻¹) (Weyl: singular values are 1-Lipschitz in the spectral norm): |σ̇| ≤ ‖J̇_n⁻¹‖_F,
  row i of J̇_n⁻¹ = [ṅ_i, ((Ω × b_i) × n_i + b_i × ṅ_i)/L], |ṅ_i| ≤ g_i = (v + ω|b_i|)/ρ_lo,i, so
  ‖row_i‖ ≤ g_i √(1 + |b_i|²/L²) + ω|b_i|/L = α_i v + β_i ω and ‖J̇_n⁻¹‖_F ≤ ‖α‖ v + ‖β‖ ω.
  The signed assembly margin has the same bound (it is continuous through det = 0).
* 1/κ = σ_min/σ_max with σ_max ≥ ‖J_n⁻¹‖_F/√6 ≥ 1 (every row has |n_i| = 1): |d(1/κ)/dt| ≤ 2 L_σ.
* static force: τ = N⁻¹ f with N = J_n⁻ᵀ, f = [F, M/L]: τ̇ = N⁻¹(ḟ − Ṅ τ), so |τ̇_i| ≤ ‖τ̇‖ ≤
  (‖ḟ‖ + L_σ ‖f‖/σ_lo)/σ_lo, ‖f‖ ≤ F̄ = √(|m g + F_ext|² + ((m|g||c| + |M_ext|)/L)²),
  ‖ḟ‖ ≤ ω m|g||c|/L (only gravity's moment turns with the platform), σ_lo a lower bound of σ_min.
* actuator layer: depends on the path's acceleration and jerk, not on its speed bound: no bound
  (checked at samples only), except the velocity, bounded by v̄ + ω̄|b_i| over a whole path.

Integrated over a motion, each bound becomes (coefficient of v)·(path length of C) +
(coefficient of ω)·(rotation angle travelled), which is how ``change_bound`` takes it.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np

from hexapod_kinematics.guard import kernel as kn
from hexapod_kinematics.guard.config import (
    INPUT,
    LAYER_BITS,
    LAYER_SLICES,
    LAYERS,
    SLOT_CHECK,
    SLOT_INDEX,
    SLOT_LABEL,
    SLOT_LAYER,
    SLOT_UNIT,
    GuardConfig,
)
from hexapod_kinematics.rotations import check_quaternion, quaternion_to_matrix

STATUS_MESSAGES = {
    kn.S_NON_FINITE: 'pose, twist or acceleration contains NaN or Inf',
    kn.S_NOT_A_ROTATION: f'rotation is not orthonormal with det +1 (tolerance '
    f'{kn.ROTATION_TOLERANCE:g})',
}


class GuardInputError(ValueError):
    """A command given to the guard is malformed (shape, NaN/Inf, non-unit quaternion, time)."""


def format_quantity(value: float, unit: str) -> str:
    """Human-readable value: m as mm, rad as deg, others as they are."""
    if not math.isfinite(value):
        return f'{value} {unit}'
    if unit == 'm':
        return f'{value * 1e3:.3f} mm'
    if unit == 'rad':
        return f'{math.degrees(value):.3f} deg'
    if unit == 'm/s':
        return f'{value * 1e3:.3f} mm/s'
    if unit == 'm/s²':
        return f'{value:.4g} m/s²'
    if unit == 'N':
        return f'{value:.3f} N'
    return f'{value:.4g}'


@dataclasses.dataclass(frozen=True)
class Margin:
    """One checked quantity: ``value`` is the signed margin in ``unit`` (positive inside).

    layer : one of ``LAYERS``; check : e.g. 'length', 'base_joint', 'distance', 'conditioning';
    label : 'leg_3', 'leg_1/leg_2', 'position'; index : leg (0-5) or pair (0-14), -1 if none;
    threshold : the stop band (the margin below which the slot is violated); warn_band : the
    margin below which it warns; detail : e.g. 'above max' for a leg that is too long.
    """

    layer: str
    check: str
    label: str
    index: int
    value: float
    unit: str
    threshold: float
    warn_band: float
    scale: float
    detail: str = ''

    @property
    def ok(self) -> bool:
        return self.value >= self.threshold

    @property
    def warn(self) -> bool:
        return self.value < self.warn_band

    @property
    def normalized(self) -> float:
        """value / scale: comparable across checks of one layer (used to pick the worst)."""
        return self.value / self.scale

    def describe(self) -> str:
        what = f'{self.check} {self.label}' if self.label != self.check else self.check
        if self.detail:
            what += f' ({self.detail})'
        return f'{what}: margin {format_quantity(self.value, self.unit)}'


@dataclasses.dataclass(frozen=True)
class LayerResult:
    """One layer: verdict, warn flag, the worst slot, and every slot's margin."""

    name: str
    enabled: bool
    ok: bool
    warn: bool
    worst: Margin | None
    margins: tuple[Margin, ...]

    @property
    def margin(self) -> float:
        """The worst slot's margin (physical unit of ``worst.unit``); +inf if nothing checked."""
        return self.worst.value if self.worst is not None else math.inf


def _detail(slot: int, aux: np.ndarray, config: GuardConfig) -> str:
    check = SLOT_CHECK[slot]
    i = SLOT_INDEX[slot]
    if check == 'length':
        rho = aux[kn.X_RHO + i]
        mid = 0.5 * (config.geometry.leg_length_min[i] + config.geometry.leg_length_max[i])
        side = 'max' if rho > mid else 'min'
        return f'length {rho:.6f} m, toward {side}'
    if check in ('base_joint', 'platform_joint'):
        base = kn.X_BASE_ANGLE if check == 'base_joint' else kn.X_PLATFORM_ANGLE
        return f'angle {math.degrees(aux[base + i]):.3f} deg'
    if check == 'distance':
        return f'distance {aux[kn.X_DISTANCE + i] * 1e3:.3f} mm'
    if check == 'assembly_mode':
        return f'det J⁻¹ = {aux[kn.X_DET]:.6g} m³, sign at home {config.assembly_sign:+.0f}'
    if check == 'conditioning':
        return f'1/κ = {aux[kn.X_INV_COND]:.5g}, stop {config.conditioning_stop:.5g}'
    if check == 'static_force':
        return f'τ = {aux[kn.X_TAU_STATIC + i]:.3f} N'
    if check == 'velocity':
        return f'ρ̇ = {aux[kn.X_RHO_DOT + i]:.5g} m/s'
    if check == 'acceleration':
        return f'ρ̈ = {aux[kn.X_RHO_DDOT + i]:.5g} m/s²'
    if check == 'force':
        return f'τ = {aux[kn.X_TAU_DYNAMIC + i]:.3f} N'
    if check == 'tilt':
        return f'tilt {math.degrees(aux[kn.X_TILT]):.3f} deg'
    if check == 'torsion':
        return f'torsion {math.degrees(aux[kn.X_TORSION]):.3f} deg'
    return ''


def margin_of(
    config: GuardConfig,
    margins: np.ndarray,
    aux: np.ndarray,
    slot: int,
    *,
    threshold: np.ndarray | None = None,
) -> Margin:
    """The ``Margin`` of one slot from a margins vector (K,) and its aux vector."""
    thr = config.stop_band if threshold is None else threshold
    return Margin(
        layer=LAYERS[SLOT_LAYER[slot]],
        check=SLOT_CHECK[slot],
        label=SLOT_LABEL[slot],
        index=SLOT_INDEX[slot],
        value=float(margins[slot]),
        unit=SLOT_UNIT[slot],
        threshold=float(thr[slot]),
        warn_band=float(config.warn_band[slot]),
        scale=float(config.slot_scale[slot]),
        detail=_detail(slot, aux, config),
    )


def worst_slot(
    config: GuardConfig, margins: np.ndarray, layer: str, threshold: np.ndarray | None = None
) -> int:
    """Slot of ``layer`` with the smallest margin relative to its scale (violated slots first)."""
    thr = config.stop_band if threshold is None else threshold
    sl = LAYER_SLICES[layer]
    m = margins[sl]
    norm = (m - thr[sl]) / config.slot_scale[sl]
    return int(sl.start + np.argmin(norm))


class GuardReport:
    """All layers at one pose: built from the kernel's margins (K,) and aux (N_AUX,) arrays.

    Cheap to construct (two array copies); ``layers``, ``first_violation`` and the descriptions
    are computed on first access. ``status`` is 0 for a well-formed pose, else the input problem
    (``input_error`` says which).
    """

    __slots__ = ('__dict__', 'aux', 'config', 'margins', 'status', 'threshold')

    def __init__(
        self,
        config: GuardConfig,
        margins: np.ndarray,
        aux: np.ndarray,
        status: int = kn.S_OK,
        threshold: np.ndarray | None = None,
    ) -> None:
        self.config = config
        self.margins = margins
        self.aux = aux
        self.status = int(status)
        self.threshold = config.stop_band if threshold is None else threshold

    @property
    def input_error(self) -> str | None:
        return STATUS_MESSAGES.get(self.status) if self.status != kn.S_OK else None

    @functools.cached_property
    def violated_slots(self) -> np.ndarray:
        """Indices of the slots below their stop band, in layer order."""
        return np.nonzero(self.margins < self.threshold)[0]

    @property
    def ok(self) -> bool:
        return self.status == kn.S_OK and self.violated_slots.size == 0

    @functools.cached_property
    def first_violated_layer(self) -> str | None:
        """Name of the first violated layer in evaluation order (``'input'`` for bad input)."""
        if self.status != kn.S_OK:
            return INPUT
        if self.violated_slots.size == 0:
            return None
        return LAYERS[SLOT_LAYER[self.violated_slots[0]]]

    @functools.cached_property
    def first_violation(self) -> Margin | None:
        """The worst slot of the first violated layer (None if every layer passes)."""
        layer = self.first_violated_layer
        if layer is None or layer == INPUT:
            return None
        return margin_of(
            self.config,
            self.margins,
            self.aux,
            worst_slot(self.config, self.margins, layer, self.threshold),
            threshold=self.threshold,
        )

    @functools.cached_property
    def layers(self) -> tuple[LayerResult, ...]:
        out = []
        for name in LAYERS:
            sl = LAYER_SLICES[name]
            enabled = name in self.config.enabled
            slots = [
                k
                for k in range(sl.start, sl.stop)
                if math.isfinite(self.margins[k]) or self.margins[k] < 0
            ]
            margins = tuple(
                margin_of(self.config, self.margins, self.aux, k, threshold=self.threshold)
                for k in slots
            )
            worst = None
            if slots:
                worst = margin_of(
                    self.config,
                    self.margins,
                    self.aux,
                    worst_slot(self.config, self.margins, name, self.threshold),
                    threshold=self.threshold,
                )
            out.append(
                LayerResult(
                    name=name,
                    enabled=enabled,
                    ok=all(m.ok for m in margins),
                    warn=any(m.warn for m in margins),
                    worst=worst,
                    margins=margins,
                )
            )
        return tuple(out)

    def layer(self, name: str) -> LayerResult:
        return self.layers[LAYERS.index(name)]

    @property
    def warnings(self) -> tuple[str, ...]:
        """Names of the layers with a slot inside its warn band."""
        warn = self.margins < self.config.warn_band
        return tuple(n for n in LAYERS if bool(np.any(warn[LAYER_SLICES[n]])))

    @property
    def bitmask(self) -> int:
        """Violated layers as bits (``LAYER_BITS``), like Symétrie's validation bitmask."""
        if self.status != kn.S_OK:
            return LAYER_BITS[INPUT]
        bits = 0
        for k in self.violated_slots:
            bits |= LAYER_BITS[LAYERS[SLOT_LAYER[k]]]
        return bits

    @property
    def leg_lengths(self) -> np.ndarray:
        return self.aux[kn.X_RHO : kn.X_RHO + 6]

    @property
    def det_inverse_jacobian(self) -> float:
        """det J⁻¹ in m³ (Merlet's C_d; Table 5.3 prints it in cm³)."""
        return float(self.aux[kn.X_DET])

    @property
    def inverse_condition(self) -> float:
        """1/κ₂(J_n⁻¹), dimensionless."""
        return float(self.aux[kn.X_INV_COND])

    @property
    def static_leg_forces(self) -> np.ndarray:
        return self.aux[kn.X_TAU_STATIC : kn.X_TAU_STATIC + 6]

    @property
    def dynamic_leg_forces(self) -> np.ndarray:
        return self.aux[kn.X_TAU_DYNAMIC : kn.X_TAU_DYNAMIC + 6]

    def describe(self) -> str:
        """'ok' or 'rejected: layer <name> (<check> <label> ...): margin <value>'."""
        if self.status != kn.S_OK:
            return f'rejected: layer input: {self.input_error}'
        v = self.first_violation
        if v is None:
            warn = self.warnings
            return 'ok' + (f' (warn: {", ".join(warn)})' if warn else '')
        return f'rejected: layer {v.layer} ({v.describe()})'

    def as_key_values(self) -> list[tuple[str, str]]:
        """Flat (key, value) strings for a diagnostic_msgs/DiagnosticStatus: per-layer verdict and
        worst margin, then the indices."""
        out = [('verdict', self.describe()), ('bitmask', str(self.bitmask))]
        if self.status != kn.S_OK:
            return out
        # Only the worst slot of each layer is described: building every slot's Margin (the
        # ``layers`` property) costs ~0.7 ms, too much for a 10 Hz status on a 1 kHz loop.
        config, m, thr = self.config, self.margins, self.threshold
        for name in LAYERS:
            if name not in config.enabled:
                out.append((name, 'disabled'))
                continue
            sl = LAYER_SLICES[name]
            finite = np.isfinite(m[sl]) | (m[sl] < 0)
            if not finite.any():
                out.append((name, 'ok; worst nothing checked'))
                continue
            worst = margin_of(config, m, self.aux, worst_slot(config, m, name, thr), threshold=thr)
            ok = bool(np.all(m[sl][finite] >= thr[sl][finite]))
            warn = bool(np.any(m[sl][finite] < config.warn_band[sl][finite]))
            state = 'ok' if ok else 'VIOLATED'
            if ok and warn:
                state = 'warn'
            out.append((name, f'{state}; worst {worst.describe()}'))
        out.append(('det_inverse_jacobian_m3', f'{self.det_inverse_jacobian:.6g}'))
        out.append(('inverse_condition', f'{self.inverse_condition:.6g}'))
        out.append(('sigma_min', f'{self.aux[kn.X_SIGMA_MIN]:.6g}'))
        out.append(('leg_lengths_m', ' '.join(f'{x:.6f}' for x in self.leg_lengths)))
        return out

    def __repr__(self) -> str:
        return f'GuardReport({self.describe()})'


def as_rotation(orientation) -> np.ndarray:
    """(3, 3) rotation from a quaternion (x, y, z, w) (checked unit) or a 3×3 matrix."""
    arr = np.asarray(orientation, dtype=float)
    if arr.shape == (4,):
        try:
            q = check_quaternion(arr)
        except ValueError as exc:
            raise GuardInputError(str(exc)) from None
        return quaternion_to_matrix(q)
    if arr.shape == (3, 3):
        return np.ascontiguousarray(arr)
    raise GuardInputError(
        f'orientation must be a quaternion (4,) or a rotation matrix (3, 3), got shape {arr.shape}'
    )


def _vector(x, n: int, field: str) -> np.ndarray:
    if x is None:
        return np.zeros(n)
    arr = np.asarray(x, dtype=float)
    if arr.shape != (n,):
        raise GuardInputError(f'{field} must have shape ({n},), got {arr.shape}')
    return np.ascontiguousarray(arr)


class Evaluator:
    """The guard's hot path: a config plus preallocated work arrays (Pinocchio-style split).

    ``check(p, R, twist, acceleration)`` evaluates every enabled layer and returns a
    ``GuardReport``; ``check_into`` writes into caller arrays and allocates nothing.
    Not thread-safe (one evaluator per thread).
    """

    def __init__(self, config: GuardConfig, *, warm_up: bool = True) -> None:
        self.config = config
        self._cf = config.cf
        self._bits = config.enabled_bits
        self._m = np.empty(kn.K)
        self._aux = np.empty(kn.N_AUX)
        self._band = np.empty(kn.K)
        self._work = np.zeros(kn.WORK_SIZE)
        self._iwork = np.zeros(6, dtype=np.int64)
        self._iout = np.zeros(3, dtype=np.int64)
        self._zero6 = np.zeros(6)
        if warm_up:
            self.warm_up()

    def warm_up(self) -> None:
        """Load (or compile, about 10 s on first use on a machine: numba caches to disk) every
        kernel, so the first real reference does not pay for it."""
        g = self.config.geometry
        p = np.ascontiguousarray(g.home_position, dtype=float)
        R = np.ascontiguousarray(g.home_rotation, dtype=float)
        twist = np.array([1e-3, 0.0, 0.0, 0.0, 0.0, 1e-3])
        self.runtime_check(p, R, twist, self._zero6)
        M, AUX, _ = self.check_batch(np.stack([p, p]), np.stack([R, R]))
        kn.interval_lower_bounds(
            self._cf,
            self._bits,
            0.0,
            0.0,
            np.array([0.0, 1.0]),
            M,
            AUX,
            np.empty((1, kn.K)),
            np.empty(6 + kn.K),
        )

    def check_into(self, p, R, twist, acceleration, want_rates, margins, aux) -> int:
        """Write margins (K,) and aux (N_AUX,); return the status. Arrays must be float64."""
        return kn.evaluate_pose(
            self._cf,
            p,
            R,
            twist,
            acceleration,
            self._bits,
            want_rates,
            margins,
            aux,
            self._work,
            self._iwork,
        )

    def check(self, position, orientation, twist=None, acceleration=None) -> GuardReport:
        """All layers at a pose. ``orientation``: quaternion (x, y, z, w) or (3, 3) matrix;
        ``twist``/``acceleration`` (6,) base frame (None: at rest, and the rate checks are skipped
        only if both are None)."""
        p = _vector(position, 3, 'position')
        R = as_rotation(orientation)
        want_rates = twist is not None or acceleration is not None
        W = _vector(twist, 6, 'twist')
        Wd = _vector(acceleration, 6, 'acceleration')
        status = kn.evaluate_pose(
            self._cf,
            p,
            R,
            W,
            Wd,
            self._bits,
            want_rates,
            self._m,
            self._aux,
            self._work,
            self._iwork,
        )
        return GuardReport(self.config, self._m.copy(), self._aux.copy(), status)

    def runtime_check(self, p, R, W, Wd) -> tuple[int, int, int]:
        """Margins, braking band and verdict of a reference: (status, first violated slot or −1,
        first slot inside its braking band or −1). Results stay in ``margins``/``aux``/``band``
        until the next call."""
        kn.runtime_check(
            self._cf,
            p,
            R,
            W,
            Wd,
            self._bits,
            self._m,
            self._aux,
            self._band,
            self._work,
            self._iwork,
            self._iout,
        )
        io = self._iout
        return int(io[0]), int(io[1]), int(io[2])

    @property
    def margins(self) -> np.ndarray:
        return self._m

    @property
    def aux(self) -> np.ndarray:
        return self._aux

    @property
    def band(self) -> np.ndarray:
        return self._band

    def check_batch(self, P, Rs, Ws=None, Wds=None, want_rates=True):
        """Margins (N, K), aux (N, N_AUX), status (N,) of N poses (P (N, 3) m, Rs (N, 3, 3))."""
        P = np.ascontiguousarray(P, dtype=float)
        Rs = np.ascontiguousarray(Rs, dtype=float)
        n = P.shape[0]
        if P.shape != (n, 3) or Rs.shape != (n, 3, 3):
            raise GuardInputError(f'expected P (N, 3) and Rs (N, 3, 3), got {P.shape}, {Rs.shape}')
        Ws = np.zeros((n, 6)) if Ws is None else np.ascontiguousarray(Ws, dtype=float)
        Wds = np.zeros((n, 6)) if Wds is None else np.ascontiguousarray(Wds, dtype=float)
        M = np.empty((n, kn.K))
        AUX = np.empty((n, kn.N_AUX))
        status = np.empty(n, dtype=np.int64)
        kn.evaluate_batch(
            self._cf,
            P,
            Rs,
            Ws,
            Wds,
            self._bits,
            want_rates,
            M,
            AUX,
            self._work,
            self._iwork,
            status,
        )
        return M, AUX, status


def evaluate(
    config: GuardConfig, position, orientation, twist=None, acceleration=None
) -> GuardReport:
    """Every enabled layer at one pose (convenience; the node keeps an ``Evaluator``)."""
    return Evaluator(config).check(position, orientation, twist, acceleration)

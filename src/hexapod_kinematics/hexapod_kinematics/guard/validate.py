"""Validate before move: verify a whole planned ``Path`` (or a target pose) before any motion.

``validate_path(config, path)`` answers accepted/rejected with the first violation (layer, check,
time along the path, pose, margin) and the minimum margin of every layer. What is guaranteed,
given that ``path.speed_bound`` is a true bound and ``path.sample`` returns the path itself:

* **Straight segments** (position on the line p_start → p_end, constant orientation, checked at
  the samples): leg stroke (Merlet eq. 7.11-7.13 with the digest's corrections), workspace and
  joint cones (convexity) and the assembly-mode sign (a cubic in λ) are decided **exactly** over
  the whole segment (``segment.py``).
* **Every segment**, and the slots a straight segment cannot decide (leg interference, the
  conditioning index, the static leg forces): **certified** by Lipschitz bounds. Each margin m
  changes at most at rate L = L_p v̄ + L_ω ω̄ (derived in ``layers.py``, L_p/L_ω evaluated with
  bounds of ρ, σ_min and the tilt over the interval), so on [t_k, t_k+1]
  min m ≥ (m(t_k) + m(t_k+1) − L Δt)/2. An interval whose bound is below the stop band is bisected
  (adaptive refinement) until it is certified, a sample violates, or Δt < ``min_dt`` (then the
  path is rejected as *uncertified*: conservative). A violation is located to ``time_tolerance``.
* **Checked at samples only**: leg acceleration and the leg forces of the machine's dynamic model
  (the closed chain of ``hexapod_kinematics.dynamics``, leg inertia included: the model the
  controller and the plant use; they depend on the path's acceleration and jerk, which the speed
  bound does not bound), and the leg velocity unless v̄ + ω̄|CB_i| ≤ leg_velocity_max (then
  certified by the speed bound alone). Samples are at most ``validation_dt`` apart (default
  10 ms; coarser only for paths longer than ``max_samples``/8 × ``validation_dt``) and denser
  where refined; around every sampled peak of the leg forces (the path's largest, within
  ``PEAK_BAND`` of it, and every leg's within ``PEAK_BAND`` of its limit) the samples are refined
  to ``peak_dt`` (default 0.5 ms), so the reported ``peak_leg_force`` is the force the plant
  applies along the reference to within ~1 % (a corner of the acceleration profile moves the
  force by at most its slope × peak_dt/2 between samples). A path needing more than
  ``max_samples`` samples is rejected as uncertified.
* The straight-segment results are exact for the declared segment; that the path follows it is
  checked at the samples (to ``path_tolerance``), not between them. The first violation time of
  an exact result is found by the sampled refinement, or, if that cannot resolve it (a grazing
  overshoot), by bisection on the projection of C on the line assuming monotone travel.
* The path's self-description is checked at every sample: finite values, unit rotations, speeds
  within the declared bound, straight segments on their line (a straight segment whose samples
  leave the line is verified as a general segment instead, and a note says so).

Reported, not checked: how close the path comes to a change of assembly mode
(``AssemblyModeMargin``): the smallest, over the samples, of a certified lower bound on the
distance to any other real solution of the direct kinematics (the Kantorovich radius of
``certification``), and on request the true distance by homotopy at a few samples.

Malformed input (NaN/Inf, non-unit quaternions, absurd or inconsistent times, a sample that raises)
is rejected with layer ``input`` and a reason; no exception escapes ``validate_path``,
``validate_pose`` or ``would_accept``.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np

from hexapod_kinematics.certification import separation_bound_batch
from hexapod_kinematics.guard import kernel as kn
from hexapod_kinematics.guard.config import (
    INPUT,
    LAYER_BITS,
    LAYER_SLICES,
    LAYERS,
    SLOT_CHECK,
    SLOT_LAYER,
    GuardConfig,
)
from hexapod_kinematics.guard.layers import (
    STATUS_MESSAGES,
    Evaluator,
    GuardInputError,
    _detail,
    as_rotation,
    format_quantity,
    margin_of,
    worst_slot,
)
from hexapod_kinematics.guard.segment import SegmentAnalysis, analyse_straight_segment
from hexapod_kinematics.path import GENERAL, STRAIGHT, PathSample, PathSegment
from hexapod_kinematics.rotations import exp_so3, log_so3, matrix_to_quaternion


@dataclasses.dataclass(frozen=True)
class Violation:
    """The first violation found along a path.

    layer, check, label, index : as in ``Margin`` (layer ``'input'`` for malformed commands).
    time : s from the path start (located to ``time_tolerance``); position (3,) m and quaternion
    (4,) (x, y, z, w): the pose there. margin : the slot's margin at that pose (physical ``unit``),
    threshold its stop band. certain : False when the path is rejected because a margin could not
    be certified (its Lipschitz lower bound stays below the band at Δt = ``min_dt``), True when a
    margin is actually violated. detail : what and why, in words.
    """

    layer: str
    check: str
    label: str
    index: int
    time: float
    position: np.ndarray | None
    quaternion: np.ndarray | None
    margin: float
    unit: str
    threshold: float
    certain: bool
    detail: str

    def describe(self) -> str:
        where = f'at t={self.time:.4f} s'
        if self.position is not None:
            p = ', '.join(f'{x:.5f}' for x in self.position)
            q = ', '.join(f'{x:.5f}' for x in self.quaternion)
            where += f' pose p=({p}) m q=({q})'
        if self.layer == INPUT:
            return f'rejected: layer input {where}: {self.detail}'
        by = format_quantity(self.threshold - self.margin, self.unit)
        what = f'{self.check} {self.label}' if self.label != self.check else self.check
        verb = 'by' if self.certain else 'could not be certified, short by up to'
        text = f'rejected: layer {self.layer} ({what}) {where} {verb} {by}'
        return text + (f' ({self.detail})' if self.detail else '')


@dataclasses.dataclass(frozen=True)
class LayerSummary:
    """One layer over a path: the smallest sampled margin (``min_margin``, its slot label and
    time), the certified lower bound over the verified part (``lower_bound`` of the slot
    ``lower_bound_label``, in ``lower_bound_unit``; None when only sampled), and what kind of
    guarantee holds (``guarantee``). The worst slot is the one with the smallest margin relative to
    its scale, so the two may be different slots of the layer."""

    name: str
    guarantee: str
    min_margin: float
    unit: str
    label: str
    time: float
    lower_bound: float | None
    lower_bound_unit: str = ''
    lower_bound_label: str = ''


@dataclasses.dataclass(frozen=True)
class AssemblyModeMargin:
    """How close a path comes to a change of assembly mode: a reported margin, not a check.

    certified : the smallest, over the validation samples, of a certified lower bound on the
    distance from the pose to any *other* real solution of the direct kinematics with the same
    leg lengths (``certification.separation_bound_batch``: the Kantorovich radius of the pose;
    chart ∞-norm max(‖Δp‖∞ m, ‖Δθ‖∞ rad)); it goes to 0 where two modes meet (a singularity of
    J⁻¹). Sound but conservative: near the left hand's home pose it is ~2e-4 for a true distance
    of ~1. time, position (3,) m, quaternion (4,) (x, y, z, w): where that minimum is.
    nearest : ((time s, distance), ...) the true distance to the nearest other real mode
    (``assembly_modes.nearest_other_mode``, a complete homotopy solve, ~0.1 s each) at the start,
    the end and the worst sample, when asked for (``mode_distance=True``); else empty.
    """

    certified: float
    time: float
    position: np.ndarray
    quaternion: np.ndarray
    nearest: tuple[tuple[float, float], ...] = ()

    def describe(self) -> str:
        text = (
            f'sampled; certified >= {self.certified:.3g} (m, rad; Kantorovich radius, '
            f'inf-norm of (dp, dtheta)) at t={self.time:.4f} s'
        )
        if self.nearest:
            text += '; nearest other real mode (homotopy): ' + ', '.join(
                f'{d:.4g} at t={t:.4f} s' for t, d in self.nearest
            )
        return text


@dataclasses.dataclass(frozen=True)
class ValidationResult:
    """Verdict of ``validate_path`` / ``validate_pose`` / ``would_accept``.

    assembly_mode : how close the path comes to another assembly mode (``AssemblyModeMargin``);
    None for malformed input."""

    accepted: bool
    violation: Violation | None
    layers: tuple[LayerSummary, ...]
    duration: float
    n_samples: int
    notes: tuple[str, ...] = ()
    assembly_mode: AssemblyModeMargin | None = None
    peak_leg_force: float = math.nan
    """N: the largest |leg force| of the machine's dynamic model over the samples (refined around
    the peaks; NaN when the rates are not checked)."""
    peak_leg_force_time: float = math.nan
    """s from the path start of ``peak_leg_force``."""

    @property
    def layer(self) -> str | None:
        """The violated layer's name, None if accepted."""
        return None if self.violation is None else self.violation.layer

    @property
    def bitmask(self) -> int:
        """Bit of the violated layer (``LAYER_BITS``), 0 if accepted."""
        return 0 if self.violation is None else LAYER_BITS[self.violation.layer]

    @property
    def min_margins(self) -> dict[str, float]:
        return {s.name: s.min_margin for s in self.layers}

    def describe(self) -> str:
        """'accepted: ...' or 'rejected: layer <name> (...) at t=... pose ... by ...'."""
        if self.violation is not None:
            return self.violation.describe()
        parts = [
            f'{s.name} {format_quantity(s.min_margin, s.unit)} ({s.label})'
            for s in self.layers
            if math.isfinite(s.min_margin)
        ]
        text = f'accepted ({self.n_samples} samples); min margins: ' + ', '.join(parts)
        if self.assembly_mode is not None:
            text += f'; assembly-mode separation >= {self.assembly_mode.certified:.3g} (certified)'
        if math.isfinite(self.peak_leg_force):
            t = self.peak_leg_force_time
            text += f'; peak leg force {self.peak_leg_force:.3f} N at t={t:.4f} s'
        return text

    def as_key_values(self) -> list[tuple[str, str]]:
        """(key, value) strings for a diagnostic_msgs/DiagnosticStatus."""
        out = [
            ('verdict', 'accepted' if self.accepted else 'rejected'),
            ('reason', self.describe()),
            ('bitmask', str(self.bitmask)),
            ('duration_s', f'{self.duration:.6g}'),
            ('samples', str(self.n_samples)),
            ('peak_leg_force_n', f'{self.peak_leg_force:.6g}'),
        ]
        for s in self.layers:
            lb = (
                ''
                if s.lower_bound is None
                else f'; certified >= {format_quantity(s.lower_bound, s.lower_bound_unit)} '
                f'({s.lower_bound_label})'
            )
            out.append(
                (
                    s.name,
                    f'{s.guarantee}; min {format_quantity(s.min_margin, s.unit)} '
                    f'({s.label}, t={s.time:.4f} s){lb}',
                )
            )
        if self.assembly_mode is not None:
            out.append(('assembly_mode_separation', self.assembly_mode.describe()))
        out.extend((f'note_{i}', n) for i, n in enumerate(self.notes))
        return out


class _RejectError(Exception):
    """Internal: a malformed path or sample, carrying the input violation."""

    def __init__(self, reason: str, time: float = 0.0) -> None:
        super().__init__(reason)
        self.reason = reason
        self.time = time


def _input_result(reason: str, time: float = 0.0, duration: float = 0.0) -> ValidationResult:
    v = Violation(
        layer=INPUT,
        check='input',
        label='input',
        index=-1,
        time=float(time) if math.isfinite(time) else 0.0,
        position=None,
        quaternion=None,
        margin=-math.inf,
        unit='',
        threshold=0.0,
        certain=True,
        detail=reason,
    )
    return ValidationResult(False, v, (), duration if math.isfinite(duration) else 0.0, 0)


@dataclasses.dataclass
class _Segment:
    t0: float
    t1: float
    kind: str
    p0: np.ndarray | None
    p1: np.ndarray | None
    R: np.ndarray | None
    exact: SegmentAnalysis | None = None


def _finite_float(x, field: str) -> float:
    try:
        v = float(x)
    except (TypeError, ValueError):
        raise _RejectError(f'{field} is not a number: {x!r}') from None
    if not math.isfinite(v):
        raise _RejectError(f'{field} is not finite: {v}')
    return v


def _read_segments(path, duration: float, config: GuardConfig) -> list[_Segment]:
    raw = list(path.segments)
    if not raw:
        raise _RejectError('path has no segments')
    tol = 1e-9 * max(1.0, duration)
    out = []
    t_prev = 0.0
    for k, seg in enumerate(raw):
        t0 = _finite_float(seg.t_start, f'segments[{k}].t_start')
        t1 = _finite_float(seg.t_end, f'segments[{k}].t_end')
        if t1 < t0:
            raise _RejectError(f'segments[{k}] ends before it starts ({t0} > {t1} s)', t0)
        if abs(t0 - t_prev) > tol:
            raise _RejectError(
                f'segments[{k}] starts at {t0} s but the previous one ends at {t_prev} s '
                '(segments must cover [0, duration] contiguously)',
                t0,
            )
        kind = seg.kind
        if kind not in (STRAIGHT, GENERAL):
            raise _RejectError(
                f'segments[{k}].kind must be {STRAIGHT!r} or {GENERAL!r}, got {kind!r}'
            )
        p0 = p1 = R = None
        if kind == STRAIGHT:
            try:
                p0 = np.asarray(seg.p_start, dtype=float).reshape(3)
                p1 = np.asarray(seg.p_end, dtype=float).reshape(3)
                R = as_rotation(seg.rotation)
            except (TypeError, ValueError) as exc:
                raise _RejectError(f'segments[{k}] (straight): {exc}', t0) from None
            if not (
                np.all(np.isfinite(p0)) and np.all(np.isfinite(p1)) and np.all(np.isfinite(R))
            ):
                raise _RejectError(f'segments[{k}] (straight) has NaN or Inf', t0)
            if np.abs(R.T @ R - np.eye(3)).max() > kn.ROTATION_TOLERANCE or np.linalg.det(R) <= 0:
                raise _RejectError(f'segments[{k}].rotation is not a rotation', t0)
        out.append(_Segment(t0, t1, kind, p0, p1, R))
        t_prev = t1
    if abs(t_prev - duration) > tol:
        raise _RejectError(f'segments end at {t_prev} s but the path lasts {duration} s')
    return out


class _Sampler:
    """Samples of the path with their arrays, growing as the refinement adds times."""

    def __init__(
        self,
        path,
        config: GuardConfig,
        evaluator: Evaluator,
        check_rates: bool,
        v_bar: float,
        w_bar: float,
    ) -> None:
        self.path = path
        self.config = config
        self.ev = evaluator
        self.check_rates = check_rates
        self.v_lim = v_bar * (1.0 + 1e-6) + 1e-12
        self.w_lim = w_bar * (1.0 + 1e-6) + 1e-12

    def sample(self, times: np.ndarray):
        n = times.size
        P = np.empty((n, 3))
        Rs = np.empty((n, 3, 3))
        Ws = np.zeros((n, 6))
        Wds = np.zeros((n, 6))
        for j, t in enumerate(times):
            try:
                s = self.path.sample(float(t))
                P[j] = np.asarray(s.position, dtype=float).reshape(3)
                Rs[j] = as_rotation(s.rotation)
                if self.check_rates:
                    Ws[j] = np.asarray(s.twist, dtype=float).reshape(6)
                    Wds[j] = np.asarray(s.acceleration, dtype=float).reshape(6)
                else:
                    Ws[j] = np.asarray(s.twist, dtype=float).reshape(6)
            except _RejectError:
                raise
            except Exception as exc:  # a sample that raises is malformed input, not a crash
                raise _RejectError(
                    f'path.sample({t:.6g}) failed: {type(exc).__name__}: {exc}', float(t)
                ) from None
        M, AUX, status = self.ev.check_batch(P, Rs, Ws, Wds, want_rates=self.check_rates)
        finite = np.isfinite(Ws).all(axis=1) & np.isfinite(Wds).all(axis=1)
        status = np.where((status == kn.S_OK) & ~finite, kn.S_NON_FINITE, status)
        bad = np.nonzero(status != kn.S_OK)[0]
        if bad.size:
            j = int(bad[0])
            raise _RejectError(
                f'sample at t={times[j]:.6g} s: {STATUS_MESSAGES[int(status[j])]}', float(times[j])
            )
        speed = np.linalg.norm(Ws[:, :3], axis=1)
        rate = np.linalg.norm(Ws[:, 3:], axis=1)
        over = np.nonzero((speed > self.v_lim) | (rate > self.w_lim))[0]
        if over.size:
            j = int(over[0])
            raise _RejectError(
                f'path.speed_bound is not a bound: at t={times[j]:.6g} s |V| = {speed[j]:.6g} '
                f'm/s, |Ω| = {rate[j]:.6g} rad/s exceed ({self.v_lim:.6g}, {self.w_lim:.6g})',
                float(times[j]),
            )
        return P, Rs, M, AUX


def _straight_consistent(seg: _Segment, P: np.ndarray, Rs: np.ndarray, tol: float) -> bool:
    u = seg.p1 - seg.p0
    uu = float(u @ u)
    for p, R in zip(P, Rs, strict=True):
        w = p - seg.p0
        lam = float(w @ u) / uu if uu > 0.0 else 0.0
        if lam < -1e-9 or lam > 1.0 + 1e-9:
            return False
        if np.linalg.norm(w - lam * u) > tol:
            return False
        if np.abs(R - seg.R).max() > tol:
            return False
    return True


def _guarantees(
    config: GuardConfig, segments: list[_Segment], check_rates: bool, v_bar: float, w_bar: float
) -> dict[str, str]:
    n_exact = sum(1 for s in segments if s.exact is not None)
    n_all = len(segments)

    def geo(exactable: bool) -> str:
        if not exactable or n_exact == 0:
            return 'certified (Lipschitz bound between samples)'
        if n_exact == n_all:
            return 'exact (straight segments)'
        return 'exact on straight segments, certified (Lipschitz) elsewhere'

    rb = np.linalg.norm(config.geometry.platform_points, axis=1)
    vel_ok = bool(np.all(v_bar + w_bar * rb <= config.leg_velocity_max))
    out = {
        'workspace': geo(True),
        'leg_stroke': geo(True),
        'joint_angle': geo(config.joint_cones_convex),
        'leg_interference': geo(False),
        'singularity': geo(False)
        + ('; det J⁻¹ sign exact on straight segments' if n_exact else ''),
        'actuator_limits': (
            'not checked (no time law)'
            if not check_rates
            else 'sampled only' + ('; velocity certified by the speed bound' if vel_ok else '')
        ),
    }
    for name in LAYERS:
        if name not in config.enabled:
            out[name] = 'disabled'
    return out


def _time_of_lambda(path, seg: _Segment, lam: float) -> float:
    """First time in the segment where the projection of C on its line reaches λ (bisection,
    assuming the segment is traversed monotonically from p_start to p_end)."""
    u = seg.p1 - seg.p0
    uu = float(u @ u)
    if uu == 0.0 or lam <= 0.0:
        return seg.t0
    lo, hi = seg.t0, seg.t1
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        p = np.asarray(path.sample(mid).position, dtype=float)
        if float((p - seg.p0) @ u) / uu >= lam:
            hi = mid
        else:
            lo = mid
    return hi


def assembly_mode_margin(
    config: GuardConfig, T: np.ndarray, P: np.ndarray, Rs: np.ndarray, mode_distance: bool
) -> AssemblyModeMargin:
    """The ``AssemblyModeMargin`` of the samples (times T (N,), poses P (N, 3), Rs (N, 3, 3)).

    Why this proxy: a complete solve per sample (~0.1 s) is too slow for validation, and the
    Kantorovich radius is cheap (vectorised, ~7 µs a sample) and sound: no other real mode lies
    within it (``certification``). ``mode_distance``: also the true distance by homotopy at the
    start, the end and the worst sample."""
    bound = separation_bound_batch(config.geometry, P, Rs)
    j = int(np.argmin(bound))
    nearest: tuple[tuple[float, float], ...] = ()
    if mode_distance:
        from hexapod_kinematics.assembly_modes import nearest_other_mode

        nearest = tuple(
            (float(T[k]), nearest_other_mode(config.geometry, P[k], Rs[k])[0])
            for k in sorted({0, j, T.size - 1})
        )
    return AssemblyModeMargin(
        float(bound[j]), float(T[j]), P[j].copy(), matrix_to_quaternion(Rs[j]), nearest
    )


def validate_path(
    config: GuardConfig,
    path,
    *,
    start_pose=None,
    check_rates: bool = True,
    evaluator: Evaluator | None = None,
    mode_distance: bool = False,
) -> ValidationResult:
    """Verify the whole ``path`` (a ``hexapod_kinematics.path.Path``) against every enabled layer.

    ``start_pose``: (position (3,) m, quaternion or rotation), the current pose; the path must
    start there (within ``jump_position_tolerance``/``jump_angle_tolerance``).
    ``check_rates=False``: skip the velocity/acceleration/force-along-the-reference checks (a
    geometric path without a time law). The guarantees are listed in the module docstring.
    The result also reports how close the path comes to another assembly mode
    (``ValidationResult.assembly_mode``; ``mode_distance=True`` adds the true distance at the
    start, the end and the worst sample, ~0.1 s each). Never raises on bad input.
    """
    ev = evaluator if evaluator is not None else Evaluator(config)
    duration = 0.0
    try:
        duration = _finite_float(path.duration, 'path.duration')
        return _validate(config, path, duration, start_pose, check_rates, ev, mode_distance)
    except _RejectError as rej:
        return _input_result(rej.reason, rej.time, duration)
    except Exception as exc:  # nothing escapes: a malformed path is an input rejection
        return _input_result(f'path is malformed: {type(exc).__name__}: {exc}', 0.0, duration)


def _validate(
    config, path, duration, start_pose, check_rates, ev, mode_distance=False
) -> ValidationResult:
    if duration < 0.0:
        raise _RejectError(f'path.duration is negative: {duration} s')
    if duration > config.max_duration:
        raise _RejectError(
            f'path.duration {duration} s exceeds max_duration {config.max_duration} s'
        )
    segments = _read_segments(path, duration, config)
    try:
        v_bar, w_bar = (float(x) for x in path.speed_bound)
    except (TypeError, ValueError) as exc:
        raise _RejectError(f'path.speed_bound must be two numbers: {exc}') from None
    if not (math.isfinite(v_bar) and math.isfinite(w_bar)) or v_bar < 0.0 or w_bar < 0.0:
        raise _RejectError(f'path.speed_bound must be finite and >= 0, got ({v_bar}, {w_bar})')
    notes: list[str] = []

    # Initial grid: every segment boundary, at most validation_dt apart (coarser if huge).
    dt0 = config.validation_dt
    budget = max(16, config.max_samples // 8)
    total = sum(max(1, math.ceil((s.t1 - s.t0) / dt0)) for s in segments)
    if total > budget:
        dt0 *= total / budget
    times = [0.0]
    for s in segments:
        n = max(1, math.ceil((s.t1 - s.t0) / dt0))
        if s.t1 > s.t0:
            times.extend(np.linspace(s.t0, s.t1, n + 1)[1:].tolist())
    T = np.unique(np.array(times))
    sampler = _Sampler(path, config, ev, check_rates, v_bar, w_bar)
    P, Rs, M, AUX = sampler.sample(T)

    if start_pose is not None:
        p_s = np.asarray(start_pose[0], dtype=float).reshape(3)
        R_s = as_rotation(start_pose[1])
        dp = float(np.linalg.norm(P[0] - p_s))
        dang = float(np.linalg.norm(log_so3(R_s.T @ Rs[0])))
        if dp > config.jump_position_tolerance or dang > config.jump_angle_tolerance:
            raise _RejectError(
                f'the path starts {dp * 1e3:.3f} mm / {math.degrees(dang):.3f} deg away from the '
                'current pose'
            )

    # Straight segments: exact analysis where the samples confirm the declared line.
    starts = np.array([s.t0 for s in segments])
    for s in segments:
        if s.kind != STRAIGHT:
            continue
        inside = (s.t0 <= T) & (s.t1 >= T)
        if _straight_consistent(s, P[inside], Rs[inside], config.path_tolerance):
            s.exact = analyse_straight_segment(config, ev, s.p0, s.p1, s.R)
        else:
            notes.append(
                f'segment [{s.t0:.4g}, {s.t1:.4g}] s is declared straight but its samples leave '
                'the line or the rotation: verified as a general segment'
            )

    thr = config.stop_band
    certifiable = np.ones(kn.K, dtype=bool)
    certifiable[kn.I_VELOCITY :] = False
    rb = np.linalg.norm(config.geometry.platform_points, axis=1)
    vel_bound = config.leg_velocity_max - (v_bar + w_bar * rb)  # certified if >= threshold
    scratch = np.empty(6 + kn.K)

    def lower_bounds(T, M, AUX):
        LB = np.empty((T.size - 1, kn.K))
        if T.size > 1:
            kn.interval_lower_bounds(
                config.cf, config.enabled_bits, v_bar, w_bar, T, M, AUX, LB, scratch
            )
            mids = 0.5 * (T[:-1] + T[1:])
            seg_of = np.searchsorted(starts, mids, side='right') - 1
            for k, s in enumerate(segments):
                if s.exact is None:
                    continue
                rows = seg_of == k
                if not np.any(rows):
                    continue
                exact = s.exact.exact_min
                use = np.isfinite(exact) & (exact >= thr)
                LB[np.ix_(rows, use)] = np.maximum(LB[np.ix_(rows, use)], exact[use])
            if check_rates:
                vs = slice(kn.I_VELOCITY, kn.I_VELOCITY + 6)
                LB[:, vs] = np.maximum(LB[:, vs], vel_bound)
        return LB

    # Refine around the leg-force peaks (sampled only): the largest, and those near a limit.
    if check_rates and 'actuator_limits' in config.enabled and T.size > 2:
        while True:
            refine = _force_peaks(config, T, AUX)
            if refine.size == 0:
                break
            if T.size + refine.size > config.max_samples:
                notes.append(f'sample budget ({config.max_samples}) exhausted at the force peaks')
                break
            t_new = 0.5 * (T[refine] + T[refine + 1])
            P_n, R_n, M_n, A_n = sampler.sample(t_new)
            order = np.argsort(np.concatenate([T, t_new]), kind='stable')
            T = np.concatenate([T, t_new])[order]
            P = np.concatenate([P, P_n])[order]
            Rs = np.concatenate([Rs, R_n])[order]
            M = np.concatenate([M, M_n])[order]
            AUX = np.concatenate([AUX, A_n])[order]
    first_stuck = None
    while True:
        LB = lower_bounds(T, M, AUX)
        N = T.size
        bad = np.nonzero((thr > M).any(axis=1))[0]
        first_bad = int(bad[0]) if bad.size else N
        if N < 2:
            break
        dt = np.diff(T)
        unc = ((thr > LB) & certifiable).any(axis=1)
        j_idx = np.arange(N - 1)
        before = j_idx < first_bad - 1
        stuck = unc & before & (dt <= config.min_dt)
        first_stuck = int(np.nonzero(stuck)[0][0]) if stuck.any() else None
        refine = unc & before & (dt > config.min_dt)
        if first_stuck is not None:
            refine &= j_idx < first_stuck
        if (
            0 < first_bad < N
            and dt[first_bad - 1] > config.time_tolerance
            and (first_stuck is None or first_stuck > first_bad - 1)
        ):
            refine[first_bad - 1] = True
        if not refine.any():
            break
        if N + int(refine.sum()) > config.max_samples:
            first_stuck = int(np.nonzero(refine)[0][0])
            notes.append(f'sample budget ({config.max_samples}) exhausted')
            break
        t_new = 0.5 * (T[:-1][refine] + T[1:][refine])
        P_n, R_n, M_n, A_n = sampler.sample(t_new)
        order = np.argsort(np.concatenate([T, t_new]), kind='stable')
        T = np.concatenate([T, t_new])[order]
        P = np.concatenate([P, P_n])[order]
        Rs = np.concatenate([Rs, R_n])[order]
        M = np.concatenate([M, M_n])[order]
        AUX = np.concatenate([AUX, A_n])[order]

    peak, peak_time = math.nan, math.nan
    if check_rates and 'actuator_limits' in config.enabled:
        forces = np.abs(AUX[:, kn.X_TAU_DYNAMIC : kn.X_TAU_DYNAMIC + 6]).max(axis=1)
        j = int(np.argmax(forces))
        peak, peak_time = float(forces[j]), float(T[j])

    N = T.size
    bad = np.nonzero((thr > M).any(axis=1))[0]
    first_bad = int(bad[0]) if bad.size else N
    violation = None
    if first_stuck is not None and (first_bad == N or T[first_stuck] < T[first_bad]):
        j = first_stuck
        LB = lower_bounds(T, M, AUX)
        slots = np.nonzero((LB[j] < thr) & certifiable)[0]
        layer = LAYERS[SLOT_LAYER[slots[0]]] if slots.size else LAYERS[0]
        sl = LAYER_SLICES[layer]
        cand = [k for k in slots if sl.start <= k < sl.stop]
        slot = min(cand, key=lambda k: (LB[j, k] - thr[k]) / config.slot_scale[k])
        violation = Violation(
            layer=layer,
            check=SLOT_CHECK[slot],
            label=margin_of(config, M[j], AUX[j], slot).label,
            index=margin_of(config, M[j], AUX[j], slot).index,
            time=float(T[j]),
            position=P[j].copy(),
            quaternion=matrix_to_quaternion(Rs[j]),
            margin=float(LB[j, slot]),
            unit=margin_of(config, M[j], AUX[j], slot).unit,
            threshold=float(thr[slot]),
            certain=False,
            detail=(
                f'Lipschitz lower bound {LB[j, slot]:.3g} on [{T[j]:.6g}, {T[j + 1]:.6g}] s; '
                f'samples {M[j, slot]:.6g}, {M[j + 1, slot]:.6g}'
            ),
        )
    elif first_bad < N:
        j = first_bad
        layer = LAYERS[SLOT_LAYER[np.nonzero(M[j] < thr)[0][0]]]
        slot = worst_slot(config, M[j], layer)
        mg = margin_of(config, M[j], AUX[j], slot)
        violation = Violation(
            layer=layer,
            check=mg.check,
            label=mg.label,
            index=mg.index,
            time=float(T[j]),
            position=P[j].copy(),
            quaternion=matrix_to_quaternion(Rs[j]),
            margin=mg.value,
            unit=mg.unit,
            threshold=mg.threshold,
            certain=True,
            detail=mg.detail,
        )
    # Exact straight-segment violations the sampling did not pin down (e.g. a grazing overshoot).
    for s in segments:
        if s.exact is None or s.exact.first_lambda is None:
            continue
        t_ex = _time_of_lambda(path, s, s.exact.first_lambda)
        if violation is not None and (
            violation.certain or t_ex > violation.time + config.time_tolerance
        ):
            continue
        slot = min(s.exact.violations, key=lambda k: s.exact.violations[k][0][0])
        smp = path.sample(t_ex)
        p_ex = np.asarray(smp.position, dtype=float)
        layer = LAYERS[SLOT_LAYER[slot]]
        mg = margin_of(config, M[0], AUX[0], slot)
        violation = Violation(
            layer=layer,
            check=mg.check,
            label=mg.label,
            index=mg.index,
            time=float(t_ex),
            position=p_ex,
            quaternion=matrix_to_quaternion(s.R),
            margin=float(s.exact.exact_min[slot]),
            unit=mg.unit,
            threshold=float(thr[slot]),
            certain=True,
            detail=f'exact straight-segment analysis: violated for λ in '
            f'{[tuple(round(x, 6) for x in iv) for iv in s.exact.violations[slot]]}',
        )
        break

    # Per-layer summaries over what was evaluated.
    LB = lower_bounds(T, M, AUX)
    guarantees = _guarantees(config, segments, check_rates, v_bar, w_bar)
    summaries = []
    for name in LAYERS:
        sl = LAYER_SLICES[name]
        col = M[:, sl]
        if name not in config.enabled or not np.any(np.isfinite(col) | (col < 0)):
            summaries.append(LayerSummary(name, guarantees[name], math.inf, '', '', 0.0, None))
            continue
        norm = (col - thr[sl]) / config.slot_scale[sl]
        j, k = np.unravel_index(int(np.argmin(norm)), norm.shape)
        slot = sl.start + int(k)
        mg = margin_of(config, M[j], AUX[j], slot)
        lower, lower_unit, lower_label = None, '', ''
        if LB.shape[0] and np.any(certifiable[sl]):
            lbn = (LB[:, sl] - thr[sl]) / config.slot_scale[sl]
            lbn = np.where(certifiable[sl][None, :], lbn, np.inf)
            jj, kk = np.unravel_index(int(np.argmin(lbn)), lbn.shape)
            if np.isfinite(lbn[jj, kk]):
                lslot = sl.start + int(kk)
                lower = float(LB[jj, lslot])
                lm = margin_of(config, M[jj], AUX[jj], lslot)
                lower_unit, lower_label = lm.unit, f'{lm.check} {lm.label}'
        summaries.append(
            LayerSummary(
                name,
                guarantees[name],
                mg.value,
                mg.unit,
                f'{mg.check} {mg.label}'.strip(),
                float(T[j]),
                lower,
                lower_unit,
                lower_label,
            )
        )
    try:  # a reported margin: it never decides, and its failure never rejects the path
        margin = assembly_mode_margin(config, T, P, Rs, mode_distance)
    except Exception as exc:  # pragma: no cover - defensive
        margin = None
        notes.append(f'assembly-mode margin not computed: {type(exc).__name__}: {exc}')
    return ValidationResult(
        accepted=violation is None,
        violation=violation,
        layers=tuple(summaries),
        duration=duration,
        n_samples=int(N),
        notes=tuple(notes),
        assembly_mode=margin,
        peak_leg_force=peak,
        peak_leg_force_time=peak_time,
    )


PEAK_BAND = 0.1
"""Fraction: the force peaks ``validate_path`` refines are within this of the path's largest,
or of the leg's limit."""


def _force_peaks(config: GuardConfig, T: np.ndarray, AUX: np.ndarray) -> np.ndarray:
    """Indices j of the intervals [T[j], T[j+1]] to bisect next: both sides of every sampled local
    maximum of |τ_i| that is within ``PEAK_BAND`` of the path's largest leg force or of the leg's
    limit, while the interval is longer than ``config.peak_dt``."""
    tau = np.abs(AUX[:, kn.X_TAU_DYNAMIC : kn.X_TAU_DYNAMIC + 6])
    if not np.all(np.isfinite(tau)):
        return np.zeros(0, dtype=np.int64)
    top = float(tau.max())
    limit = config.leg_force_max
    left = np.concatenate([np.full((1, 6), -np.inf), tau[:-1]])
    right = np.concatenate([tau[1:], np.full((1, 6), -np.inf)])
    local = (tau > left) & (tau >= right)  # a plateau counts once, at its start
    relevant = (tau >= (1.0 - PEAK_BAND) * top) | (tau >= (1.0 - PEAK_BAND) * limit)
    rows = np.unique(np.nonzero(local & relevant)[0])
    dt = np.diff(T)
    wide = dt > config.peak_dt
    out = set()
    for j in rows:
        if j > 0 and wide[j - 1]:
            out.add(int(j - 1))
        if j < dt.size and wide[j]:
            out.add(int(j))
    return np.array(sorted(out), dtype=np.int64)


class GeodesicPath:
    """The straight-line / geodesic move from a start to a target pose, as a ``Path``:
    p(s) = p₀ + s (p₁ − p₀), R(s) = exp(s φ^) R₀ with φ = log(R₁ R₀ᵀ) (base frame), s = t/T.

    This is the geometric path of a point-to-point move from rest by the trajectory generator
    (phase-synchronised profiles on (p, φ), hexapod_control.trajectory_paths); its time law is the
    generator's business, so ``would_accept`` verifies it with ``check_rates=False``.
    """

    def __init__(self, p0, R0, p1, R1, duration: float = 1.0) -> None:
        self._p0 = np.asarray(p0, dtype=float).reshape(3)
        self._R0 = np.asarray(R0, dtype=float).reshape(3, 3)
        self._dp = np.asarray(p1, dtype=float).reshape(3) - self._p0
        self._phi = log_so3(np.asarray(R1, dtype=float) @ self._R0.T)
        self._T = float(duration)
        straight = float(np.linalg.norm(self._phi)) == 0.0
        self._segments = (
            PathSegment(
                0.0,
                self._T,
                STRAIGHT if straight else GENERAL,
                self._p0,
                self._p0 + self._dp,
                self._R0 if straight else None,
            ),
        )

    @property
    def duration(self) -> float:
        return self._T

    @property
    def segments(self) -> Sequence[PathSegment]:
        return self._segments

    @property
    def speed_bound(self) -> tuple[float, float]:
        return (
            float(np.linalg.norm(self._dp)) / self._T,
            float(np.linalg.norm(self._phi)) / self._T,
        )

    def sample(self, t: float) -> PathSample:
        s = min(max(float(t) / self._T, 0.0), 1.0) if self._T > 0.0 else 1.0
        twist = np.concatenate([self._dp, self._phi]) / self._T if self._T > 0 else np.zeros(6)
        return PathSample(
            self._p0 + s * self._dp, exp_so3(s * self._phi) @ self._R0, twist, np.zeros(6)
        )


def validate_pose(
    config: GuardConfig, position, orientation, *, evaluator: Evaluator | None = None
) -> ValidationResult:
    """Is the platform allowed to rest at this pose? All enabled layers at zero velocity
    (the actuator layer's rate checks do not apply). Never raises on bad input."""
    ev = evaluator if evaluator is not None else Evaluator(config)
    try:
        p = np.asarray(position, dtype=float)
        if p.shape != (3,):
            raise GuardInputError(f'position must have shape (3,), got {p.shape}')
        R = as_rotation(orientation)
        report = ev.check(p, R)
    except (GuardInputError, TypeError, ValueError) as exc:
        return _input_result(str(exc))
    if report.status != kn.S_OK:
        return _input_result(report.input_error)
    q = matrix_to_quaternion(R) if np.all(np.isfinite(R)) else None
    violation = None
    if not report.ok:
        mg = report.first_violation
        violation = Violation(
            mg.layer,
            mg.check,
            mg.label,
            mg.index,
            0.0,
            p.copy(),
            q,
            mg.value,
            mg.unit,
            mg.threshold,
            True,
            mg.detail,
        )
    summaries = []
    for layer in report.layers:
        w = layer.worst
        if w is None:
            summaries.append(
                LayerSummary(
                    layer.name,
                    'disabled' if not layer.enabled else 'exact (one pose)',
                    math.inf,
                    '',
                    '',
                    0.0,
                    None,
                )
            )
        else:
            summaries.append(
                LayerSummary(
                    layer.name,
                    'exact (one pose)',
                    w.value,
                    w.unit,
                    f'{w.check} {w.label}',
                    0.0,
                    w.value,
                    w.unit,
                    f'{w.check} {w.label}',
                )
            )
    margin = assembly_mode_margin(config, np.zeros(1), p[None], R[None], False)
    return ValidationResult(
        violation is None, violation, tuple(summaries), 0.0, 1, assembly_mode=margin
    )


def would_accept(
    config: GuardConfig,
    request,
    *,
    current_pose=None,
    frame_id: str | None = None,
    evaluator: Evaluator | None = None,
    mode_distance: bool = False,
) -> ValidationResult:
    """Would this move be accepted? Answered without side effects (PI's ``VMO?``, peers.md §2.1).

    ``request``: a ``Path`` (verified with ``validate_path``), or a target pose as
    (position (3,) m, quaternion (x, y, z, w) or (3, 3) rotation) or a ``PathSample``. With
    ``current_pose`` (same form), a target is verified along the geodesic move from the current
    pose (``GeodesicPath``, geometric layers only: the time law is not known here); without it,
    only the target pose is checked (``validate_pose``). ``frame_id``: the request's frame, if
    known; anything but ``config.base_frame_id`` is rejected (poses are in the base frame).
    Never raises on bad input.
    """
    try:
        if frame_id is not None and frame_id != config.base_frame_id:
            raise GuardInputError(
                f'frame_id {frame_id!r} is not the base frame {config.base_frame_id!r}'
            )
        if hasattr(request, 'sample') and hasattr(request, 'segments'):
            return validate_path(
                config,
                request,
                start_pose=current_pose,
                evaluator=evaluator,
                mode_distance=mode_distance,
            )
        if isinstance(request, PathSample):
            target = (request.position, request.rotation)
        else:
            target = tuple(request)
            if len(target) != 2:
                raise GuardInputError('a target is (position, orientation)')
        if current_pose is None:
            return validate_pose(config, target[0], target[1], evaluator=evaluator)
        p0 = np.asarray(current_pose[0], dtype=float)
        R0 = as_rotation(current_pose[1])
        p1 = np.asarray(target[0], dtype=float)
        R1 = as_rotation(target[1])
        if p0.shape != (3,) or p1.shape != (3,):
            raise GuardInputError('positions must have shape (3,)')
        for name, arr in (
            ('current pose', p0),
            ('target', p1),
            ('current rotation', R0),
            ('target rotation', R1),
        ):
            if not np.all(np.isfinite(arr)):
                raise GuardInputError(f'{name} contains NaN or Inf')
        ev = evaluator if evaluator is not None else Evaluator(config)
        start = validate_pose(config, p0, R0, evaluator=ev)
        if not start.accepted and start.layer == INPUT:
            return start
        return validate_path(
            config,
            GeodesicPath(p0, R0, p1, R1),
            check_rates=False,
            evaluator=ev,
            mode_distance=mode_distance,
        )
    except Exception as exc:  # nothing escapes the validate API
        return _input_result(f'{type(exc).__name__}: {exc}')


__all__ = [
    'AssemblyModeMargin',
    'GeodesicPath',
    'LayerSummary',
    'ValidationResult',
    'Violation',
    '_detail',
    'validate_path',
    'validate_pose',
    'would_accept',
]


def query_handler(preset):
    """``handler((position, rotation, current_pose, frame_id)) -> dict``: ``would_accept`` for a
    process of its own (the guard node's ``guard/validate`` answers, ``ros.offload``: a query
    costs 4-13 ms, its first one seconds of compilation, which must not stall the loop). The
    dict holds what the node's status needs: accepted, reason, layer, bitmask, key_values."""
    config = GuardConfig.from_preset(preset)
    g = preset.geometry
    home = (g.home_position, g.home_rotation)  # the first query loads compiled kernels: now
    would_accept(config, home, current_pose=home, frame_id='hexapod_base')

    def handle(request) -> dict:
        p, R, current_pose, frame_id = request
        result = would_accept(config, (p, R), current_pose=current_pose, frame_id=frame_id)
        return {
            'accepted': bool(result.accepted),
            'reason': result.describe(),
            'layer': result.layer or '',
            'bitmask': int(result.bitmask),
            'key_values': list(result.as_key_values()),
        }

    return handle

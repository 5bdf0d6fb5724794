"""The runtime guard: pass safe references, brake to a controlled stop otherwise, latch, reset.

Pure and clock-free: time is an argument, nothing is published; ``update`` returns data.

Rule for passing a reference (all in ``kernel.runtime_check``): every enabled slot must be above
its stop band **and** above its stop band plus its *braking band*, the largest loss of that margin
during the brake the guard would apply from this reference. The brake path is known (below), so
the kernel evaluates its end pose too and bounds each margin along it by the two-sided Lipschitz
bound (m_start + m_end − L·d)/2 of ``validate_path`` (``kernel.change_bound``, bounds derived in
``layers.py``); a reference moving away from a limit is therefore not refused, one approaching it
too fast to stop is. So the last passed reference can always be brought to rest inside every
position-dependent layer: this is what "approaching a stop band" means here, decided before the
reference is passed, not after the limit is hit.

Braking profile (analytic, no Ruckig): from the last passed reference (p₀, R₀, W₀ = [V₀, Ω₀]) at
time t₀, decelerate along the current direction with a constant-rate twist ramp
    W(τ) = (1 − τ/T) W₀, σ(τ) = τ − τ²/(2T), p = p₀ + σ V₀, R = exp(σ Ω₀^) R₀, τ = t − t₀ ∈ [0, T],
then hold (p₀ + V₀ T/2, exp(Ω₀ T/2) R₀) at rest. The pose and the twist are continuous (no jump in
the reference); the acceleration steps to −W₀/T. T = ``kernel.brake_time``: with every leg point
moving at ≤ u_i = ‖V₀‖ + ‖Ω₀‖|CB_i| along the brake, |ρ̈_i| ≤ u_i/T + ‖Ω₀‖²|CB_i| + u_i²/ρ_min,i
≤ η·leg_acceleration_max (η = ``brake_fraction``). The brake's pose stays within path length
‖V₀‖T/2 and angle ‖Ω₀‖T/2 of the start, which the braking band covered, so the position-dependent
layers hold throughout. Not guaranteed by construction, but checked on every braking output and
reported in ``GuardState.output_ok``: the leg velocity bound (|ρ̇_i| ≤ σ̇·|ρ̇_i(0)| up to the
rotation of n_i during the brake) and the leg forces of the machine's dynamics while decelerating.

Other checks on references: input sanity (finite, proper rotation, time not running backwards)
and continuity with the last passed reference (a pose jump beyond 1.5 × speed × Δt plus
``jump_*_tolerance`` is a fault: passing it would be a jump in the output). One jump is not a
fault: to a reference at rest at the measured pose (within ``resume_*_tolerance``), which is how
the reference restarts where the platform is after a controller hold (the platform did not
follow the reference while its legs were held; joining it where it is moves nothing).

Caveats: the brake starts at the last passed reference's own time stamp, so the first braking
output continues that reference's motion over the gap to the current time (at a regular control
rate the gap is one period). A reference that decelerates into a limit harder than the guard's
brake (η·leg_acceleration_max) would is refused although it would have stopped in time: a
conservative false stop, not a safety gap. The leg forces are the machine's dynamics (the closed
chain, leg inertia included: ``layers`` item 6).

An estimate the observer refused (its certificate could not exclude another assembly mode, so
the measured pose is not known: ``update(..., estimate_fault=why)``) is a fault too: the guard
stops, source ``observer``.

Faults latch. ``reset(t)`` is accepted only once the platform is at rest on the hold pose and the
condition has cleared: the hold pose is inside every layer, the last measured pose (if any) is
outside its stop band, the observer certifies its estimate again, and the latest reference
received since the fault passes every layer, is at rest (within ``resume_*_tolerance``) and
coincides with the hold pose (so resuming cannot jump).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from hexapod_kinematics.guard import kernel as kn
from hexapod_kinematics.guard.config import (
    INPUT,
    LAYERS,
    SLOT_LAYER,
    GuardConfig,
    GuardConfigError,
)
from hexapod_kinematics.guard.layers import (
    STATUS_MESSAGES,
    Evaluator,
    GuardReport,
    as_rotation,
    margin_of,
    worst_slot,
)
from hexapod_kinematics.path import PathSample
from hexapod_kinematics.rotations import exp_so3, rotation_angle_between

ESTIMATE_REFUSED = 'the observer refuses its estimate'
"""In ``reset``'s answer while dk_observer withholds its estimates (``observer/reset`` is the
way back after a long loss of samples; ``hexapod_control.recovery`` keys on it)."""

IDLE = 'idle'
PASSING = 'passing'
BRAKING = 'braking'
STOPPED = 'stopped'


@dataclasses.dataclass(frozen=True)
class Fault:
    """Why the guard stopped. source: 'reference' (a layer violated), 'stop_band' (a reference
    whose brake would not stay inside a layer), 'measured' (the measured pose in its stop band),
    'continuity' (a reference that jumps), 'input' (malformed reference or time), 'observer'
    (the pose estimate was refused by its certificate)."""

    source: str
    layer: str
    check: str
    label: str
    time: float
    margin: float
    unit: str
    message: str

    @classmethod
    def input(cls, label: str, t: float, message: str, source: str = 'input') -> Fault:
        """An input fault (malformed or discontinuous input): no margin to report."""
        return cls(source, INPUT, source, label, t, -math.inf, '', message)


@dataclasses.dataclass(frozen=True)
class BrakeProfile:
    """The analytic braking profile (module docstring). t0 s, p0 (3,) m, R0 (3, 3), twist0 (6,),
    duration T s."""

    t0: float
    p0: np.ndarray
    R0: np.ndarray
    twist0: np.ndarray
    duration: float

    @property
    def deceleration(self) -> np.ndarray:
        """(6,) [m/s², rad/s²] applied during the brake: −W₀/T."""
        if self.duration <= 0.0:
            return np.zeros(6)
        return -self.twist0 / self.duration

    def sample(self, t: float) -> PathSample:
        T = self.duration
        tau = min(max(float(t) - self.t0, 0.0), T)
        if T > 0.0:
            sigma = tau - tau * tau / (2.0 * T)
            s = 1.0 - tau / T
            acc = -self.twist0 / T if tau < T else np.zeros(6)
        else:
            sigma, s, acc = 0.0, 0.0, np.zeros(6)
        p = self.p0 + sigma * self.twist0[:3]
        R = exp_so3(sigma * self.twist0[3:]) @ self.R0
        return PathSample(p, R, s * self.twist0, acc)

    def end(self) -> PathSample:
        return self.sample(self.t0 + self.duration)


@dataclasses.dataclass(frozen=True)
class GuardState:
    """What the guard did at ``time``.

    mode : 'idle' (no reference yet), 'passing', 'braking', 'stopped'. latched : a fault holds.
    fault : the latched fault. report : layers of the reference given to this update (or None).
    measured_report : layers of the measured pose (or None). brake : the active braking profile.
    output_ok : the returned safe reference satisfies every layer (checked on braking outputs;
    passed references satisfy them by construction).
    """

    time: float
    mode: str
    latched: bool
    fault: Fault | None
    report: GuardReport | None
    measured_report: GuardReport | None
    brake: BrakeProfile | None
    output_ok: bool

    @property
    def warnings(self) -> tuple[str, ...]:
        """Layers of the reference inside their warn band."""
        return self.report.warnings if self.report is not None else ()


def _as_arrays(sample) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    def f64(x, shape):
        if isinstance(x, np.ndarray) and x.dtype == np.float64 and x.flags.c_contiguous:
            arr = x
        else:
            arr = np.ascontiguousarray(x, dtype=float)
        if arr.shape != shape:
            raise ValueError(f'expected shape {shape}, got {arr.shape}')
        return arr

    p = f64(sample.position, (3,))
    rot = sample.rotation
    R = f64(rot, (3, 3)) if np.shape(rot) == (3, 3) else as_rotation(rot)
    W = f64(sample.twist, (6,))
    Wd = f64(sample.acceleration, (6,))
    return p, R, W, Wd


class RuntimeGuard:
    """Guard a stream of references (``update``); brake, latch and ``reset`` as documented above.

    ``initial``: a PathSample the platform is known to rest at (e.g. the home pose or the first
    measured pose); it is the hold pose if the very first reference is refused.
    """

    def __init__(self, config: GuardConfig, *, initial: PathSample | None = None) -> None:
        if not np.all(np.isfinite(config.leg_acceleration_max)):
            raise GuardConfigError(
                'limits.leg_acceleration_max: the runtime guard needs it to brake within limits'
            )
        self.config = config
        self._ev = Evaluator(config)
        self._measured_m = np.empty(kn.K)
        self._measured_aux = np.empty(kn.N_AUX)
        self._zero6 = np.zeros(6)
        self._mode = IDLE
        self._fault: Fault | None = None
        self._brake: BrakeProfile | None = None
        self._last: PathSample | None = None
        self._last_t = -math.inf
        self._last_brake_time = 0.0
        self._t_prev = -math.inf
        self._ref_since_fault: tuple[float, PathSample, bool, str] | None = None
        self._measured_ok = True
        self._measured_reason = ''
        self._measured_pose = None  # the observer's newest pose, as ``update`` took it
        self._estimate_fault = ''
        if initial is not None:
            p, R, _, _ = _as_arrays(initial)
            status, first_v, _ = self._ev.runtime_check(p, R, self._zero6, self._zero6)
            if status != kn.S_OK or first_v >= 0:
                rep = GuardReport(config, self._ev.margins.copy(), self._ev.aux.copy(), status)
                raise GuardConfigError(f'initial pose is not safe: {rep.describe()}')
            self._last = PathSample(p.copy(), R.copy(), np.zeros(6), np.zeros(6))
            self._mode = PASSING

    # ------------------------------------------------------------------ queries
    @property
    def mode(self) -> str:
        return self._mode

    @property
    def latched(self) -> bool:
        return self._fault is not None

    @property
    def fault(self) -> Fault | None:
        return self._fault

    # ------------------------------------------------------------------ helpers
    def _fault_from_slot(
        self, source: str, slot: int, t: float, margins, aux, threshold, message: str
    ) -> Fault:
        layer = LAYERS[SLOT_LAYER[slot]]
        k = worst_slot(self.config, margins, layer, threshold)
        mg = margin_of(self.config, margins, aux, k, threshold=threshold)
        return Fault(
            source, layer, mg.check, mg.label, t, mg.value, mg.unit, f'{message}: {mg.describe()}'
        )

    def _check_measured(self, t: float, measured) -> tuple[GuardReport, Fault | None]:
        if isinstance(measured, PathSample):
            pos, rot = measured.position, measured.rotation
        else:
            pos, rot = measured
        try:
            p = np.ascontiguousarray(pos, dtype=float).reshape(3)
            R = as_rotation(rot)
        except (TypeError, ValueError) as exc:
            rep = GuardReport(
                self.config, np.full(kn.K, np.inf), np.zeros(kn.N_AUX), kn.S_NON_FINITE
            )
            return rep, Fault.input('measured', t, f'measured pose malformed: {exc}')
        status = self._ev.check_into(
            p, R, self._zero6, self._zero6, False, self._measured_m, self._measured_aux
        )
        thr = self.config.measured_stop_band
        rep = GuardReport(
            self.config, self._measured_m.copy(), self._measured_aux.copy(), status, threshold=thr
        )
        if status != kn.S_OK:
            return rep, Fault.input('measured', t, f'measured pose: {STATUS_MESSAGES[status]}')
        bad = np.nonzero(self._measured_m < thr)[0]
        if bad.size:
            return rep, self._fault_from_slot(
                'measured',
                int(bad[0]),
                t,
                self._measured_m,
                self._measured_aux,
                thr,
                'measured pose in the stop band',
            )
        return rep, None

    def _continuity(self, t: float, p, R, W) -> str | None:
        last = self._last
        if last is None:
            return None
        dt = max(t - self._last_t, 0.0)
        c = self.config
        w1 = W.tolist()
        w0 = np.asarray(last.twist, dtype=float).tolist()
        v = math.sqrt(
            max(w1[0] ** 2 + w1[1] ** 2 + w1[2] ** 2, w0[0] ** 2 + w0[1] ** 2 + w0[2] ** 2)
        )
        w = math.sqrt(
            max(w1[3] ** 2 + w1[4] ** 2 + w1[5] ** 2, w0[3] ** 2 + w0[4] ** 2 + w0[5] ** 2)
        )
        d = (p - last.position).tolist()
        dp = math.sqrt(d[0] ** 2 + d[1] ** 2 + d[2] ** 2)
        # angle of R_lastᵀ R: cos = (trace − 1)/2, trace(AᵀB) = Σ A∘B
        cos = 0.5 * (float(np.vdot(np.asarray(last.rotation, dtype=float), R)) - 1.0)
        dang = math.acos(max(-1.0, min(1.0, cos)))
        if dp > 1.5 * v * dt + c.jump_position_tolerance:
            return f'reference jumps {dp * 1e3:.3f} mm in {dt:.4g} s'
        if dang > 1.5 * w * dt + c.jump_angle_tolerance:
            return f'reference jumps {math.degrees(dang):.3f} deg in {dt:.4g} s'
        return None

    def _at_measured(self, p, R, W, measured) -> bool:
        """Is the reference (p, R, W) at rest at the measured pose?"""
        if measured is None:
            return False
        if isinstance(measured, PathSample):
            mp, mR = measured.position, measured.rotation
        else:
            mp, mR = measured
        try:
            mp = np.asarray(mp, dtype=float).reshape(3)
            mR = as_rotation(mR)
        except (TypeError, ValueError):
            return False
        c = self.config
        if (
            float(np.linalg.norm(W[:3])) > c.resume_speed_tolerance
            or float(np.linalg.norm(W[3:])) > c.resume_rate_tolerance
        ):
            return False
        if float(np.linalg.norm(p - mp)) > c.resume_position_tolerance:
            return False
        return rotation_angle_between(mR, R) <= c.resume_angle_tolerance

    def _start_brake(self, t: float) -> None:
        last = self._last
        self._mode = BRAKING
        if last is None:
            self._brake = None
            self._mode = STOPPED
            return
        T = self._last_brake_time if math.isfinite(self._last_brake_time) else 0.0
        self._brake = BrakeProfile(
            self._last_t if math.isfinite(self._last_t) else t,
            np.array(last.position, dtype=float),
            np.array(last.rotation, dtype=float),
            np.array(last.twist, dtype=float),
            T,
        )

    def _brake_output(self, t: float) -> tuple[PathSample | None, bool]:
        if self._brake is None:
            return None, True
        out = self._brake.sample(t)
        if t >= self._brake.t0 + self._brake.duration:
            self._mode = STOPPED
        p, R, W, Wd = _as_arrays(out)
        status = self._ev.check_into(p, R, W, Wd, True, self._measured_m, self._measured_aux)
        ok = status == kn.S_OK and bool(np.all(self._measured_m >= 0.0))
        return out, ok

    # ------------------------------------------------------------------ the cycle
    def update(
        self,
        t: float,
        reference: PathSample | None = None,
        measured_pose=None,
        estimate_fault: str | None = None,
    ) -> tuple[PathSample | None, GuardState]:
        """One guard cycle at time ``t`` (s).

        ``reference``: the trajectory's PathSample for time ``t`` (or None if none arrived);
        ``measured_pose``: (position, quaternion or rotation) or a PathSample, the observer's pose;
        ``estimate_fault``: why the observer refused its latest estimate (None or '' while it
        certifies them): a fault, and a condition ``reset`` waits on.
        Returns (safe_reference, state): the reference itself while passing; the braking or hold
        sample at ``t`` while braking or stopped; None when there is nothing new to send (no
        reference while passing, or no safe pose known yet).
        """
        t = float(t)
        fault: Fault | None = None
        if not math.isfinite(t) or t < self._t_prev:
            fault = Fault(
                'input',
                INPUT,
                'time',
                'time',
                t,
                -math.inf,
                's',
                f'time {t} is not finite or runs backwards (previous {self._t_prev})',
            )
            t = self._t_prev if math.isfinite(self._t_prev) else 0.0
        self._t_prev = t

        self._estimate_fault = estimate_fault or ''
        if self._estimate_fault:
            fault = fault or Fault.input(
                'pose_estimate',
                t,
                f'pose estimate refused by the observer: {self._estimate_fault}',
                source='observer',
            )

        measured_report = None
        if measured_pose is not None:
            self._measured_pose = measured_pose
            measured_report, mfault = self._check_measured(t, measured_pose)
            self._measured_ok = mfault is None
            self._measured_reason = '' if mfault is None else mfault.message
            fault = fault or mfault

        report = None
        ref_arrays = None
        ref_ok = False
        ref_reason = ''
        brake_T = 0.0
        if reference is not None:
            try:
                ref_arrays = _as_arrays(reference)
            except (TypeError, ValueError, AttributeError) as exc:
                ref_reason = f'reference malformed: {exc}'
                fault = fault or Fault.input('reference', t, ref_reason)
            if ref_arrays is not None:
                p, R, W, Wd = ref_arrays
                status, first_v, first_band = self._ev.runtime_check(p, R, W, Wd)
                ev = self._ev
                report = GuardReport(self.config, ev.margins.copy(), ev.aux.copy(), status)
                brake_T = float(ev.aux[kn.X_BRAKE_TIME])
                if status != kn.S_OK:
                    ref_reason = f'reference: {STATUS_MESSAGES[status]}'
                    f = Fault.input('reference', t, ref_reason)
                elif first_v >= 0:
                    f = self._fault_from_slot(
                        'reference',
                        first_v,
                        t,
                        ev.margins,
                        ev.aux,
                        self.config.stop_band,
                        'reference violates a layer',
                    )
                    ref_reason = f.message
                elif first_band >= 0:
                    thr = self.config.stop_band + ev.band
                    f = self._fault_from_slot(
                        'stop_band',
                        first_band,
                        t,
                        ev.margins,
                        ev.aux,
                        thr,
                        f'reference approaches a limit faster than the guard can brake '
                        f'(braking band {ev.band[first_band]:.4g})',
                    )
                    ref_reason = f.message
                else:
                    f = None
                    jump = self._continuity(t, p, R, W) if self._mode == PASSING else None
                    if jump is not None and self._at_measured(p, R, W, measured_pose):
                        jump = None  # the reference restarts at rest where the platform is
                    if jump is not None:
                        f = Fault.input('reference', t, jump, source='continuity')
                        ref_reason = jump
                    ref_ok = f is None
                fault = fault or f
            if self._fault is not None:
                self._ref_since_fault = (t, reference, ref_ok, ref_reason)

        # Braking or stopped: follow the profile whatever arrives.
        if self._mode in (BRAKING, STOPPED):
            out, ok = self._brake_output(t)
            return out, self._state(t, report, measured_report, ok)

        if fault is not None:
            self._fault = fault
            self._ref_since_fault = None
            self._start_brake(t)
            out, ok = self._brake_output(t)
            return out, self._state(t, report, measured_report, ok)

        if reference is not None and ref_ok:
            self._last = reference
            self._last_t = t
            self._last_brake_time = brake_T
            self._mode = PASSING
            return reference, self._state(t, report, measured_report, True)
        return None, self._state(t, report, measured_report, True)

    def try_pass(self, t: float, p, R, W, Wd, measured_pose=None) -> bool:
        """The loop's fast path: pass the reference (p, R, W, Wd: float64 arrays of shapes (3,),
        (3, 3), (6,), (6,)) at time ``t`` if ``update`` would pass it with nothing to report,
        and return True, with the guard's state exactly as ``update`` would leave it. Otherwise
        change nothing and return False: the caller then runs ``update``, which decides (and
        says) what is wrong. Only the checks, none of the reports: ~20 µs instead of ~50.

        ``measured_pose``: (position (3,), rotation (3, 3)) float64 arrays, or None."""
        if self._mode != PASSING or self._fault is not None:
            return False
        if not t >= self._t_prev or not math.isfinite(t):  # NaN fails the first test
            return False
        ev = self._ev
        if measured_pose is not None:
            mp, mR = measured_pose
            status = ev.check_into(
                mp, mR, self._zero6, self._zero6, False, self._measured_m, self._measured_aux
            )
            if status != kn.S_OK or (self._measured_m < self.config.measured_stop_band).any():
                return False
        status, first_v, first_band = ev.runtime_check(p, R, W, Wd)
        if status != kn.S_OK or first_v >= 0 or first_band >= 0:
            return False
        if self._continuity(t, p, R, W) is not None:
            return False
        self._t_prev = t
        if measured_pose is not None:
            self._measured_ok = True
            self._measured_reason = ''
        self._last = PathSample(p, R, W, Wd)
        self._last_t = t
        self._last_brake_time = float(ev.aux[kn.X_BRAKE_TIME])
        return True

    def reset(self, t: float) -> tuple[bool, str]:
        """Clear the latched fault if the condition has cleared (module docstring).

        Returns (accepted, reason). On acceptance the guard passes references again, starting
        from the hold pose."""
        if self._fault is None:
            return True, 'no fault latched'
        t = float(t)
        if not math.isfinite(t):
            return False, f'reset time {t} is not finite'
        if self._brake is not None and t < self._brake.t0 + self._brake.duration:
            return False, f'still braking until t={self._brake.t0 + self._brake.duration:.4f} s'
        if self._brake is None:
            hold = None
        else:
            hold = self._brake.end()
            p, R, _, _ = _as_arrays(hold)
            status = self._ev.check_into(
                p, R, self._zero6, self._zero6, False, self._measured_m, self._measured_aux
            )
            if status != kn.S_OK or np.any(self._measured_m < self.config.stop_band):
                rep = GuardReport(
                    self.config, self._measured_m.copy(), self._measured_aux.copy(), status
                )
                return False, f'the hold pose is not safe: {rep.describe()}'
        if not self._measured_ok:
            return False, f'condition not cleared: {self._measured_reason}'
        if self._estimate_fault:
            return (
                False,
                f'condition not cleared: {ESTIMATE_REFUSED} ({self._estimate_fault}): '
                'observer/reset certifies afresh',
            )
        if self._ref_since_fault is None:
            return False, 'no reference received since the fault: send one at the hold pose'
        t_ref, ref, ok, reason = self._ref_since_fault
        if not ok:
            return False, f'condition not cleared: latest reference (t={t_ref:.4f} s): {reason}'
        c = self.config
        p, R, W, _ = _as_arrays(ref)
        if (
            float(np.linalg.norm(W[:3])) > c.resume_speed_tolerance
            or float(np.linalg.norm(W[3:])) > c.resume_rate_tolerance
        ):
            return False, 'the latest reference is moving: resume from rest at the hold pose'
        restart = hold
        if hold is not None:
            dp = float(np.linalg.norm(p - hold.position))
            dang = rotation_angle_between(hold.rotation, R)
            if dp > c.resume_position_tolerance or dang > c.resume_angle_tolerance:
                # The platform did not follow the braking reference (the controller held its
                # legs, the plant braked): a reference at rest where the observer measures the
                # platform is the restart without a step, as the controller's own resume asks
                # of the trajectory node. Passing goes on from that reference.
                if not self._at_measured(p, R, W, self._measured_pose):
                    return False, (
                        f'the latest reference is {dp * 1e3:.3f} mm / '
                        f'{math.degrees(dang):.3f} deg from the hold pose and not at rest at '
                        'the measured pose: replan from the hold pose or from the measured pose'
                    )
                restart = PathSample(p, R, W, np.zeros(6))
        self._fault = None
        self._ref_since_fault = None
        self._mode = PASSING
        if restart is not None:
            self._last = restart
            self._last_t = t
            self._last_brake_time = 0.0
        self._brake = None
        if restart is not hold:
            return True, 'reset: passing from the reference at rest at the measured pose'
        return True, 'reset'

    def _state(self, t, report, measured_report, output_ok) -> GuardState:
        return GuardState(
            time=t,
            mode=self._mode,
            latched=self._fault is not None,
            fault=self._fault,
            report=report,
            measured_report=measured_report,
            brake=self._brake,
            output_ok=output_ok,
        )

"""Direct kinematics cost and robustness: ours (compiled, numpy) against SciPy, Rubin's
Nelder-Mead and a plain C port of the same Newton step, all on one 1 kHz pose stream.

Standalone: ``.venv/bin/python bench/bench_dk.py [--preset NAME]``. Every row is measured in this
run on the same stream (the preset's home pose plus a tilted circle, sampled at 1 ms), each solve
warm-started from that method's previous estimate, and quoted as median / p99 per solve and as
the ratio of medians to "ours (compiled)": this 2-core VM is noisy (reference/environment-verified
§1.12), so only same-run ratios mean anything. The cold-start columns solve N random workspace
poses from the home pose. The C row is built here with the system ``cc -O2`` into bench/.build/.
"""

from __future__ import annotations

import argparse
import ctypes
import math
import platform
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import scipy.optimize
from numba import njit

from hexapod_kinematics import dk_compiled as dkc
from hexapod_kinematics import dk_reference as book
from hexapod_kinematics.assembly_modes import all_assembly_modes
from hexapod_kinematics.direct_kinematics import DirectKinematics
from hexapod_kinematics.geometry import load_preset
from hexapod_kinematics.inverse_kinematics import leg_kinematics, leg_lengths_batch
from hexapod_kinematics.progress import Progress
from hexapod_kinematics.rotations import (
    euler_zxz_to_matrix,
    exp_so3,
    hat,
    rot_x,
    rot_y,
    rot_z,
    rotation_angle_between,
)

HERE = Path(__file__).resolve().parent
BUILD = HERE / '.build'
C_SOURCE = HERE / 'dk_newton.c'
DT = 1e-3


# ---- inputs ------------------------------------------------------------------------------------
def pose_stream(preset, count: int):
    """A smooth 1 kHz trajectory: a circle of half the workspace radius about the home position,
    a tilt of 10 % of tilt_max whose axis turns with the circle, a torsion of ±10 % torsion_max;
    the frequency keeps the speed within half the preset's velocity limit (≤ 0.5 Hz)."""
    g, ws = preset.geometry, preset.workspace
    if 'position_radius' in ws:
        radius = 0.5 * ws['position_radius']
    else:
        radius = 0.25 * float(np.min(np.subtract(ws['position_box_max'], ws['position_box_min'])))
    v_max = float(np.min(preset.raw.get('motion', {}).get('velocity_max', [0.1])[:3]))
    f = min(0.5, 0.5 * v_max / (2 * math.pi * radius))
    w = 2 * math.pi * f
    t = np.arange(count) * DT
    P = g.home_position + np.stack(
        [radius * np.cos(w * t), radius * np.sin(w * t), 0.25 * radius * np.sin(2 * w * t)], 1
    )
    tilt, torsion = 0.1 * ws['tilt_max'], 0.1 * ws['torsion_max']
    Rs = np.array(
        [
            exp_so3(tilt * np.array([-math.sin(w * s), math.cos(w * s), 0.0]))
            @ rot_z(torsion * math.sin(w * s))
            @ g.home_rotation
            for s in t
        ]
    )
    rho = leg_lengths_batch(g, P, Rs)
    assert np.all((rho > g.leg_length_min) & (rho < g.leg_length_max)), 'stream leaves the limits'
    return P, Rs, rho, f


def workspace_poses(preset, count: int, seed: int = 1):
    """Random poses of the preset's workspace (legs within limits) for the cold-start columns."""
    g, ws = preset.geometry, preset.workspace
    rng = np.random.default_rng(seed)
    P_out, R_out = [], []
    while sum(len(x) for x in P_out) < count:
        n = 4 * count
        if 'position_radius' in ws:
            r = ws['position_radius'] * np.sqrt(rng.uniform(size=n))
            a = rng.uniform(0, 2 * math.pi, n)
            P = np.stack(
                [
                    r * np.cos(a),
                    r * np.sin(a),
                    rng.uniform(ws['position_z_min'], ws['position_z_max'], n),
                ],
                1,
            )
        else:
            P = rng.uniform(ws['position_box_min'], ws['position_box_max'], size=(n, 3))
        tilt = rng.uniform(0, ws['tilt_max'], n)
        b = rng.uniform(0, 2 * math.pi, n)
        tor = rng.uniform(-ws['torsion_max'], ws['torsion_max'], n)
        Rs = np.array(
            [
                exp_so3(t * np.array([math.cos(c), math.sin(c), 0])) @ rot_z(s)
                for t, c, s in zip(tilt, b, tor, strict=True)
            ]
        )
        rho = leg_lengths_batch(g, P, Rs)
        ok = np.all((rho >= g.leg_length_min) & (rho <= g.leg_length_max), axis=1)
        P_out.append(P[ok])
        R_out.append(Rs[ok])
    P, Rs = np.concatenate(P_out)[:count], np.concatenate(R_out)[:count]
    return P, Rs, leg_lengths_batch(g, P, Rs)


def _angles(R_a, R_b):
    M = np.einsum('nji,njk->nik', R_a, R_b)
    vee = np.stack([M[:, 2, 1] - M[:, 1, 2], M[:, 0, 2] - M[:, 2, 0], M[:, 1, 0] - M[:, 0, 1]], 1)
    return np.arctan2(0.5 * np.linalg.norm(vee, axis=1), 0.5 * (np.einsum('nii->n', M) - 1.0))


def _pose_error(P, Rs, P_est, R_est) -> float:
    """max over the stream of max(|Δp|∞ m, angle rad)."""
    return float(max(np.max(np.abs(P_est - P)), np.max(_angles(R_est, Rs))))


def _stats_us(ns) -> tuple[float, float]:
    us = np.sort(np.asarray(ns, dtype=float)) / 1e3
    return float(statistics.median(us)), float(us[min(len(us) - 1, int(0.99 * len(us)))])


def timer_overhead_ns() -> float:
    samples = []
    for _ in range(20000):
        t0 = time.perf_counter_ns()
        samples.append(time.perf_counter_ns() - t0)
    return float(statistics.median(samples))


# ---- the C row ---------------------------------------------------------------------------------
def build_c_library() -> tuple[ctypes.CDLL | None, str]:
    """Compile bench/dk_newton.c with the system cc -O2; (None, why) if that is impossible."""
    cc = shutil.which('cc') or shutil.which('gcc') or shutil.which('clang')
    if cc is None:
        return None, 'no C compiler on this machine'
    BUILD.mkdir(exist_ok=True)
    lib = BUILD / 'dk_newton.so'
    if not lib.exists() or lib.stat().st_mtime < C_SOURCE.stat().st_mtime:
        cmd = [cc, '-O2', '-shared', '-fPIC', '-o', str(lib), str(C_SOURCE), '-lm']
        done = subprocess.run(cmd, capture_output=True, text=True, check=False)
        if done.returncode != 0:
            return None, f'cc failed: {done.stderr.strip()[:200]}'
    dll = ctypes.CDLL(str(lib))
    dll.dk_now_ns.restype = ctypes.c_uint64
    dll.dk_now_ns.argtypes = []
    dll.dk_ctx_size.restype = ctypes.c_int
    return dll, f'{Path(cc).name} -O2'


def _ptr(a: np.ndarray):
    return a.ctypes.data_as(ctypes.c_void_p)


class CSolver:
    """The C port, initialised from the same geometry, settings and start pose as ours."""

    def __init__(self, dll, dk: DirectKinematics, p0, R0):
        self.dll = dll
        self.ctx = ctypes.create_string_buffer(dll.dk_ctx_size())
        b = dk._impl.buf
        self.keep = [
            np.ascontiguousarray(x, dtype=float)
            for x in (
                b[dkc.A_PTS : dkc.A_PTS + 18],
                b[dkc.B_PTS : dkc.B_PTS + 18],
                b[dkc.L_MIN : dkc.L_MIN + 6],
                b[dkc.L_MAX : dkc.L_MAX + 6],
                b[dkc.L_MARGIN : dkc.L_MARGIN + 6],
                b[dkc.P_TOL : dkc.P_GROWTH + 1],
                p0,
                np.asarray(R0).ravel(),
            )
        ]
        dll.dk_init(self.ctx, *[_ptr(x) for x in self.keep])

    def stream(self, rho):
        n = len(rho)
        it, ns, poses = np.zeros(n, np.int64), np.zeros(n, np.int64), np.zeros((n, 12))
        rho = np.ascontiguousarray(rho)
        self.dll.dk_stream(self.ctx, _ptr(rho), n, _ptr(it), _ptr(ns), _ptr(poses))
        return it, ns, poses

    def cold(self, rho, p0, R0):
        n = len(rho)
        it, poses = np.zeros(n, np.int64), np.zeros((n, 12))
        rho = np.ascontiguousarray(rho)
        p0, R0 = np.ascontiguousarray(p0, float), np.ascontiguousarray(R0, float).ravel()
        self.dll.dk_cold(self.ctx, _ptr(rho), n, _ptr(p0), _ptr(R0), _ptr(it), _ptr(poses))
        return it, poses


def make_timed_loop(now):
    """A numba loop timing each ``dk_solve`` (and ``dk_track``, the tracking-safety test, with
    ``track``) with the C library's clock (same timer as C)."""

    @njit(cache=False)
    def timed(buf, rho, ns, iterations, poses, track):
        for k in range(rho.shape[0]):
            t0 = now()
            code = dkc.dk_solve(buf, rho[k])
            if track and code == 0:
                dkc.dk_track(buf, 1e-3)
            t1 = now()
            ns[k] = t1 - t0
            iterations[k] = int(buf[dkc.OUT_ITER]) if code == 0 else -1 - code
            for j in range(12):
                poses[k, j] = buf[dkc.OUT + j]

    return timed


# ---- the SciPy rows ----------------------------------------------------------------------------
def _left_jacobian(w):
    """J_l(w): d exp(ŵ) = (J_l dw)^ exp(ŵ)."""
    t = float(np.linalg.norm(w))
    W = hat(w)
    if t < 1e-8:
        return np.eye(3) + 0.5 * W
    return np.eye(3) + (1 - math.cos(t)) / t**2 * W + (t - math.sin(t)) / t**3 * (W @ W)


class LeastSquaresDK:
    """scipy.optimize.least_squares (MINPACK 'lm') on f = ρ(p0 + q, exp(ŵ) R0) − ρ_measured in
    the chart about the previous estimate, with the exact analytic Jacobian."""

    def __init__(self, g, p0, R0):
        self.g, self.p, self.R = g, np.array(p0, float), np.array(R0, float)

    def solve(self, rho):
        g, p0, R0 = self.g, self.p, self.R

        def fun(x):
            return leg_kinematics(g, p0 + x[:3], exp_so3(x[3:]) @ R0).lengths - rho

        def jac(x):
            legs = leg_kinematics(g, p0 + x[:3], exp_so3(x[3:]) @ R0)
            n = legs.directions
            return np.hstack([n, np.cross(legs.platform_arms, n) @ _left_jacobian(x[3:])])

        r = scipy.optimize.least_squares(
            fun, np.zeros(6), jac=jac, method='lm', xtol=1e-15, ftol=1e-15, gtol=1e-15
        )
        self.p, self.R = p0 + r.x[:3], exp_so3(r.x[3:]) @ R0
        return r.nfev, float(np.max(np.abs(r.fun)))


def _rxryrz(x):
    return rot_x(x[3]) @ rot_y(x[4]) @ rot_z(x[5])


class NelderMeadDK:
    """Rubin ts_mthexapod style (reference/peers.md §1.3): scipy.optimize.minimize Nelder-Mead
    on the summed squared strut error, pose (x, y, z, rx, ry, rz) with R = Rx Ry Rz, tol 1e-6,
    warm-started from the previous solution."""

    def __init__(self, g, p0, R0):
        self.g = g
        ry = math.asin(max(-1.0, min(1.0, R0[0, 2])))
        rx = math.atan2(-R0[1, 2], R0[2, 2])
        rz = math.atan2(-R0[0, 1], R0[0, 0])
        self.x = np.array([*p0, rx, ry, rz])

    def solve(self, rho):
        g = self.g

        def cost(x):
            d = g.platform_points @ _rxryrz(x).T + x[:3] - g.base_points
            return float(np.sum((np.sqrt(np.einsum('ij,ij->i', d, d)) - rho) ** 2))

        r = scipy.optimize.minimize(cost, self.x, method='Nelder-Mead', tol=1e-6)
        self.x = r.x
        d = g.platform_points @ _rxryrz(r.x).T + r.x[:3] - g.base_points
        return r.nfev, float(np.max(np.abs(np.linalg.norm(d, axis=1) - rho)))

    @property
    def pose(self):
        return self.x[:3].copy(), _rxryrz(self.x)


# ---- the table ---------------------------------------------------------------------------------
def _python_loop(dk: DirectKinematics, rho):
    n = len(rho)
    ns, it, out = np.empty(n, np.int64), np.empty(n, np.int64), np.empty((n, 12))
    solve = dk.solve_into
    for k in range(n):
        x = rho[k]
        t0 = time.perf_counter_ns()
        code = solve(x)
        ns[k] = time.perf_counter_ns() - t0
        it[k] = dk.out_iterations if code == 0 else -1 - code
        out[k] = dk.output[:12]
    return ns, it, out


def _python_track_loop(dk: DirectKinematics, rho, dt: float = 1e-3):
    """``_python_loop`` with the observer's tracking-safety test after each solve (timed)."""
    n = len(rho)
    ns, it, out = np.empty(n, np.int64), np.empty(n, np.int64), np.empty((n, 12))
    verdicts = np.empty(n, np.int64)
    solve, track = dk.solve_into, dk.track
    for k in range(n):
        x = rho[k]
        t0 = time.perf_counter_ns()
        code = solve(x)
        verdicts[k] = track(dt) if code == 0 else -1
        ns[k] = time.perf_counter_ns() - t0
        it[k] = dk.out_iterations if code == 0 else -1 - code
        out[k] = dk.output[:12]
    return ns, it, out, verdicts


def _cold(dk: DirectKinematics, rho):
    it, out = np.empty(len(rho), np.int64), np.empty((len(rho), 12))
    for k in range(len(rho)):
        dk.reset()
        code = dk.solve_into(rho[k])
        it[k] = dk.out_iterations if code == 0 else -1 - code
        out[k] = dk.output[:12]
    return it, out


def _cold_summary(it, out, P, Rs):
    ok = it >= 0
    err = np.maximum(
        np.max(np.abs(out[:, :3] - P), axis=1), _angles(out[:, 3:].reshape(-1, 3, 3), Rs)
    )
    ok &= err < 1e-9
    return {
        'cold_success': float(np.mean(ok)),
        'cold_iter_mean': float(np.mean(it[ok])) if ok.any() else math.nan,
        'cold_iter_max': int(np.max(it[ok])) if ok.any() else -1,
        'cold_n': len(it),
    }


def rows(
    preset_name: str = 'inria_left_hand',
    n_stream: int = 3000,
    n_slow: int = 300,
    n_cold: int = 2000,
    n_cold_slow: int = 100,
) -> list[dict]:
    """One dict per method: name, median_us, p99_us, ratio (median / ours compiled), iterations
    mean/max, max residual (m) and pose error over the stream, cold-start success/iterations."""
    preset = load_preset(preset_name)
    g = preset.geometry
    P, Rs, rho, _f = pose_stream(preset, n_stream)
    Pc, Rc, rhoc = workspace_poses(preset, n_cold)
    p0, R0 = P[0], Rs[0]
    table: list[dict] = []
    progress = Progress('bench_dk', 11, 'rows')

    def add(
        name, ns, it, poses=None, residual=math.nan, n=None, note='', cold=None, pose_error=None
    ):
        n = len(ns) if n is None else n
        med, p99 = _stats_us(ns)
        it = np.asarray(it)
        if pose_error is None and poses is not None:
            pose_error = _pose_error(P[:n], Rs[:n], poses[:, :3], poses[:, 3:].reshape(-1, 3, 3))
        row = {
            'name': name,
            'median_us': med,
            'p99_us': p99,
            'iter_mean': float(np.mean(it)),
            'iter_max': int(np.max(it)),
            'failures': int(np.sum(it < 0)),
            'max_residual_m': residual,
            'max_pose_error': math.nan if pose_error is None else pose_error,
            'n': n,
            'note': note,
        }
        row.update(cold or {})
        table.append(row)
        progress.advance(detail=name)
        return row

    def residual_of(poses, rho_k):
        Rk = poses[:, 3:].reshape(-1, 3, 3)
        return float(np.max(np.abs(leg_lengths_batch(g, poses[:, :3], Rk) - rho_k)))

    # Ours, compiled: the hot path from Python, default settings (certify on).
    dk = DirectKinematics(g)
    dk.reset(p0, R0)
    _python_loop(dk, rho[:200])  # warm caches
    dk.reset(p0, R0)
    ns, it, out = _python_loop(dk, rho)
    cold_dk = DirectKinematics(g)
    cold_ours = _cold_summary(*_cold(cold_dk, rhoc), Pc, Rc)
    ours = add(
        'ours compiled: solve_into() from Python',
        ns,
        it,
        out,
        residual_of(out, rho),
        cold=cold_ours,
        note='certified radius on',
    )

    dk_nc = DirectKinematics(g, certify=False)
    dk_nc.reset(p0, R0)
    ns, it, out = _python_loop(dk_nc, rho)
    add('ours compiled, certify=False', ns, it, out, residual_of(out, rho), note='no radius')

    # The observer's tick: the solve and the tracking-safety test (Merlet §4.6.1.3, issue 12).
    velocity = preset.raw['motion']['velocity_max']
    dk_t = DirectKinematics(g, velocity_max=velocity)
    dk_t.reset(p0, R0)
    dk_t.start(rho[0])
    ns, it, out, verdicts = _python_track_loop(dk_t, rho)
    add(
        'ours compiled + tracking test: solve_into() + track()',
        ns,
        it,
        out,
        residual_of(out, rho),
        note=f'{int(np.sum(verdicts == 0))}/{len(rho)} certified',
    )

    # How the per-call cost splits: the numba dispatcher vs our entry-point call vs pure work.
    dk.reset(p0, R0)
    buf = dk._impl.buf
    n = len(rho)
    ns_disp = np.empty(n, np.int64)
    f = dkc.dk_solve
    for k in range(n):
        x = rho[k]
        t0 = time.perf_counter_ns()
        f(buf, x)
        ns_disp[k] = time.perf_counter_ns() - t0
    add('ours kernel via numba dispatcher', ns_disp, it, note='no checks; +dispatch')

    dll, c_note = build_c_library()
    if dll is not None:
        loop = make_timed_loop(dll.dk_now_ns)
        variants = ((True, False, ''), (False, False, ', certify=False'), (True, True, ' + track'))
        for certify, track, label in variants:
            d = DirectKinematics(g, certify=certify, velocity_max=velocity if track else None)
            d.reset(p0, R0)
            if track:
                d.start(rho[0])
            b = d._impl.buf.copy()
            ns_l, it_l, out_l = np.empty(n, np.int64), np.empty(n, np.int64), np.empty((n, 12))
            loop(b.copy(), rho[:10], ns_l[:10], it_l[:10], out_l[:10], track)  # compile
            loop(b, rho, ns_l, it_l, out_l, track)
            add(
                f'ours compiled in a numba loop{label}',
                ns_l,
                it_l,
                out_l,
                residual_of(out_l, rho),
                note='work only, C clock',
            )
    else:
        b = buf.copy()
        it_l, out_l = np.empty(n, np.int64), np.empty((n, 12))
        dk.reset(p0, R0)
        b = dk._impl.buf.copy()
        t0 = time.perf_counter_ns()
        dkc.dk_solve_stream(b, rho, it_l, out_l)
        mean_ns = (time.perf_counter_ns() - t0) / n
        add(
            'ours compiled in a numba loop (mean only)',
            np.full(n, mean_ns),
            it_l,
            out_l,
            residual_of(out_l, rho),
            note='no C clock: loop mean',
        )

    # Ours, numpy reference (quasi-Newton, and plain Newton).
    for method in ('quasi_newton', 'newton'):
        d = DirectKinematics(g, backend='numpy', method=method)
        d.reset(p0, R0)
        ns, it, out = _python_loop(d, rho[:1000])
        cold = _cold_summary(
            *_cold(DirectKinematics(g, backend='numpy', method=method), rhoc[:500]),
            Pc[:500],
            Rc[:500],
        )
        add(
            f'ours numpy reference, {method}',
            ns,
            it,
            out,
            residual_of(out, rho[:1000]),
            note='same algorithm, numpy/LAPACK',
            cold=cold,
        )

    # The plain C port (per-solve clock inside C).
    if dll is not None:
        for certify, label in ((True, ''), (False, ', certify=False')):
            d = DirectKinematics(g, certify=certify)
            c = CSolver(dll, d, p0, R0)
            c.stream(rho[:200])
            c = CSolver(dll, d, p0, R0)
            it, ns, out = c.stream(rho)
            cold = None
            if certify:
                cit, cout = CSolver(dll, d, p0, R0).cold(rhoc, g.home_position, g.home_rotation)
                cold = _cold_summary(cit, cout, Pc, Rc)
            add(
                f'plain C port ({c_note}){label}',
                ns,
                it,
                out,
                residual_of(out, rho),
                note='timed in C',
                cold=cold,
            )
    else:
        table.append(
            {
                'name': f'plain C port: not run ({c_note})',
                'median_us': math.nan,
                'p99_us': math.nan,
                'note': c_note,
            }
        )

    # SciPy least_squares, warm-started from its previous estimate.
    ls = LeastSquaresDK(g, p0, R0)
    ns, it, res, out = [], [], [], np.empty((n_slow * 3, 12))
    m = min(len(rho), 3 * n_slow)
    for k in range(m):
        t0 = time.perf_counter_ns()
        nfev, r = ls.solve(rho[k])
        ns.append(time.perf_counter_ns() - t0)
        it.append(nfev)
        res.append(r)
        out[k, :3], out[k, 3:] = ls.p, ls.R.ravel()
    cold_ok, cold_it = [], []
    for k in range(n_cold_slow):
        c = LeastSquaresDK(g, g.home_position, g.home_rotation)
        nfev, r = c.solve(rhoc[k])
        err = max(np.max(np.abs(c.p - Pc[k])), _angles(c.R[None], Rc[k][None])[0])
        cold_ok.append(err < 1e-9)
        cold_it.append(nfev)
    cold = {
        'cold_success': float(np.mean(cold_ok)),
        'cold_iter_mean': float(np.mean(cold_it)),
        'cold_iter_max': int(np.max(cold_it)),
        'cold_n': n_cold_slow,
    }
    add(
        'scipy least_squares (lm, analytic J)',
        ns,
        it,
        out[:m],
        max(res),
        n=m,
        note='iterations = nfev',
        cold=cold,
    )

    # Rubin-style Nelder-Mead.
    nm = NelderMeadDK(g, p0, R0)
    ns, it, res, out = [], [], [], np.empty((n_slow, 12))
    for k in range(n_slow):
        t0 = time.perf_counter_ns()
        nfev, r = nm.solve(rho[k])
        ns.append(time.perf_counter_ns() - t0)
        it.append(nfev)
        res.append(r)
        p, R = nm.pose
        out[k, :3], out[k, 3:] = p, R.ravel()
    cold_ok, cold_it = [], []
    for k in range(n_cold_slow // 2):
        c = NelderMeadDK(g, g.home_position, g.home_rotation)
        nfev, _ = c.solve(rhoc[k])
        p, R = c.pose
        cold_ok.append(max(np.max(np.abs(p - Pc[k])), _angles(R[None], Rc[k][None])[0]) < 1e-9)
        cold_it.append(nfev)
    cold = {
        'cold_success': float(np.mean(cold_ok)),
        'cold_iter_mean': float(np.mean(cold_it)),
        'cold_iter_max': int(np.max(cold_it)),
        'cold_n': n_cold_slow // 2,
    }
    add(
        'SciPy Nelder-Mead (Rubin ts_mthexapod)',
        ns,
        it,
        out,
        max(res),
        n=n_slow,
        note='tol 1e-6; iterations = nfev',
        cold=cold,
    )

    progress.close()
    for row in table:
        row['ratio'] = row['median_us'] / ours['median_us']
    return table


def format_table(table: list[dict], preset_name: str, overhead_ns: float, freq: float) -> str:
    head = (
        f'{"method":46s} {"median us":>9s} {"p99 us":>8s} {"x ours":>7s} {"iter mean/max":>13s} '
        f'{"max resid m":>11s} {"pose err":>8s} {"n":>5s} {"cold ok":>7s} {"cold it":>9s}'
    )
    lines = [head, '-' * len(head)]
    for r in table:
        if math.isnan(r.get('median_us', math.nan)) and 'iter_mean' not in r:
            lines.append(f'{r["name"]:46s}  (not run: {r["note"]})')
            continue
        cold = (
            f'{100 * r["cold_success"]:6.1f}% {r["cold_iter_mean"]:4.1f}/{r["cold_iter_max"]:<4d}'
            if 'cold_success' in r
            else f'{"":7s} {"":9s}'
        )
        lines.append(
            f'{r["name"]:46s} {r["median_us"]:9.2f} {r["p99_us"]:8.2f} {r["ratio"]:7.1f} '
            f'{r["iter_mean"]:6.2f}/{r["iter_max"]:<6d} {r["max_residual_m"]:11.1e} '
            f'{r["max_pose_error"]:8.1e} {r["n"]:5d} {cold}'
        )
    cold_n = next((r['cold_n'] for r in table if 'cold_n' in r), 0)
    lines += [
        '',
        f'Preset {preset_name}; stream: home + tilted circle at {freq:.3g} Hz, 1 ms samples, '
        "each solve warm-started from that method's previous estimate; tolerance 1e-12 m on the "
        'max leg error for ours and C.',
        'Python rows timed with perf_counter_ns around each call (timer overhead '
        f'~{overhead_ns:.0f} ns, included); "numba loop" and C rows timed with clock_gettime '
        'inside compiled code.',
        'x ours = median / median of "ours compiled: solve_into() from Python". pose err = max '
        '(|dp| m, angle rad) vs the true stream pose. Slow rows use the first n ticks.',
        f'cold ok / cold it: {cold_n} random workspace poses (fewer for SciPy/numpy rows) solved '
        'from the home pose; ok = converged to the true pose within 1e-9.',
        f'Machine: {platform.processor() or platform.machine()}, '
        f'Python {platform.python_version()}, numpy {np.__version__}, scipy {scipy.__version__}.',
    ]
    return '\n'.join(lines)


# ---- Merlet Table 4.8 as the book ran it -------------------------------------------------------
BOOK_ROWS = (
    ('kinematic_jacobian', '1 kinematic-J QN, J const at (0,0,40 cm)'),
    ('euler_jacobian', '2 Euler-J QN, J const at (0,0,40 cm,0,12°,0)'),
    ('three_points', '3 three-point QN (9 unknowns), J const'),
)


def _median_ns(f, repeats: int) -> float:
    samples = []
    for _ in range(repeats):
        t0 = time.perf_counter_ns()
        f()
        samples.append(time.perf_counter_ns() - t0)
    return float(statistics.median(samples))


def table_4_8(preset_name: str = 'inria_left_hand', repeats: int = 200) -> dict:
    """Merlet §4.6.3 on the tests of Table 4.8 (``dk_reference``): per method and test the book's
    time (Table 4.9, None = "−"), and ours: updates to 0.01 cm (None if not converged, with the
    reason), time; our compiled DK from the same estimates; the homotopy (all solutions) in place
    of the book's TSSM polynomial."""
    g = load_preset(preset_name).geometry
    cases = []
    for exact, estimate in book.TABLE_4_8:
        p, R = book.book_pose(exact)
        cases.append((p, R, leg_lengths_batch(g, p[None], R[None])[0], book.book_vector(estimate)))
    out = {'preset': preset_name, 'rows': []}
    for key, label in BOOK_ROWS:
        f = book.REFERENCE_METHODS[key]
        its, us = [], []
        for _p, _R, rho, start in cases:
            r = f(g, rho, start)
            its.append(r.iterations if r.converged else None)
            us.append(_median_ns(lambda f=f, rho=rho, start=start: f(g, rho, start), 20) / 1e3)
        out['rows'].append(
            {'key': key, 'label': label, 'book_us': book.TABLE_4_9[key], 'iterations': its,
             'us': us, 'note': 'numpy, as the book ran it (updates to 0.01 cm)'}
        )  # fmt: skip
    # Ours: the compiled kernel from the book's estimates (cold: the estimate is the warm start).
    for method, tol, label in (
        ('quasi_newton', book.TOLERANCE, 'ours compiled quasi-Newton, tol 0.01 cm'),
        ('newton', book.TOLERANCE, 'ours compiled Newton, tol 0.01 cm'),
        ('quasi_newton', 1e-12, 'ours compiled quasi-Newton, tol 1e-12 m'),
    ):
        dk = DirectKinematics(g, method=method, tolerance=tol, check_limits=False, certify=False)
        its, us = [], []
        for p, _R, rho, start in cases:
            p0, R0 = start[:3], euler_zxz_to_matrix(*start[3:])
            samples = []
            for _ in range(repeats):
                dk.reset(p0, R0)
                t0 = time.perf_counter_ns()
                code = dk.solve_into(rho)
                samples.append(time.perf_counter_ns() - t0)
            ok = code == 0 and np.max(np.abs(dk.out_position - p)) < 5e-4
            its.append(dk.out_iterations if ok else None)
            us.append(statistics.median(samples) / 1e3)
        out['rows'].append(
            {'key': method, 'label': label, 'book_us': None, 'iterations': its, 'us': us,
             'note': 'solve_into() from Python, reset to the estimate before each'}
        )  # fmt: skip
    # The book's method 4 is the TSSM polynomial (platform simplified): ours solves the whole 6-6.
    counts, ms, found = [], [], []
    for p, R, rho, start in cases:
        r = all_assembly_modes(g, rho)
        ms.append(r.seconds * 1e3)
        counts.append(r.n_finite)
        p0, R0 = start[:3], euler_zxz_to_matrix(*start[3:])
        near = min(
            r.modes,
            key=lambda m, p0=p0, R0=R0: (
                np.max(np.abs(m.position - p0)) + 0.1 * rotation_angle_between(m.rotation, R0)
            ),
        )
        found.append(
            bool(np.max(np.abs(near.position - p)) < 1e-9)
            and rotation_angle_between(near.rotation, R) < 1e-9
        )
    out['homotopy'] = {'ms': ms, 'finite': counts, 'nearest_is_exact': found}
    return out


def format_table_4_8(t: dict) -> str:
    def cell(x, fmt):
        return f'{"-":>9s}' if x is None else f'{x:9{fmt}}'

    head = f'{"method (Merlet §4.6.3)":52s}' + ''.join(f'{"test " + str(k):>9s}' for k in range(6))
    lines = [
        'Merlet Table 4.8 as the book ran it (tests of L2763-L2777, threshold 0.01 cm on the '
        'legs; an iteration is one update X <- X + A (rho - G(X)))',
        head,
        '-' * len(head),
    ]
    book_rows = {r['key']: r for r in t['rows']}
    for key, _label in BOOK_ROWS:
        r = book_rows[key]
        lines.append(
            f'{r["label"] + ": book µs":52s}' + ''.join(cell(x, '.2f') for x in r['book_us'])
        )
        lines.append(
            f'{"    as the book ran it: updates":52s}'
            + ''.join(cell(x, 'd') for x in r['iterations'])
        )
        lines.append(
            f'{"    its time here, µs (numpy)":52s}' + ''.join(cell(x, '.0f') for x in r['us'])
        )
    lines.append(
        f'{"4 TSSM polynomial (simplified platform): book µs":52s}'
        + cell(39.9, '.1f')
        + '  (every test)'
    )
    h = t['homotopy']
    lines.append(
        f'{"    ours: all solutions of the 6-6 (homotopy), ms":52s}'
        + ''.join(cell(x, '.1f') for x in h['ms'])
    )
    lines.append(
        f'{"    finite solutions / nearest real one exact":52s}'
        + ''.join(
            f'{str(n) + ("/yes" if ok else "/NO"):>9s}'
            for n, ok in zip(h['finite'], h['nearest_is_exact'], strict=True)
        )
    )
    lines.append(
        f'{"5 interval analysis (3 points): book µs":52s}'
        + ''.join(cell(x, '.0f') for x in book.TABLE_4_9['interval'])
    )
    lines.append(f'{"    not reproduced":52s}')
    for r in t['rows'][len(BOOK_ROWS) :]:
        lines.append(
            f'{r["label"] + ": updates":52s}' + ''.join(cell(x, 'd') for x in r['iterations'])
        )
        lines.append(f'{"    µs per solve":52s}' + ''.join(cell(x, '.2f') for x in r['us']))
    lines += [
        '',
        f'Robot: {t["preset"]} (Table 5.1, "close to the INRIA left hand"; the book does not give '
        'the geometry of its §4.6.3 robot). Book times: Dell D400, 1.2 GHz (Table 4.9, '
        '"-" = no convergence); "-" here: not converged in 50 updates or diverged.',
        'The book reports no iteration counts. Methods 1-3 as stated in §4.6.3 '
        '(hexapod_kinematics.dk_reference); method 4 replaced by the complete 6-6 solver.',
    ]
    return '\n'.join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[0])
    parser.add_argument('--preset', default='inria_left_hand')
    parser.add_argument('--ticks', type=int, default=3000)
    parser.add_argument(
        '--table-4-8-only', action='store_true', help='only the Merlet Table 4.8 reproduction'
    )
    args = parser.parse_args(argv)
    if not args.table_4_8_only:
        overhead = timer_overhead_ns()
        table = rows(args.preset, n_stream=args.ticks)
        _, _, _, freq = pose_stream(load_preset(args.preset), 10)
        print(format_table(table, args.preset, overhead, freq))
        print()
    print(format_table_4_8(table_4_8()))
    return 0


if __name__ == '__main__':
    sys.exit(main())

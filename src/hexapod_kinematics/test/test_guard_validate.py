"""Validate-before-move against an independent dense brute force.

The reference below recomputes every layer from its definition with plain numpy (no guard code:
its own torsion decomposition, an exhaustive segment distance, numpy SVD/solve, the
d/dt J⁻¹ form of ρ̈, Pinocchio's closed chain for the leg forces), and the paths are small
local ``Path`` implementations (straight, general, concatenated) since the real trajectory
generator is written elsewhere.
"""

from __future__ import annotations

import dataclasses
import itertools
import math

import numpy as np
import pytest

from hexapod_kinematics.dynamics.closed_chain import ClosedChainModel
from hexapod_kinematics.geometry import LegInertia, RigidBodyInertia, load_preset
from hexapod_kinematics.guard import (
    INPUT,
    LAYERS,
    Evaluator,
    GeodesicPath,
    GuardConfig,
    validate_path,
    validate_pose,
    would_accept,
)
from hexapod_kinematics.guard import kernel as kn
from hexapod_kinematics.guard.config import LAYER_SLICES, SLOT_CHECK, SLOT_LABEL, SLOT_LAYER
from hexapod_kinematics.path import GENERAL, STRAIGHT, PathSample, PathSegment
from hexapod_kinematics.rotations import exp_so3, quaternion_to_matrix

# ----------------------------------------------------------------------------- reference


def _rodrigues(phi: np.ndarray) -> np.ndarray:
    """(N, 3, 3) rotations of rotation vectors phi (N, 3)."""
    theta = np.linalg.norm(phi, axis=1)
    K = np.zeros((phi.shape[0], 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -phi[:, 2], phi[:, 1], -phi[:, 0]
    K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = phi[:, 2], -phi[:, 1], phi[:, 0]
    small = theta < 1e-8
    a = np.where(small, 1.0, np.sin(theta) / np.where(small, 1.0, theta))
    b = np.where(small, 0.5, (1 - np.cos(theta)) / np.where(small, 1.0, theta) ** 2)
    return np.eye(3) + a[:, None, None] * K + b[:, None, None] * (K @ K)


def _torsion(Rs: np.ndarray) -> np.ndarray:
    """Torsion by explicit decomposition R = T Rz(σ), T the shortest rotation e_z → R e_z."""
    u = Rs[:, :, 2]
    k = np.cross(np.array([0.0, 0.0, 1.0]), u)
    c = u[:, 2]
    K = np.zeros_like(Rs)
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
    K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = k[:, 2], -k[:, 1], k[:, 0]
    T = np.eye(3) + K + (K @ K) / (1.0 + c)[:, None, None]
    Z = np.transpose(T, (0, 2, 1)) @ Rs
    return np.arctan2(Z[:, 1, 0], Z[:, 0, 0])


def _point_segment(x, p, d):
    dd = np.einsum('ij,ij->i', d, d)
    t = np.clip(np.einsum('ij,ij->i', x - p, d) / np.where(dd > 0, dd, 1.0), 0.0, 1.0)
    return np.linalg.norm(x - p - t[:, None] * d, axis=1)


def _segment_distance(p1, q1, p2, q2):
    """Exhaustive: the interior stationary point if inside [0, 1]², else the four end-to-segment
    distances (vectorised over rows)."""
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a = np.einsum('ij,ij->i', d1, d1)
    e = np.einsum('ij,ij->i', d2, d2)
    b = np.einsum('ij,ij->i', d1, d2)
    c = np.einsum('ij,ij->i', d1, r)
    f = np.einsum('ij,ij->i', d2, r)
    den = a * e - b * b
    ok = den > 1e-12 * a * e
    safe = np.where(ok, den, 1.0)
    s = (b * f - c * e) / safe
    t = (a * f - b * c) / safe
    inside = ok & (s >= 0) & (s <= 1) & (t >= 0) & (t <= 1)
    d_in = np.linalg.norm(r + s[:, None] * d1 - t[:, None] * d2, axis=1)
    cands = [
        _point_segment(p1, p2, d2),
        _point_segment(q1, p2, d2),
        _point_segment(p2, p1, d1),
        _point_segment(q2, p1, d1),
    ]
    out = np.minimum.reduce(cands)
    return np.where(inside, np.minimum(out, d_in), out)


def reference_margins(cfg: GuardConfig, P, Rs, Ws=None, Wds=None, rates=True) -> np.ndarray:
    """(N, K) margins of N poses, from the definitions (see the module docstring)."""
    g = cfg.geometry
    N = P.shape[0]
    m = np.full((N, kn.K), np.inf)
    A, Bp = g.base_points, g.platform_points
    b = np.einsum('nij,kj->nki', Rs, Bp)
    legs = P[:, None, :] + b - A
    rho = np.linalg.norm(legs, axis=2)
    n = legs / rho[:, :, None]
    if 'workspace' in cfg.enabled:
        w = cfg.workspace_params
        if cfg.workspace_kind == 'cylinder':
            rad = np.hypot(P[:, 0] - w[0], P[:, 1] - w[1])
            m[:, 0] = np.minimum.reduce([w[2] - rad, P[:, 2] - w[3], w[4] - P[:, 2]])
        elif cfg.workspace_kind == 'box':
            m[:, 0] = np.minimum((P - w[:3]).min(axis=1), (w[3:] - P).min(axis=1))
        m[:, 1] = cfg.tilt_max - np.arccos(np.clip(Rs[:, 2, 2], -1, 1))
        m[:, 2] = cfg.torsion_max - np.abs(_torsion(Rs))
    if 'leg_stroke' in cfg.enabled:
        m[:, 3:9] = np.minimum(rho - g.leg_length_min, g.leg_length_max - rho)
    if 'joint_angle' in cfg.enabled:
        base = np.arccos(np.clip(np.einsum('nij,ij->ni', n, cfg.base_axes), -1, 1))
        wp = np.einsum('nij,kj->nki', Rs, cfg.platform_axes)
        plat = np.arccos(np.clip(np.einsum('nij,nij->ni', -n, wp), -1, 1))
        m[:, 9:15] = cfg.base_half_angle - base
        m[:, 15:21] = cfg.platform_half_angle - plat
    if 'leg_interference' in cfg.enabled:
        for k, (i, j) in enumerate(kn.PAIRS):
            if not cfg.pair_active[k]:
                continue
            d = _segment_distance(
                np.broadcast_to(A[i], (N, 3)),
                A[i] + legs[:, i],
                np.broadcast_to(A[j], (N, 3)),
                A[j] + legs[:, j],
            )
            m[:, 21 + k] = d - cfg.leg_radius[i] - cfg.leg_radius[j]
    L = cfg.characteristic_length
    J = np.concatenate([n, np.cross(b, n)], axis=2)
    Jn = J.copy()
    Jn[:, :, 3:] /= L
    sv = np.linalg.svd(Jn, compute_uv=False)
    det = np.linalg.det(Jn)
    r = np.einsum('nij,j->ni', Rs, cfg.com)
    mg = cfg.mass * cfg.gravity
    Fext, Mext = cfg.external_wrench[:3], cfg.external_wrench[3:]
    JnT = np.transpose(Jn, (0, 2, 1))
    if 'singularity' in cfg.enabled:
        m[:, 36] = cfg.assembly_sign * np.sign(det) * sv[:, -1]
        m[:, 37] = sv[:, -1] / sv[:, 0] - cfg.conditioning_stop
        f = np.concatenate([-(mg + Fext) * np.ones((N, 3)), -(np.cross(r, mg) + Mext) / L], 1)
        tau = np.linalg.solve(JnT, f[:, :, None])[:, :, 0]
        m[:, 38:44] = cfg.leg_force_max - np.abs(tau)
    if rates and 'actuator_limits' in cfg.enabled:
        V, Om = Ws[:, :3], Ws[:, 3:]
        vB = V[:, None, :] + np.cross(Om[:, None, :], b)
        rd = np.einsum('nij,nj->ni', J, Ws)
        nd = (vB - rd[:, :, None] * n) / rho[:, :, None]
        Jd = np.concatenate([nd, np.cross(np.cross(Om[:, None, :], b), n) + np.cross(b, nd)], 2)
        rdd = np.einsum('nij,nj->ni', J, Wds) + np.einsum('nij,nj->ni', Jd, Ws)  # eq. 5.43
        m[:, 44:50] = cfg.leg_velocity_max - np.abs(rd)
        m[:, 50:56] = cfg.leg_acceleration_max - np.abs(rdd)
        # The machine's dynamics: Pinocchio's closed chain (rnea), the independent oracle.
        model = closed_chain_of(cfg)
        tau = np.empty((N, 6))
        for k in range(N):
            W = Ws[k] if cfg.dynamic_force else np.zeros(6)
            Wd = Wds[k] if cfg.dynamic_force else np.zeros(6)
            tau[k] = model.inverse_dynamics(P[k], Rs[k], W, Wd, cfg.external_wrench)
        m[:, 56:62] = cfg.leg_force_max - np.abs(tau)
    return m


def closed_chain_of(cfg: GuardConfig) -> ClosedChainModel:
    """The closed-chain model (Pinocchio) of the bodies ``cfg`` checks forces with."""
    body = [
        RigidBodyInertia(row[0], row[1:4].copy(), row[4:].reshape(3, 3).copy())
        for row in cfg.bodies
    ]
    legs = tuple(LegInertia(body[1 + 2 * i], body[2 + 2 * i]) for i in range(6))
    preset = dataclasses.replace(load_preset('inria_left_hand'), geometry=cfg.geometry)
    zero = RigidBodyInertia(0.0, np.zeros(3), np.zeros((3, 3)))
    return ClosedChainModel(preset, platform=body[0], payload=zero, legs=legs, gravity=cfg.gravity)


# ----------------------------------------------------------------------------- local paths


def _smooth(u):
    u = np.clip(u, 0.0, 1.0)
    return 3 * u**2 - 2 * u**3, 6 * u - 6 * u**2, 6 - 12 * u


class LinePath:
    """Straight segment p0 → p1 at constant R with a smoothstep time law."""

    def __init__(self, p0, p1, R, T):
        self.p0, self.p1 = np.asarray(p0, float), np.asarray(p1, float)
        self.R, self.T = np.asarray(R, float), float(T)

    duration = property(lambda self: self.T)
    segments = property(
        lambda self: [PathSegment(0.0, self.T, STRAIGHT, self.p0, self.p1, self.R)]
    )
    speed_bound = property(lambda self: (np.linalg.norm(self.p1 - self.p0) * 1.5 / self.T, 0.0))

    def many(self, ts):
        u, du, ddu = _smooth(ts / self.T)
        d = self.p1 - self.p0
        n = ts.size
        W = np.zeros((n, 6))
        Wd = np.zeros((n, 6))
        W[:, :3] = d * (du / self.T)[:, None]
        Wd[:, :3] = d * (ddu / self.T**2)[:, None]
        return self.p0 + u[:, None] * d, np.broadcast_to(self.R, (n, 3, 3)).copy(), W, Wd

    def sample(self, t):
        u = min(max(float(t) / self.T, 0.0), 1.0)
        s, ds, dds = 3 * u * u - 2 * u**3, 6 * u - 6 * u * u, 6 - 12 * u
        d = self.p1 - self.p0
        z = np.zeros(3)
        return PathSample(
            self.p0 + s * d,
            self.R.copy(),
            np.concatenate([d * (ds / self.T), z]),
            np.concatenate([d * (dds / self.T**2), z]),
        )


class GeneralPath:
    """p = p0 + s dp + A sin²(πt/T) e, R = exp(s φ) R0, s a smoothstep: a general segment with
    an exact speed bound (triangle inequality)."""

    def __init__(self, p0, R0, dp, phi, T, A=0.0, e=(0.0, 1.0, 0.0)):
        self.p0, self.R0 = np.asarray(p0, float), np.asarray(R0, float)
        self.dp, self.phi = np.asarray(dp, float), np.asarray(phi, float)
        self.T, self.A = float(T), float(A)
        self.e = np.asarray(e, float) / np.linalg.norm(e)  # unit: the speed bound needs it

    duration = property(lambda self: self.T)
    segments = property(lambda self: [PathSegment(0.0, self.T, GENERAL)])

    @property
    def speed_bound(self):
        return (
            float(np.linalg.norm(self.dp)) * 1.5 / self.T + abs(self.A) * math.pi / self.T,
            float(np.linalg.norm(self.phi)) * 1.5 / self.T,
        )

    def many(self, ts):
        T = self.T
        ts = np.clip(ts, 0.0, T)
        u, du, ddu = _smooth(ts / T)
        w = self.A * np.sin(math.pi * ts / T) ** 2
        wd = self.A * math.pi / T * np.sin(2 * math.pi * ts / T)
        wdd = 2 * self.A * (math.pi / T) ** 2 * np.cos(2 * math.pi * ts / T)
        P = self.p0 + u[:, None] * self.dp + w[:, None] * self.e
        Rs = _rodrigues(u[:, None] * self.phi) @ self.R0
        W = np.hstack(
            [self.dp * (du / T)[:, None] + wd[:, None] * self.e, self.phi * (du / T)[:, None]]
        )
        Wd = np.hstack(
            [
                self.dp * (ddu / T**2)[:, None] + wdd[:, None] * self.e,
                self.phi * (ddu / T**2)[:, None],
            ]
        )
        return P, Rs, W, Wd

    def sample(self, t):
        T = self.T
        t = min(max(float(t), 0.0), T)
        u = t / T
        s, ds, dds = 3 * u * u - 2 * u**3, 6 * u - 6 * u * u, 6 - 12 * u
        w = self.A * math.sin(math.pi * t / T) ** 2
        wd = self.A * math.pi / T * math.sin(2 * math.pi * t / T)
        wdd = 2 * self.A * (math.pi / T) ** 2 * math.cos(2 * math.pi * t / T)
        return PathSample(
            self.p0 + s * self.dp + w * self.e,
            exp_so3(s * self.phi) @ self.R0,
            np.concatenate([self.dp * (ds / T) + wd * self.e, self.phi * (ds / T)]),
            np.concatenate([self.dp * (dds / T**2) + wdd * self.e, self.phi * (dds / T**2)]),
        )


class ConcatPath:
    """Pieces played one after another (each must start where the previous one ends)."""

    def __init__(self, pieces):
        self.pieces = pieces
        self.starts = np.cumsum([0.0] + [p.duration for p in pieces])

    duration = property(lambda self: float(self.starts[-1]))

    @property
    def segments(self):
        out = []
        for t0, piece in zip(self.starts, self.pieces, strict=False):
            for s in piece.segments:
                out.append(
                    PathSegment(
                        t0 + s.t_start, t0 + s.t_end, s.kind, s.p_start, s.p_end, s.rotation
                    )
                )
        return out

    @property
    def speed_bound(self):
        b = np.array([p.speed_bound for p in self.pieces])
        return float(b[:, 0].max()), float(b[:, 1].max())

    def many(self, ts):
        k = np.clip(np.searchsorted(self.starts, ts, side='right') - 1, 0, len(self.pieces) - 1)
        out = [
            np.empty((ts.size, 3)),
            np.empty((ts.size, 3, 3)),
            np.empty((ts.size, 6)),
            np.empty((ts.size, 6)),
        ]
        for i, piece in enumerate(self.pieces):
            sel = k == i
            if np.any(sel):
                for o, v in zip(out, piece.many(ts[sel] - self.starts[i]), strict=True):
                    o[sel] = v
        return tuple(out)

    def sample(self, t):
        k = int(
            np.clip(np.searchsorted(self.starts, t, side='right') - 1, 0, len(self.pieces) - 1)
        )
        return self.pieces[k].sample(t - self.starts[k])


class GeodesicDense:
    """Dense sampling of ``GeodesicPath`` (the geometric move ``would_accept`` verifies)."""

    def __init__(self, p0, R0, p1, R1):
        self.path = GeodesicPath(p0, R0, p1, R1)

    def many(self, ts):
        s = [self.path.sample(t) for t in ts]
        return (
            np.array([x.position for x in s]),
            np.array([x.rotation for x in s]),
            np.zeros((ts.size, 6)),
            np.zeros((ts.size, 6)),
        )


# ----------------------------------------------------------------------------- configurations


@pytest.fixture(scope='module')
def presets():
    return load_preset('inria_left_hand'), load_preset('pi_h811')


@pytest.fixture(scope='module')
def configs(presets):
    left, pi = presets
    wide_geometry = left.geometry.with_limits([0.35] * 6, [0.75] * 6)
    wide = GuardConfig.build(
        wide_geometry,
        workspace={},
        base_half_angle=math.radians(40),
        platform_half_angle=math.radians(40),
        leg_radius=0.02,
        leg_force_max=left.limits['leg_force_max'],
        leg_velocity_max=left.limits['leg_velocity_max'],
        leg_acceleration_max=left.limits['leg_acceleration_max'],
        mass=5.0,
        com=(0.0, 0.0, 0.02),
        inertia=(0.05, 0.05, 0.08),
        gravity=left.gravity,
        external_wrench=(0.0, 0.0, -30.0, 0.0, 0.0, 0.0),
    )
    fat_legs = GuardConfig.build(
        wide_geometry,
        workspace={'tilt_max': math.radians(35)},
        leg_radius=0.028,  # clearance 56 mm against 60 mm between adjacent anchors
        leg_force_max=left.limits['leg_force_max'],
        mass=1.0,
        gravity=left.gravity,
    )
    return {
        'left_hand': GuardConfig.from_preset(left),
        'wide': wide,
        'pi_h811': GuardConfig.from_preset(pi),
        'fat_legs': fat_legs,
    }


def test_kernel_matches_the_reference_at_random_poses(configs):
    rng = np.random.default_rng(1)
    for cfg in configs.values():
        h = cfg.geometry.home_position
        scale = float(np.mean(cfg.geometry.stroke))
        N = 400
        P = h + rng.uniform(-1, 1, (N, 3)) * scale
        Rs = _rodrigues(rng.normal(size=(N, 3)) * 0.4)
        Ws = rng.normal(size=(N, 6)) * 0.1
        Wds = rng.normal(size=(N, 6)) * 2.0
        M, _, status = Evaluator(cfg).check_batch(P, Rs, Ws, Wds)
        assert np.all(status == 0)
        ref = reference_margins(cfg, P, Rs, Ws, Wds)
        finite = np.isfinite(ref)
        np.testing.assert_array_equal(np.isfinite(M), finite)
        np.testing.assert_allclose(M[finite], ref[finite], rtol=1e-7, atol=2e-7)


# ----------------------------------------------------------------------------- property test


def _dense(path, n):
    ts = np.linspace(0.0, path.duration, n)
    return (ts, *path.many(ts))


def _truth(cfg, ts, P, Rs, W, Wd, rates, delta=0.02, sampled_slack=0.01):
    """Ground truth from dense samples: ('safe'|'unsafe'|'gray', first time, layers there)."""
    M = reference_margins(cfg, P, Rs, W, Wd, rates=rates)
    norm = (M - cfg.stop_band) / cfg.slot_scale
    sampled = np.zeros(kn.K, bool)
    sampled[kn.I_VELOCITY :] = True
    # Actuator slots are only checked at the validator's samples: "clearly unsafe" there means
    # violated by more than sampled_slack of the limit.
    violated = (norm < 0) & ~sampled | (norm < -sampled_slack) & sampled
    rows = np.nonzero(violated.any(axis=1))[0]
    if rows.size:
        j = rows[0]
        dt = ts[1] - ts[0] if ts.size > 1 else 0.0
        window = (ts >= ts[j] - 2 * dt - 2e-3) & (ts <= ts[j] + 2 * dt + 2e-3)
        near = (M[window] < cfg.stop_band).any(axis=0)
        layers = {LAYERS[SLOT_LAYER[k]] for k in np.nonzero(near)[0]}
        return 'unsafe', float(ts[j]), layers, M
    if np.all(norm >= delta):
        return 'safe', None, set(), M
    return 'gray', None, set(), M


def _random_rotation(rng, max_angle):
    axis = rng.normal(size=3)
    axis /= np.linalg.norm(axis)
    return exp_so3(axis * rng.uniform(0, max_angle))


class _RaisingPath(LinePath):
    def sample(self, t):
        if t > 0.5 * self.T:
            raise RuntimeError('planner lost its state')
        return super().sample(t)


class _LyingPath(GeneralPath):
    @property
    def speed_bound(self):
        v, w = super().speed_bound
        return 0.5 * v, 0.5 * w


class _Broken:
    def __init__(self, **kw):
        self.__dict__.update(kw)


def _malformed(rng, cfg):
    """A malformed command: (request, kwargs)."""
    h = cfg.geometry.home_position
    eye = np.eye(3)
    good = LinePath(h, h + np.array([0.001, 0, 0]), eye, 1.0)
    choice = rng.integers(0, 16)
    if choice == 0:
        return (np.array([np.nan, 0, h[2]]), [0, 0, 0, 1]), {}
    if choice == 1:
        return (h, [0.1, 0.0, 0.0, 1.2]), {}  # non-unit quaternion
    if choice == 2:
        return (h, [0.0, 0.0, np.inf, 1.0]), {}
    if choice == 3:
        return (h[:2], [0, 0, 0, 1]), {}  # wrong size
    if choice == 4:
        p = LinePath(h, h + np.array([0.001, 0, 0]), eye, 1.0)
        p.T = float(rng.choice([np.nan, -1.0, np.inf, 1e9]))
        return p, {}
    if choice == 5:
        return _Broken(
            duration=1.0,
            segments=[PathSegment(0.0, 0.4, GENERAL), PathSegment(0.5, 1.0, GENERAL)],
            speed_bound=(0.1, 0.1),
            sample=good.sample,
        ), {}
    if choice == 6:
        return _Broken(duration=1.0, segments=[], speed_bound=(0.1, 0.1), sample=good.sample), {}
    if choice == 7:
        return _Broken(
            duration=1.0, segments=good.segments, speed_bound=(np.nan, 0.1), sample=good.sample
        ), {}
    if choice == 8:
        return _RaisingPath(h, h + np.array([0.001, 0, 0]), eye, 1.0), {}
    if choice == 9:
        return _LyingPath(h, eye, [0.01, 0, 0], [0, 0, 0.2], 0.5), {}
    if choice == 10:
        return _Broken(
            duration=1.0,
            segments=good.segments,
            speed_bound=good.speed_bound,
            sample=lambda t: PathSample(h, eye * 1.1, np.zeros(6), np.zeros(6)),
        ), {}
    if choice == 11:
        return _Broken(
            duration=1.0,
            segments=good.segments,
            speed_bound=good.speed_bound,
            sample=lambda t: PathSample(
                h + np.array([0, 0, np.nan]), eye, np.zeros(6), np.zeros(6)
            ),
        ), {}
    if choice == 12:
        return good, {'current_pose': (h + np.array([0.01, 0, 0]), [0, 0, 0, 1])}  # wrong start
    if choice == 13:
        return (h, [0, 0, 0, 1]), {'frame_id': 'world'}  # wrong frame
    if choice == 14:
        return _Broken(
            duration=1.0,
            segments=good.segments,
            speed_bound=good.speed_bound,
            sample=lambda t: PathSample(h, eye, np.array([0, 0, np.nan, 0, 0, 0]), np.zeros(6)),
        ), {}
    return _Broken(duration='soon', segments=None, speed_bound=None, sample=None), {}


@dataclasses.dataclass
class Command:
    request: object
    kwargs: dict
    dense: object = None  # something with .many(ts) over [0, duration], or None (one pose)
    duration: float = 1.0
    rates: bool = False
    malformed: bool = False


def _command(rng, cfg) -> Command:
    h = cfg.geometry.home_position
    s = float(np.mean(cfg.geometry.stroke))
    family = rng.choice(
        ['pose', 'geodesic', 'line', 'general', 'concat', 'spin', 'bad'],
        p=[0.15, 0.12, 0.17, 0.16, 0.08, 0.20, 0.12],
    )
    spread = float(rng.choice([0.15, 0.3, 0.7, 1.2]))
    angle = float(rng.choice([0.2, 0.6, 1.4]))
    if family == 'bad':
        request, kwargs = _malformed(rng, cfg)
        return Command(request, kwargs, malformed=True)
    if family == 'pose':
        p = h + rng.uniform(-1, 1, 3) * s * spread
        return Command((p, _random_rotation(rng, angle)), {})
    if family == 'geodesic':
        p1 = h + rng.uniform(-1, 1, 3) * s * spread
        R1 = _random_rotation(rng, angle)
        return Command(
            (p1, R1), {'current_pose': (h, np.eye(3))}, GeodesicDense(h, np.eye(3), p1, R1)
        )
    T = float(rng.choice([0.3, 0.8, 1.5, 3.0]))
    R0 = _random_rotation(rng, 0.3 * angle)
    p0 = h + rng.uniform(-1, 1, 3) * s * 0.2
    if family == 'spin':
        # About the platform normal: the Table 5.1 geometry is singular at ψ = ±90° at every
        # height (a Fichter-like configuration) and its legs cross beyond about 110°.
        psi = float(rng.uniform(0.5, 2.6)) * float(rng.choice([-1, 1]))
        tilt = rng.normal(size=3) * 0.05
        path = GeneralPath(
            p0, np.eye(3), rng.uniform(-1, 1, 3) * s * 0.3, tilt + np.array([0, 0, psi]), T
        )
        return Command(path, {}, path, path.duration, rates=True)
    if family == 'line':
        path = LinePath(p0, p0 + rng.uniform(-1, 1, 3) * s * spread, R0, T)
    elif family == 'general':
        path = GeneralPath(
            p0,
            R0,
            rng.uniform(-1, 1, 3) * s * spread,
            rng.normal(size=3) * angle * 0.6,
            T,
            A=float(rng.uniform(0, s * 0.2)),
            e=rng.normal(size=3) / math.sqrt(3),
        )
    else:
        d1 = rng.uniform(-1, 1, 3) * s * spread * 0.5
        line = LinePath(p0, p0 + d1, R0, T)
        path = ConcatPath(
            [
                line,
                GeneralPath(
                    p0 + d1,
                    R0,
                    rng.uniform(-1, 1, 3) * s * spread * 0.5,
                    rng.normal(size=3) * angle * 0.5,
                    T,
                ),
            ]
        )
    return Command(path, {}, path, path.duration, rates=True)


def test_property_every_unsafe_command_is_rejected_and_every_safe_one_accepted(configs):
    """≥ 1,000 seeded random commands over three configurations: targets and short paths,
    reachable and not, through singularities, beyond joint cones, with interfering legs, and
    malformed (NaN/Inf, non-unit quaternions, absurd times, lying speed bounds, raising samples).

    Ground truth: the reference above on 601 (path) or 301 (geodesic move) dense samples.
    Safe (every slot ≥ 2 % of its scale inside) ⇒ accepted. Unsafe ⇒ rejected, naming a layer
    the brute force sees violated near its first violation, no later than it. Any 'certain'
    violation must be real at the reported pose; any acceptance must keep every geometric slot
    inside on the dense samples. Malformed ⇒ rejected with layer 'input'. No exception escapes.
    """
    rng = np.random.default_rng(20240501)
    counts = {'safe': 0, 'unsafe': 0, 'gray': 0, 'input': 0}
    layers_seen: dict[str, int] = {}
    names = list(configs)
    evaluators = {k: Evaluator(c) for k, c in configs.items()}
    n_commands = 1050
    for trial in range(n_commands):
        name = names[trial % len(names)]
        cfg, ev = configs[name], evaluators[name]
        cmd = _command(rng, cfg)
        result = would_accept(cfg, cmd.request, evaluator=ev, **cmd.kwargs)  # never raises
        tag = f'trial {trial} ({name}, {type(cmd.request).__name__})'
        if cmd.malformed:
            assert not result.accepted, f'{tag}: malformed command accepted'
            assert result.layer == INPUT, f'{tag}: {result.describe()}'
            counts['input'] += 1
            continue
        if cmd.dense is None:
            p, R = cmd.request
            ts = np.zeros(1)
            sampled = (np.array([p]), np.array([R]), np.zeros((1, 6)), np.zeros((1, 6)))
        else:
            ts = np.linspace(0.0, cmd.duration, 601 if cmd.rates else 301)
            sampled = cmd.dense.many(ts)
        truth, t_bad, lay, ref = _truth(cfg, ts, *sampled, rates=cmd.rates)
        counts[truth] += 1
        step = ts[1] - ts[0] if ts.size > 1 else 0.0
        if truth == 'safe':
            assert result.accepted, f'{tag}: safe command rejected: {result.describe()}'
        elif truth == 'unsafe':
            assert not result.accepted, f'{tag}: unsafe command accepted ({lay} at {t_bad})'
            v = result.violation
            assert v.layer in lay, f'{tag}: named {v.layer}, brute force saw {lay}'
            assert v.time <= t_bad + 2 * step + 2e-3, f'{tag}: at {v.time}, truth {t_bad}'
            layers_seen[v.layer] = layers_seen.get(v.layer, 0) + 1
        if result.accepted:
            geo = ref[:, : kn.I_VELOCITY]
            assert np.all(geo >= cfg.stop_band[: kn.I_VELOCITY] - 1e-9), f'{tag}: accepted unsafe'
        elif result.violation.certain:
            v = result.violation
            k = _slot_of(v)
            R = quaternion_to_matrix(v.quaternion)
            W = Wd = np.zeros((1, 6))
            if cmd.rates:
                _, _, W, Wd = cmd.dense.many(np.array([v.time]))
            at = reference_margins(cfg, v.position[None], R[None], W, Wd, rates=cmd.rates)[0]
            assert at[k] < cfg.stop_band[k] + 1e-7, f'{tag}: reported violation not real: {v}'
    assert sum(counts.values()) == n_commands
    print(f'property test: {counts}; first layers named for unsafe commands: {layers_seen}')
    # The sample must exercise every class and most layers, or the test proves little.
    assert counts['safe'] > 150 and counts['unsafe'] > 150 and counts['input'] > 80, counts
    assert len(layers_seen) == 6 and min(layers_seen.values()) >= 10, layers_seen


def _slot_of(v):
    sl = LAYER_SLICES[v.layer]
    for k in range(sl.start, sl.stop):
        if SLOT_CHECK[k] == v.check and SLOT_LABEL[k] == v.label:
            return k
    raise AssertionError(v)


# ----------------------------------------------------------------------------- specific cases


def test_straight_segment_is_exact_and_the_violation_is_located(configs):
    cfg = configs['left_hand'].replace(time_tolerance=1e-4)
    h = cfg.geometry.home_position
    path = LinePath(
        h, h + np.array([0.0, 0.0, 0.04]), np.eye(3), 1.0
    )  # z_max = 0.565 at z(t) = 0.565
    res = validate_path(cfg, path)
    assert not res.accepted and res.layer == 'workspace'
    # Analytic crossing: 0.533 + 0.04 s(t) = 0.565 with s the smoothstep.
    from scipy.optimize import brentq

    t_cross = brentq(lambda t: 0.533 + 0.04 * _smooth(t)[0] - 0.565, 0, 1)
    assert t_cross - 2e-4 <= res.violation.time <= t_cross + 2e-4
    assert res.layers[LAYERS.index('leg_stroke')].guarantee.startswith('exact')
    np.testing.assert_allclose(res.violation.position[2], 0.565, atol=2e-5)
    assert 'rejected: layer workspace (position) at t=' in res.describe()


def test_accepted_path_reports_min_margins_and_guarantees(configs):
    cfg = configs['left_hand']
    h = cfg.geometry.home_position
    res = validate_path(cfg, GeneralPath(h, np.eye(3), [0.01, 0, 0], [0, 0, 0.5], 1.0, A=0.005))
    assert res.accepted, res.describe()
    assert [s.name for s in res.layers] == list(LAYERS)
    for s in res.layers:
        assert s.min_margin > 0
        if s.lower_bound is not None:
            # A certified lower bound never exceeds the sampled minimum of its own slot.
            assert s.lower_bound <= s.min_margin + 1e-12 or s.lower_bound_label != s.label
    acts = res.layers[LAYERS.index('actuator_limits')]
    assert acts.guarantee.startswith('sampled only')
    keys = dict(res.as_key_values())
    assert keys['verdict'] == 'accepted' and 'certified' in keys['leg_interference']


def test_speed_bound_that_lies_is_rejected_as_input(configs):
    cfg = configs['left_hand']
    h = cfg.geometry.home_position
    res = validate_path(cfg, _LyingPath(h, np.eye(3), [0.01, 0, 0], [0, 0, 0.2], 0.5))
    assert res.layer == INPUT and 'speed_bound is not a bound' in res.violation.detail


def test_straight_declaration_that_is_false_is_verified_as_general(configs):
    cfg = configs['left_hand']
    h = cfg.geometry.home_position

    class Curved(GeneralPath):
        segments = property(
            lambda self: [PathSegment(0.0, self.T, STRAIGHT, self.p0, self.p0 + self.dp, self.R0)]
        )

    res = validate_path(cfg, Curved(h, np.eye(3), [0.01, 0, 0], [0, 0, 0], 1.0, A=0.004))
    assert res.accepted
    assert any('verified as a general segment' in n for n in res.notes)


@pytest.mark.parametrize(
    ('request_', 'match'),
    [
        (([np.nan, 0, 0.53], [0, 0, 0, 1]), 'NaN'),
        (([0, 0, 0.53], [0, 0, 0.5, 1.0]), 'not unit'),
        (([0, 0, 0.53], np.eye(3) * 2), 'not orthonormal'),
        (([0, 0], [0, 0, 0, 1]), 'shape'),
    ],
    ids=['nan', 'non-unit-quaternion', 'not-a-rotation', 'wrong-size'],
)
def test_bad_targets_are_rejected_with_a_reason(configs, request_, match):
    res = would_accept(configs['left_hand'], request_)
    assert not res.accepted and res.layer == INPUT
    assert match in res.describe()
    assert res.bitmask == 64


def test_would_accept_has_no_side_effects_and_agrees_with_validate_pose(configs):
    cfg = configs['left_hand']
    ev = Evaluator(cfg)
    h = cfg.geometry.home_position
    before = ev.check(h, np.eye(3)).margins.copy()
    target = (h + np.array([0.0, 0.0, 0.04]), [0.0, 0.0, 0.0, 1.0])
    a = would_accept(cfg, target, evaluator=ev)
    b = validate_pose(cfg, *target)
    assert a.accepted == b.accepted is False and a.layer == b.layer == 'workspace'
    c = would_accept(cfg, target, current_pose=(h, [0, 0, 0, 1]), evaluator=ev)
    assert not c.accepted and c.layer == 'workspace' and 0 < c.violation.time < 1
    np.testing.assert_array_equal(ev.check(h, np.eye(3)).margins, before)
    ok = would_accept(
        cfg, (h + np.array([0.01, 0, 0.01]), [0, 0, 0, 1]), current_pose=(h, np.eye(3))
    )
    assert ok.accepted, ok.describe()


def test_zero_duration_path_is_a_pose_check(configs):
    cfg = configs['left_hand']
    h = cfg.geometry.home_position
    res = validate_path(cfg, LinePath(h, h, np.eye(3), 1e-12))
    assert res.accepted


def test_uncertifiable_graze_is_rejected_conservatively(configs):
    """A path that touches the limit to within 1e-9 m cannot be certified at min_dt: rejected,
    flagged as not certain, at the right place."""
    cfg = configs['left_hand'].replace(min_dt=1e-4)
    h = cfg.geometry.home_position
    zmax = cfg.workspace_params[4]
    d = zmax - h[2] - 1e-9

    class UpDown(GeneralPath):
        def many(self, ts):
            P, Rs, W, Wd = super().many(ts)
            return P, Rs, W, Wd

    path = UpDown(h, np.eye(3), [0, 0, 0], [0, 0, 0], 1.0, A=d, e=(0, 0, 1))
    res = validate_path(cfg, path)
    assert not res.accepted and res.layer == 'workspace'
    assert not res.violation.certain
    assert abs(res.violation.time - 0.5) < 0.05


def test_nan_twist_is_rejected_even_without_rate_checks(configs):
    cfg = configs['left_hand']
    h = cfg.geometry.home_position
    good = LinePath(h, h + np.array([0.001, 0, 0]), np.eye(3), 1.0)
    bad = _Broken(
        duration=1.0,
        segments=good.segments,
        speed_bound=good.speed_bound,
        sample=lambda t: PathSample(h, np.eye(3), np.full(6, np.nan), np.zeros(6)),
    )
    res = validate_path(cfg, bad, check_rates=False)
    assert res.layer == INPUT and 'NaN' in res.violation.detail


def test_wrong_frame_is_rejected(configs):
    cfg = configs['left_hand']
    res = would_accept(cfg, (cfg.geometry.home_position, [0, 0, 0, 1]), frame_id='world')
    assert res.layer == INPUT and "frame_id 'world'" in res.describe()
    ok = would_accept(cfg, (cfg.geometry.home_position, [0, 0, 0, 1]), frame_id='hexapod_base')
    assert ok.accepted


# ----------------------------------------------------------------------------- assembly modes


def test_validation_reports_the_assembly_mode_separation_and_it_is_sound(configs):
    """Every verdict carries the certified separation from the other assembly modes (reported,
    never a reason to reject); with mode_distance the true distance by homotopy, which the
    certified bound never exceeds."""
    cfg = configs['left_hand']
    h = cfg.geometry.home_position
    path = GeneralPath(h, np.eye(3), [0.01, 0, 0], [0, 0, 0.5], 1.0, A=0.005)
    res = validate_path(cfg, path, mode_distance=True)
    assert res.accepted
    m = res.assembly_mode
    assert 0.0 < m.certified < 1e-2 and 0.0 <= m.time <= 1.0
    np.testing.assert_allclose(np.linalg.norm(m.quaternion), 1.0)
    times = [t for t, _ in m.nearest]
    assert times[0] == 0.0 and times[-1] == 1.0
    for _, d in m.nearest:
        assert m.certified < d < 10.0
    keys = dict(res.as_key_values())
    assert keys['assembly_mode_separation'].startswith('sampled; certified >= ')
    assert 'nearest other real mode (homotopy)' in keys['assembly_mode_separation']
    assert 'assembly-mode separation >=' in res.describe()
    # the default is the cheap bound only, and the same bound
    fast = validate_path(cfg, path)
    assert fast.assembly_mode.nearest == () and fast.assembly_mode.certified == m.certified


def test_assembly_mode_margin_falls_toward_a_singular_pose(configs):
    """The left hand is singular at a torsion of -90 deg (two modes meet there): the certified
    separation falls as the pose turns toward it and is 0 at it; the pose is rejected by the
    other layers, not by this margin."""
    cfg = configs['left_hand']
    h = cfg.geometry.home_position
    bounds = []
    for deg in (0.0, -45.0, -80.0, -89.0, -90.0):
        R = exp_so3(np.array([0.0, 0.0, math.radians(deg)]))
        res = validate_pose(cfg, h, R)
        bounds.append(res.assembly_mode.certified)
    assert all(a > b for a, b in itertools.pairwise(bounds))
    assert bounds[-1] < 1e-6 * bounds[0]
    assert validate_pose(cfg, h, np.eye(3)).accepted


def test_rejected_input_has_no_assembly_mode_margin(configs):
    res = validate_pose(configs['left_hand'], np.array([np.nan, 0, 0.5]), np.eye(3))
    assert res.layer == INPUT and res.assembly_mode is None
    assert 'assembly_mode_separation' not in dict(res.as_key_values())

"""The Lipschitz bounds behind validate_path and the runtime brake hold numerically.

``kernel.change_bound`` bounds how much each margin can change along any motion in which C travels
dp metres and the platform turns dw radians (derivations: ``guard/layers.py`` docstring). Checked
here on exact screw motions (constant base-frame twist: path length v·h, angle ω·h), on short and
long steps, and as interval lower bounds along smooth general paths.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from hexapod_kinematics.geometry import load_preset
from hexapod_kinematics.guard import Evaluator, GuardConfig
from hexapod_kinematics.guard import kernel as kn
from hexapod_kinematics.rotations import exp_so3, matrix_to_quaternion

GEOMETRIC = slice(0, kn.I_VELOCITY)


@pytest.fixture(scope='module')
def configs():
    left = load_preset('inria_left_hand')
    wide = left.geometry.with_limits([0.3] * 6, [0.8] * 6)
    return {
        'left_hand': GuardConfig.from_preset(left),
        'wide_heavy': GuardConfig.build(
            wide,
            workspace={'position_radius': 0.2, 'tilt_max': 1.0, 'torsion_max': 1.2},
            base_half_angle=0.9,
            platform_half_angle=0.9,
            leg_radius=0.02,
            leg_force_max=500.0,
            mass=8.0,
            com=(0.01, -0.02, 0.05),
            gravity=left.gravity,
            external_wrench=(5.0, -3.0, -40.0, 0.5, 0.2, -0.1),
        ),
        'pi_h811': GuardConfig.from_preset(load_preset('pi_h811')),
    }


def _change(cfg, dp, dw, aux):
    out = np.empty(kn.K)
    kn.change_bound(
        cfg.cf,
        cfg.enabled_bits,
        dp,
        dw,
        aux[kn.X_RHO : kn.X_RHO + 6].copy(),
        aux[kn.X_TILT],
        aux[kn.X_SIGMA_MIN],
        1.0,
        out,
    )
    return out


@pytest.mark.parametrize('name', ['left_hand', 'wide_heavy', 'pi_h811'])
@pytest.mark.parametrize('h', [1e-4, 2e-2], ids=['short', 'long'])
def test_margins_change_no_faster_than_the_bound(configs, name, h):
    cfg = configs[name]
    ev = Evaluator(cfg)
    rng = np.random.default_rng(7)
    home = cfg.geometry.home_position
    scale = float(np.mean(cfg.geometry.stroke))
    worst = np.zeros(kn.K)
    checked = 0
    for _ in range(1500):
        p = home + rng.uniform(-1, 1, 3) * scale * 0.4
        R = exp_so3(rng.normal(size=3) * 0.3)
        V = rng.normal(size=3)
        V *= rng.uniform(0, 0.1) / np.linalg.norm(V)
        Om = rng.normal(size=3)
        Om *= rng.uniform(0, 1.0) / np.linalg.norm(Om)
        r0 = ev.check(p, R)
        if not np.all(r0.margins[GEOMETRIC] > -np.inf) or r0.aux[kn.X_SIGMA_MIN] < 1e-3:
            continue
        r1 = ev.check(p + V * h, exp_so3(Om * h) @ R)
        bound = _change(cfg, np.linalg.norm(V) * h, np.linalg.norm(Om) * h, r0.aux)
        with np.errstate(invalid='ignore'):
            dm = np.abs(r1.margins - r0.margins)  # inf − inf on disabled slots
        ok = np.isfinite(r0.margins) & np.isfinite(bound) & (np.arange(kn.K) < kn.I_VELOCITY)
        assert np.all(dm[ok] <= bound[ok] * (1 + 1e-6) + 1e-13), (
            np.nonzero(dm[ok] > bound[ok] * (1 + 1e-6) + 1e-13),
            dm[ok],
            bound[ok],
        )
        with np.errstate(divide='ignore', invalid='ignore'):
            worst = np.maximum(worst, np.where(ok & (bound > 0), dm / bound, 0.0))
        checked += 1
    assert checked > 1000
    groups = {
        'ws': slice(0, 3),
        'stroke': slice(3, 9),
        'joint': slice(9, 21),
        'pair': slice(21, 36),
        'sigma': slice(36, 37),
        'cond': slice(37, 38),
        'static': slice(38, 44),
    }
    print(name, h, {k: round(float(worst[v].max()), 3) for k, v in groups.items()})
    # The bounds are not vacuous: the exact ones are nearly attained somewhere.
    assert worst[kn.I_STROKE : kn.I_BASE_JOINT].max() > 0.8
    assert worst[kn.I_TILT] > 0.8 or name == 'pi_h811'


def test_torsion_rate_formula_and_bound():
    """σ = 2 atan2(q_z, q_w): σ̇ = Ω_z + [Ω_x (wy + zx) + Ω_y (zy − wx)]/(z² + w²) and
    |σ̇| ≤ ‖Ω‖ / cos(θ/2) (layers.py); the bound is attained for Ω along the worst direction."""
    rng = np.random.default_rng(8)
    attained = 0.0
    for _ in range(500):
        R = exp_so3(rng.normal(size=3) * 1.0)
        Om = rng.normal(size=3)
        h = 1e-7
        x, y, z, w = matrix_to_quaternion(R)
        pred = Om[2] + (Om[0] * (w * y + z * x) + Om[1] * (z * y - w * x)) / (z * z + w * w)

        def torsion(M):
            return math.atan2(M[1, 0] - M[0, 1], M[0, 0] + M[1, 1])

        fd = (torsion(exp_so3(Om * h) @ R) - torsion(exp_so3(-Om * h) @ R)) / (2 * h)
        np.testing.assert_allclose(fd, pred, rtol=1e-5, atol=1e-6)
        tilt = math.acos(max(-1.0, min(1.0, R[2, 2])))
        bound = np.linalg.norm(Om) / math.cos(tilt / 2)
        assert abs(pred) <= bound * (1 + 1e-9)
        attained = max(attained, abs(pred) / bound)
    assert attained > 0.9


def _path(p0, dp, phi, wobble, T):
    """A smooth general motion and its true speed bound (triangle inequality)."""

    def at(t):
        u = np.clip(t / T, 0, 1)
        s = 3 * u**2 - 2 * u**3
        return (
            p0 + s[:, None] * dp + (wobble * np.sin(2 * np.pi * u))[:, None] * [0, 1, 0],
            np.array([exp_so3(x * phi) for x in s]),
        )

    v_bar = 1.5 * np.linalg.norm(dp) / T + 2 * np.pi * abs(wobble) / T
    w_bar = 1.5 * np.linalg.norm(phi) / T
    return at, v_bar, w_bar


def test_interval_lower_bounds_hold_along_general_paths(configs):
    """The validation bound min m ≥ (m_k + m_k+1 − L Δt)/2 on every interval of a coarse grid,
    against 200 dense samples per interval."""
    rng = np.random.default_rng(9)
    for cfg in configs.values():
        ev = Evaluator(cfg)
        home = cfg.geometry.home_position
        scale = float(np.mean(cfg.geometry.stroke))
        for _ in range(15):
            at, v_bar, w_bar = _path(
                home + rng.uniform(-1, 1, 3) * scale * 0.2,
                rng.uniform(-1, 1, 3) * scale * 0.5,
                rng.normal(size=3) * 0.3,
                rng.uniform(0, scale * 0.1),
                1.0,
            )
            T = np.linspace(0.0, 1.0, 21)
            P, Rs = at(T)
            M, AUX, _ = ev.check_batch(P, Rs, want_rates=False)
            LB = np.empty((T.size - 1, kn.K))
            kn.interval_lower_bounds(
                cfg.cf, cfg.enabled_bits, v_bar, w_bar, T, M, AUX, LB, np.empty(6 + kn.K)
            )
            td = np.linspace(0.0, 1.0, 20 * 200 + 1)
            Pd, Rd = at(td)
            Md, _, _ = ev.check_batch(Pd, Rd, want_rates=False)
            for j in range(T.size - 1):
                rows = (td >= T[j]) & (td <= T[j + 1])
                dense_min = Md[rows][:, GEOMETRIC].min(axis=0)
                lb = LB[j, GEOMETRIC]
                ok = np.isfinite(lb)
                assert np.all(dense_min[ok] >= lb[ok] - 1e-12), np.nonzero(dense_min < lb)

"""Straight-segment verification (Merlet §7.7.1, digest seed-ch5-7 §5.1) and segment distances."""

from __future__ import annotations

import math

import numpy as np
import pytest

from hexapod_kinematics.geometry import load_preset
from hexapod_kinematics.guard import Evaluator, GuardConfig, analyse_straight_segment
from hexapod_kinematics.guard import kernel as kn
from hexapod_kinematics.guard import segment as sg
from hexapod_kinematics.inverse_kinematics import leg_lengths_batch
from hexapod_kinematics.rotations import exp_so3

LAM = np.linspace(0.0, 1.0, 20001)


@pytest.fixture(scope='module')
def left():
    return load_preset('inria_left_hand')


def _random_segment(rng, h, spread):
    R = exp_so3(rng.normal(size=3) * 0.3)
    M1 = h + rng.uniform(-1, 1, 3) * spread
    M2 = h + rng.uniform(-1, 1, 3) * spread
    return M1, M2, R


def _dense_lengths(geometry, M1, M2, R):
    P = M1 + LAM[:, None] * (M2 - M1)
    return leg_lengths_batch(geometry, P, np.broadcast_to(R, (LAM.size, 3, 3)))


def _in_intervals(lam, intervals):
    out = np.zeros(lam.size, bool)
    for lo, hi in intervals:
        out |= (lam >= lo) & (lam <= hi)
    return out


def test_eq_7_11_quadratic_matches_the_leg_lengths(left):
    """ρ²(λ) = aλ² + bλ + c (Merlet eq. 7.11, seed L4719); a > 0, c > 0, a + b + c > 0 (L4725)."""
    rng = np.random.default_rng(11)
    g = left.geometry
    for _ in range(50):
        M1, M2, R = _random_segment(rng, g.home_position, 0.05)
        a, b, c = sg.stroke_quadratics(g, M1, M2, R)
        rho = _dense_lengths(g, M1, M2, R)
        np.testing.assert_allclose(
            a * LAM[:, None] ** 2 + b * LAM[:, None] + c, rho**2, rtol=1e-12
        )
        assert np.all(a > 0) and np.all(c > 0) and np.all(a + b + c > 0)


def test_eq_7_10_needs_AO_not_OA(left):
    """Eq. 7.10 as printed ends with 2 OA·CB; the correct term is 2 AO·CB (digest §8 item 17,
    seed L4715). Only the corrected form gives ρ² at a pose."""
    g = left.geometry
    OC = np.array([0.01, -0.02, 0.54])
    R = exp_so3(np.array([0.1, 0.2, 0.3]))
    CB = g.platform_points @ R.T
    AO = -g.base_points
    rho2 = np.sum((AO + OC + CB) ** 2, axis=1)

    def eq_7_10(last):
        return (
            np.sum(AO**2, 1)
            + OC @ OC
            + np.sum(CB**2, 1)
            + 2 * (AO + CB) @ OC
            + 2 * np.sum(last * CB, 1)
        )

    np.testing.assert_allclose(eq_7_10(AO), rho2, rtol=1e-12)
    assert np.max(np.abs(eq_7_10(-AO) - rho2)) > 1e-3


def test_exact_lambda_intervals_agree_with_dense_sampling(left):
    """Eq. 7.12/7.13 (seed L4727-4737): the too-long and too-short λ-intervals are exactly where
    dense sampling finds ρ > ρ_max or ρ < ρ_min."""
    rng = np.random.default_rng(12)
    g = left.geometry
    hits = 0
    for _ in range(120):
        M1, M2, R = _random_segment(rng, g.home_position, 0.06)
        a, b, c = sg.stroke_quadratics(g, M1, M2, R)
        rho = _dense_lengths(g, M1, M2, R)
        for i in range(6):
            long_iv = sg.too_long_intervals(a[i], b[i], c[i], g.leg_length_max[i])
            short_iv = sg.too_short_intervals(a[i], b[i], c[i], g.leg_length_min[i])
            for ivs, bad in (
                (long_iv, rho[:, i] > g.leg_length_max[i]),
                (short_iv, rho[:, i] < g.leg_length_min[i]),
            ):
                inside = _in_intervals(LAM, ivs)
                # Agreement except within one sample of an interval end (roots are exact).
                edge = np.zeros(LAM.size, bool)
                for lo, hi in ivs:
                    edge |= (np.abs(LAM - lo) < 1e-4) | (np.abs(LAM - hi) < 1e-4)
                np.testing.assert_array_equal(inside[~edge], bad[~edge])
                hits += int(bad.any())
        mins = sg.stroke_min_margins(a, b, c, g.leg_length_min, g.leg_length_max)
        dense = np.minimum(rho - g.leg_length_min, g.leg_length_max - rho).min(axis=0)
        np.testing.assert_allclose(mins, dense, atol=1e-9)
    assert hits > 30  # many segments really violate a limit


def test_convexity_ex_7_13(left):
    """Ex. 7.13 (seed L4904): both ends with ρ ≤ ρ_max ⇒ the whole segment too (ρ² is convex)."""
    rng = np.random.default_rng(13)
    g = left.geometry
    checked = 0
    for _ in range(150):
        M1, M2, R = _random_segment(rng, g.home_position, 0.05)
        rho = _dense_lengths(g, M1, M2, R)[::10]
        a, b, c = sg.stroke_quadratics(g, M1, M2, R)
        for i in range(6):
            if rho[0, i] <= g.leg_length_max[i] and rho[-1, i] <= g.leg_length_max[i]:
                checked += 1
                assert np.all(rho[:, i] <= max(rho[0, i], rho[-1, i]) + 1e-12)
                assert sg.too_long_intervals(a[i], b[i], c[i], g.leg_length_max[i]) == []
    assert checked > 250


def test_min_length_is_violated_inside_a_segment_whose_ends_are_fine(left):
    """The minimum-length case needs the interior minimum (eq. 7.13, digest §5.1 fast test): a leg
    can be too short in the middle while both ends are long enough. The exact analysis catches it;
    an end-point check would not."""
    g = left.geometry
    cfg = GuardConfig.from_preset(left, layers=['leg_stroke'])
    R = np.eye(3)
    z = 0.498
    # Sweep C across above leg 1's anchor: its length dips to about z mid-way.
    a1 = g.base_points[0]
    b1 = g.platform_points[0]
    c_mid = np.array([a1[0] - b1[0], a1[1] - b1[1], z])
    M1 = c_mid + np.array([-0.06, 0.0, 0.0])
    M2 = c_mid + np.array([0.06, 0.0, 0.0])
    rho = _dense_lengths(g, M1, M2, R)
    assert rho[0, 0] > g.leg_length_min[0] and rho[-1, 0] > g.leg_length_min[0]
    assert rho[:, 0].min() < g.leg_length_min[0]
    res = analyse_straight_segment(cfg, Evaluator(cfg), M1, M2, R)
    slot = kn.I_STROKE
    assert slot in res.violations
    lo, hi = res.violations[slot][0]
    assert 0.0 < lo < 0.5 < hi < 1.0
    np.testing.assert_allclose(
        res.exact_min[slot], rho[:, 0].min() - g.leg_length_min[0], atol=1e-9
    )


def test_pyramid_faces_eq_7_15_corrected(left):
    """Eq. 7.14-7.15 (seed L4749-4753) with M1M2 (not M2M1, digest §8 item 18): the λ-intervals
    where a base-joint pyramid face is crossed match dense sampling of AB(λ)·n_k."""
    rng = np.random.default_rng(14)
    g = left.geometry
    normals = sg.inscribed_pyramid_normals([0.0, 0.0, 1.0], math.radians(15), 4)
    found = 0
    for _ in range(100):
        M1, M2, R = _random_segment(rng, g.home_position, 0.08)
        arm = R @ g.platform_points[0]
        violated = sg.pyramid_face_intervals(g.base_points[0], M1, M2, arm, normals)
        AB = M1 + LAM[:, None] * (M2 - M1) + arm - g.base_points[0]
        dots = AB @ normals.T
        for k in range(len(normals)):
            iv = [v for f, v in violated if f == k]
            inside = _in_intervals(LAM, iv)
            edge = np.zeros(LAM.size, bool)
            for lo, hi in iv:
                edge |= (np.abs(LAM - lo) < 1e-4) | (np.abs(LAM - hi) < 1e-4)
            np.testing.assert_array_equal(inside[~edge], (dots[:, k] > 0)[~edge])
            found += int(bool(iv))
        # The printed sign (M2M1) gives other intervals on some segments.
    assert found > 20


def test_inscribed_pyramid_is_conservative():
    """Every direction inside the N-face pyramid inscribed in the cone lies inside the cone, and
    the face-centre half-angle α' satisfies tan α' = tan α cos(π/N) (digest §4.6)."""
    rng = np.random.default_rng(15)
    axis = np.array([0.2, -0.1, 1.0])
    axis /= np.linalg.norm(axis)
    alpha = math.radians(40)
    for faces in (4, 6, 12):
        normals = sg.inscribed_pyramid_normals(axis, alpha, faces)
        d = rng.normal(size=(20000, 3))
        d /= np.linalg.norm(d, axis=1)[:, None]
        in_pyramid = np.all(d @ normals.T <= 0.0, axis=1)
        angle = np.arccos(np.clip(d @ axis, -1, 1))
        assert in_pyramid.sum() > 100
        assert np.all(angle[in_pyramid] <= alpha + 1e-12)
        face_half = math.pi / 2 - math.acos(float(np.clip(-normals[0] @ axis, -1, 1)))
        np.testing.assert_allclose(
            math.tan(face_half), math.tan(alpha) * math.cos(math.pi / faces), rtol=1e-9
        )


def _dets(g, M1, M2, R, lam):
    P = M1 + lam[:, None] * (M2 - M1)
    arms = g.platform_points @ R.T
    legs = P[:, None, :] + arms - g.base_points
    n = legs / np.linalg.norm(legs, axis=2)[:, :, None]
    return np.linalg.det(np.concatenate([n, np.cross(arms[None], n)], axis=2))


def test_assembly_polynomial_is_cubic_and_its_roots_are_the_sign_changes(left):
    """det J⁻¹ along a segment has the sign of a cubic P(λ) (rank of the λ part ≤ 3, cf. seed
    L3226): a degree-6 fit has vanishing top coefficients, and P's odd roots in [0, 1] are exactly
    where det J⁻¹ changes sign. Half the segments cross the base plane with the platform parallel
    to the base, where all legs are coplanar (Hunt's 3d case, digest §3.4): singular."""
    rng = np.random.default_rng(16)
    g = left.geometry.with_limits([0.01] * 6, [2.0] * 6)
    changes = 0
    lam = np.linspace(0, 1, 4001)
    for k in range(60):
        if k % 2:
            R = exp_so3(np.array([0.0, 0.0, rng.uniform(-3, 3)]))
            M1 = np.r_[rng.uniform(-0.2, 0.2, 2), rng.uniform(0.1, 0.5)]
            M2 = np.r_[rng.uniform(-0.2, 0.2, 2), rng.uniform(-0.5, -0.1)]
        else:
            R = exp_so3(rng.normal(size=3) * 0.8)
            M1 = np.array([0, 0, 0.53]) + rng.uniform(-1, 1, 3) * 0.4
            M2 = np.array([0, 0, 0.53]) + rng.uniform(-1, 1, 3) * 0.4
        coeffs = sg.assembly_polynomial(g, M1, M2, R)
        lam7 = np.linspace(0, 1, 7)
        arms = g.platform_points @ R.T
        raw = [
            np.linalg.det(np.hstack([legs, np.cross(arms, legs)]))
            for legs in (M1 + x * (M2 - M1) + arms - g.base_points for x in lam7)
        ]
        top = np.polyfit(lam7, raw, 6)[:3]
        assert np.max(np.abs(top)) < 1e-9 * np.max(np.abs(raw))
        d = _dets(g, M1, M2, R, lam)
        flips = lam[1:][np.sign(d[1:]) != np.sign(d[:-1])]
        roots = sg.sign_change_roots(coeffs)
        scale = np.max(np.abs(np.polyval(coeffs, lam)))
        for f in flips:  # no crossing is missed
            assert min((abs(f - r) for r in roots), default=1.0) < 1e-3, (f, roots)
        for r in roots:  # and every root is a crossing or a touch (P ≈ 0 there)
            crossing = any(abs(f - r) < 1e-3 for f in flips)
            assert crossing or abs(np.polyval(coeffs, r)) < 1e-9 * scale
        changes += len(flips)
    assert changes >= 30


def test_straight_segment_through_the_base_plane_is_rejected_by_the_exact_sign_test(left):
    g = left.geometry.with_limits([0.01] * 6, [2.0] * 6)
    cfg = GuardConfig.build(g, layers=['singularity'])
    res = analyse_straight_segment(
        cfg, Evaluator(cfg), [0.01, 0.0, 0.3], [0.0, 0.02, -0.3], np.eye(3)
    )
    assert kn.I_ASSEMBLY in res.violations
    lo, _ = res.violations[kn.I_ASSEMBLY][0]
    # z = 0 half-way; all six lines are coplanar there, a triple root (accurate to ~∛ε).
    np.testing.assert_allclose(lo, 0.5, atol=2e-5)


def test_analysis_exact_minima_match_dense_sampling(left):
    rng = np.random.default_rng(17)
    cfg = GuardConfig.from_preset(left)
    ev = Evaluator(cfg)
    exact_slots = [kn.I_POSITION, kn.I_TILT, kn.I_TORSION, *range(kn.I_STROKE, kn.I_PAIR)]
    for _ in range(40):
        M1, M2, R = _random_segment(rng, cfg.geometry.home_position, 0.03)
        res = analyse_straight_segment(cfg, ev, M1, M2, R)
        P = M1 + LAM[::20, None] * (M2 - M1)
        M, _, _ = ev.check_batch(P, np.broadcast_to(R, (P.shape[0], 3, 3)), want_rates=False)
        dense = M.min(axis=0)
        np.testing.assert_allclose(res.exact_min[exact_slots], dense[exact_slots], atol=2e-7)
        assert np.all(np.isnan(res.exact_min[kn.I_PAIR : kn.I_ASSEMBLY]))
        for slot, ivs in res.violations.items():
            assert dense[slot] < 0
            assert all(0.0 <= lo <= hi <= 1.0 for lo, hi in ivs)


# ----------------------------------------------------------------------------- segment distance


def _brute_distance(p1, q1, p2, q2, n=401):
    s = np.linspace(0, 1, n)
    P = p1 + s[:, None] * (q1 - p1)
    Q = p2 + s[:, None] * (q2 - p2)
    return np.min(np.linalg.norm(P[:, None, :] - Q[None, :, :], axis=2))


def test_segment_distance_against_brute_force():
    """Ericson's closest points (digest §4.7), including parallel, collinear and degenerate
    segments, against a dense grid (error ≤ the grid's resolution)."""
    rng = np.random.default_rng(18)
    cases = []
    for _ in range(120):
        cases.append(tuple(rng.normal(size=(4, 3))))
    d = rng.normal(size=3)
    p = rng.normal(size=3)
    cases += [
        (p, p + d, p + np.array([0.3, 0.1, 0.0]), p + np.array([0.3, 0.1, 0.0]) + d),  # parallel
        (p, p + d, p + 2 * d, p + 3 * d),  # collinear, disjoint
        (p, p + d, p + 0.5 * d, p + 1.5 * d),  # collinear, overlapping
        (p, p, p + np.array([1, 0, 0]), p + np.array([1, 1, 0])),  # a point
        (p, p, p + np.array([1, 1, 1]), p + np.array([1, 1, 1])),  # two points
        (p, p + d, p + d + 1e-9 * rng.normal(size=3), p + 2 * d),  # nearly touching
    ]
    for p1, q1, p2, q2 in cases:
        exact = kn.segment_distance(p1, q1, p2, q2)
        brute = _brute_distance(p1, q1, p2, q2)
        scale = max(np.linalg.norm(q1 - p1), np.linalg.norm(q2 - p2), 1e-12)
        assert exact <= brute + 1e-12
        assert brute - exact <= 2.0 * scale / 400 + 1e-12

"""Guard layers against the book's oracles (digest seed-ch5-7 §7.2) and their definitions."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import minimize

from hexapod_kinematics.geometry import HexapodGeometry, load_preset
from hexapod_kinematics.guard import (
    LAYER_BITS,
    LAYERS,
    Evaluator,
    GuardConfig,
    GuardConfigError,
    GuardInputError,
    evaluate,
)
from hexapod_kinematics.guard import kernel as kn
from hexapod_kinematics.jacobian import inverse_jacobian
from hexapod_kinematics.rotations import euler_zxz_to_matrix, rot_x, rot_y, rot_z


@pytest.fixture(scope='module')
def left():
    return load_preset('inria_left_hand')


@pytest.fixture(scope='module')
def left_config(left):
    return GuardConfig.from_preset(left)


# ----------------------------------------------------------------------------- Table 5.3


@pytest.mark.parametrize(
    ('position_cm', 'psi_deg', 'det_cm3', 'c2n'),
    [
        ((0, 0, 53), 0, -29.219, 63.927),
        ((0, 0, 53), 30, -24.644, 73.847),
        ((10, 10, 53), 0, -23.928, 68.42),
    ],
    ids=['seed-L3337-P1', 'seed-L3338-P2', 'seed-L3339-P3'],
)
def test_table_5_3_determinant_sign_and_magnitude(left, position_cm, psi_deg, det_cm3, c2n):
    """C_d = det J⁻¹ (cm³) of Table 5.3 at P1-P3 (seed L3316, L3335-3340): same sign as the home
    assembly, so the assembly-mode slot is positive; with the book's normalising length 53 cm
    (seed L3325) the index reproduces C_2^n."""
    cfg = GuardConfig.from_preset(left, layers=['singularity'])
    p = np.array(position_cm, float) / 100.0
    R = rot_z(math.radians(psi_deg))
    report = Evaluator(cfg).check(p, R)
    np.testing.assert_allclose(report.det_inverse_jacobian * 1e6, det_cm3, rtol=2e-4)
    assert cfg.assembly_sign == -1.0
    assert report.margins[kn.I_ASSEMBLY] > 0.0 and report.layer('singularity').ok
    book = GuardConfig.from_preset(left, layers=['singularity'], characteristic_length=0.53)
    np.testing.assert_allclose(1.0 / Evaluator(book).check(p, R).inverse_condition, c2n, rtol=2e-4)


def test_raw_condition_number_depends_on_units_but_the_guard_index_does_not(left):
    """The book's objection (seed L3288, L4081-4083): κ of the raw J⁻¹ changes with the length unit
    (75.14 in cm at P1, Table 5.3, seed L3337); the guard's L = RMS platform radius scales with the
    robot, so the index of the same robot described in mm equals the one in m (condition C4)."""
    p, R = np.array([0.0, 0.0, 0.53]), np.eye(3)
    J = inverse_jacobian(left.geometry, p, R)
    J_cm = J.copy()
    J_cm[:, 3:] *= 100.0
    J_mm = J.copy()
    J_mm[:, 3:] *= 1000.0
    np.testing.assert_allclose(np.linalg.cond(J_cm), 75.14, rtol=2e-4)
    assert abs(np.linalg.cond(J_mm) - np.linalg.cond(J_cm)) > 100.0
    g = left.geometry
    mm = HexapodGeometry(
        g.base_points * 1e3,
        g.platform_points * 1e3,
        g.leg_length_min * 1e3,
        g.leg_length_max * 1e3,
        g.home_position * 1e3,
    )
    a = Evaluator(GuardConfig.build(g, layers=['singularity'])).check(p, R).inverse_condition
    b = Evaluator(GuardConfig.build(mm, layers=['singularity'])).check(p * 1e3, R)
    np.testing.assert_allclose(b.inverse_condition, a, rtol=1e-12)


# ----------------------------------------------------------------------------- Fichter (MSSM)


def _mssm(R_b=0.10, R_m=0.05) -> HexapodGeometry:
    """Symmetric MSSM (digest §3.6): base vertices at 90°, 210°, 330° (radius R_b), platform
    vertices at 150°, 270°, 30° (R_m); legs 1,2 share B1, 3,4 share B3, 5,6 share B5; legs 6,1
    share A1, 2,3 share A2, 4,5 share A4."""

    def vertex(radius, deg):
        return [radius * math.cos(math.radians(deg)), radius * math.sin(math.radians(deg)), 0.0]

    a1, a2, a4 = vertex(R_b, 90), vertex(R_b, 210), vertex(R_b, 330)
    b1, b3, b5 = vertex(R_m, 150), vertex(R_m, 270), vertex(R_m, 30)
    return HexapodGeometry(
        base_points=[a1, a2, a2, a4, a4, a1],
        platform_points=[b1, b1, b3, b3, b5, b5],
        leg_length_min=[0.01] * 6,
        leg_length_max=[1.0] * 6,
        home_position=[0.0, 0.0, 0.08],
        shared_base_points=((0, 5), (1, 2), (3, 4)),
        shared_platform_points=((0, 1), (2, 3), (4, 5)),
    )


@pytest.mark.parametrize(
    'position',
    [(0.0, 0.0, 0.08), (0.0, 0.03, 0.08), (0.02, 0.03, 0.08), (-0.03, 0.01, 0.12)],
    ids=['seed-L3928-origin', 'seed-L3928-y', 'seed-L3928-xy', 'seed-L3928-other'],
)
@pytest.mark.parametrize('psi_deg', [90.0, -90.0], ids=['psi+90', 'psi-90'])
def test_fichter_configuration_is_singular_at_every_position(position, psi_deg):
    """θ = φ = 0, ψ = ±90° on a symmetric MSSM: singular at every position (seed L3928):
    det J⁻¹ ≈ 0 and the singularity layer rejects; at ψ = 0 the same positions pass that layer."""
    cfg = GuardConfig.build(
        _mssm(),
        layers=['leg_stroke', 'leg_interference', 'singularity'],
        leg_radius=0.005,
        leg_force_max=300.0,
        mass=1.0,
    )
    ev = Evaluator(cfg)
    singular = ev.check(np.array(position), euler_zxz_to_matrix(math.radians(psi_deg), 0, 0))
    assert abs(singular.aux[kn.X_DET_NORMALISED]) < 1e-12
    assert singular.inverse_condition < 1e-10
    assert singular.first_violated_layer == 'singularity'
    assert singular.margins[kn.I_CONDITIONING] < 0.0  # 1/κ = 0 < stop band
    assert singular.first_violation.check in ('assembly_mode', 'conditioning', 'static_force')
    assert np.max(np.abs(singular.static_leg_forces)) > 1e6  # forces diverge (seed L3640)
    regular = ev.check(np.array(position), np.eye(3))
    assert regular.layer('singularity').ok and regular.layer('leg_stroke').ok
    assert regular.layer('leg_interference').ok  # the pairs sharing a joint are excluded


@pytest.mark.parametrize(
    ('position', 'pitch'),
    [
        ((0.0, 0.0, 0.08), -0.03125),
        ((0.0, 0.03, 0.08), -0.027397),
        ((0.02, 0.03, 0.08), -0.025974),
    ],
    ids=['seed-L4037-eq6.32', 'seed-L4045-eq6.34-corrected', 'seed-L4047-eq6.36-corrected'],
)
def test_fichter_screw_pitch(position, pitch):
    """The kernel screw of the Fichter singularity has pitch −R_m R_b z_c / (2‖OC‖²) (digest §3.7:
    the book's (6.34)/(6.36) are corrected; −3.125, −2.7397, −2.5974 in the book's units)."""
    g = _mssm()
    J = inverse_jacobian(g, np.array(position), rot_z(math.pi / 2))
    W = np.linalg.svd(J)[2][-1]
    V, Om = W[:3], W[3:]
    np.testing.assert_allclose(V @ Om / (Om @ Om), pitch, rtol=2e-4)


# ----------------------------------------------------------------------------- left-hand tilt


def _max_tilt(ev: Evaluator, z: float, psi: np.ndarray, phi: np.ndarray, iters: int = 45):
    """Largest θ (rad) with every θ' ∈ [0, θ] feasible for (ψ, θ', φ) at C = (0, 0, z) (bisection;
    the feasible θ-set is checked contiguous by the caller)."""
    lo = np.zeros(psi.size)
    hi = np.full(psi.size, math.radians(80))
    for _ in range(iters):
        mid = 0.5 * (lo + hi)
        Rs = np.array(
            [euler_zxz_to_matrix(a, t, c) for a, t, c in zip(psi, mid, phi, strict=True)]
        )
        M, _, _ = ev.check_batch(np.tile([0.0, 0.0, z], (psi.size, 1)), Rs, want_rates=False)
        ok = np.all(M >= 0.0, axis=1)
        lo = np.where(ok, mid, lo)
        hi = np.where(ok, hi, mid)
    return lo


def test_left_hand_tilt_limit(left):
    """Leg lengths 50-57 cm (seed L4654): the largest tilt θ is ±29° with φ = −ψ and ±31.261° with
    φ free. Only the leg-stroke layer, Table 5.1 geometry (the book: "close to" the left hand).

    The book does not say where C is. We take C = (0, 0, 53 cm), the height of its Table 5.1 poses
    P1-P3 (seed L3316), and the largest θ over all tilt directions ψ (the "largest possible θ"; the
    minimum over ψ, Huang's minimum reachable yaw angle of seed L4652, is 26.3° there). We get
    28.946° (book 29, given to the degree) and 31.2425° (book 31.261, −0.06 %): the gain
    (θ_free − θ_huang)/θ_free is 7.35 % against the book's 7.22 %.
    """
    cfg = GuardConfig.from_preset(left, layers=['leg_stroke'])
    ev = Evaluator(cfg)
    z = 0.53
    psi = np.radians(np.arange(0.0, 360.0, 1.0))
    huang = _max_tilt(ev, z, psi, -psi)
    k = int(np.argmax(huang))
    res = minimize(
        lambda x: -_max_tilt(ev, z, x, -x)[0],
        [psi[k]],
        method='Nelder-Mead',
        options={'xatol': 1e-8, 'fatol': 1e-10},
    )
    theta_huang = math.degrees(-res.fun)
    assert abs(theta_huang - 29.0) < 0.1, theta_huang
    # φ free: coarse grid over (ψ, φ), then refine the best cells.
    grid = np.radians(np.arange(0.0, 360.0, 6.0))
    P, F = np.meshgrid(grid, grid, indexing='ij')
    free = _max_tilt(ev, z, P.ravel(), F.ravel(), iters=25)
    best = 0.0
    for k in np.argsort(free)[::-1][:4]:
        x0 = [P.ravel()[k], F.ravel()[k]]
        r = minimize(
            lambda x: -_max_tilt(ev, z, x[:1], x[1:])[0],
            x0,
            method='Nelder-Mead',
            options={'xatol': 1e-8, 'fatol': 1e-10},
        )
        if -r.fun > best:
            best, x_best = -r.fun, r.x
    theta_free = math.degrees(best)
    assert abs(theta_free - 31.261) < 0.05, theta_free
    assert abs(100 * (theta_free - theta_huang) / theta_free - 7.22) < 0.2
    # The feasible θ-range from 0 is contiguous up to the limit (bisection is legitimate).
    ts = np.linspace(0.0, best * (1 - 1e-9), 400)
    Rs = np.array([euler_zxz_to_matrix(x_best[0], t, x_best[1]) for t in ts])
    M, _, _ = ev.check_batch(np.tile([0.0, 0.0, z], (ts.size, 1)), Rs, want_rates=False)
    assert np.all(M >= 0.0)


# ----------------------------------------------------------------------------- definitions


def test_tilt_and_torsion_follow_bonev_with_the_minus_phi(left_config):
    """R = Rz(φ) Ry(θ) Rz(σ − φ): tilt θ, torsion σ (digest §4.2). The book's one-line description
    (seed L4245), Rz(φ) Ry(θ) Rz(σ), has torsion σ + φ instead: the −φ matters."""
    rng = np.random.default_rng(3)
    ev = Evaluator(left_config)
    p = left_config.geometry.home_position
    for _ in range(50):
        phi, theta, sigma = rng.uniform(-3, 3), rng.uniform(0, 3.0), rng.uniform(-3, 3)
        rep = ev.check(p, rot_z(phi) @ rot_y(theta) @ rot_z(sigma - phi))
        np.testing.assert_allclose(rep.aux[kn.X_TILT], theta, atol=1e-12)
        np.testing.assert_allclose(rep.aux[kn.X_TORSION], sigma, atol=1e-9)
        literal = ev.check(p, rot_z(phi) @ rot_y(theta) @ rot_z(sigma)).aux[kn.X_TORSION]
        np.testing.assert_allclose(np.angle(np.exp(1j * (literal - sigma - phi))), 0, atol=1e-9)


def test_static_leg_force_at_the_nominal_pose(left_config):
    """1 kg platform at the nominal pose: every leg carries 1.65 N (seed L5502, g = 9.81)."""
    rep = Evaluator(left_config).check(left_config.geometry.home_position, np.eye(3))
    np.testing.assert_allclose(rep.static_leg_forces, 1.65, atol=0.005)
    np.testing.assert_allclose(
        rep.margins[kn.I_STATIC_FORCE : kn.I_STATIC_FORCE + 6], 300.0 - rep.static_leg_forces
    )


def test_static_force_layer_rejects_a_heavy_external_load(left):
    cfg = GuardConfig.from_preset(left, external_wrench=(0, 0, -2500.0, 0, 0, 0))
    rep = Evaluator(cfg).check(cfg.geometry.home_position, np.eye(3))
    assert rep.first_violated_layer == 'singularity'
    assert rep.first_violation.check == 'static_force'
    np.testing.assert_allclose(rep.static_leg_forces, (2500 + 9.81) / 9.81 * 1.65, rtol=2e-3)


def test_each_layer_is_named_first_in_the_fixed_order(left_config):
    ev = Evaluator(left_config)
    h = left_config.geometry.home_position
    cases = {
        'workspace': (h + np.array([0.041, 0.0, 0.0]), np.eye(3), None),  # cylinder radius 40 mm
        'leg_stroke': (h, rot_x(math.radians(28.0)), None),  # inside the 30° tilt limit
        'actuator_limits': (h, np.eye(3), np.array([0.0, 0.0, 0.2, 0, 0, 0])),  # 0.15 m/s
    }
    for layer, (p, R, W) in cases.items():
        rep = ev.check(p, R, W, None if W is None else np.zeros(6))
        assert rep.first_violated_layer == layer, rep.describe()
        assert rep.bitmask & LAYER_BITS[layer]
        assert rep.describe().startswith(f'rejected: layer {layer}')
        assert not rep.layer(layer).ok
        for earlier in LAYERS[: LAYERS.index(layer)]:
            assert rep.layer(earlier).ok


def test_layers_and_key_values_are_complete(left_config):
    rep = evaluate(
        left_config, left_config.geometry.home_position, [0, 0, 0, 1], np.zeros(6), np.zeros(6)
    )
    assert rep.ok and rep.first_violation is None and rep.bitmask == 0
    assert [layer.name for layer in rep.layers] == list(LAYERS)
    counts = {layer.name: len(layer.margins) for layer in rep.layers}
    assert counts == {
        'workspace': 3,
        'leg_stroke': 6,
        'joint_angle': 12,
        'leg_interference': 15,
        'singularity': 8,
        'actuator_limits': 18,
    }
    keys = dict(rep.as_key_values())
    assert set(LAYERS) <= set(keys) and keys['verdict'] == 'ok'


def test_disabled_layers_report_infinite_margins(left):
    cfg = GuardConfig.from_preset(left, layers=['leg_stroke'])
    rep = Evaluator(cfg).check([0.2, 0.2, 0.3], rot_z(1.5))
    assert rep.first_violated_layer == 'leg_stroke'
    assert np.all(np.isinf(rep.margins[: kn.I_STROKE]))
    assert np.all(np.isinf(rep.margins[kn.I_BASE_JOINT :]))
    assert not rep.layer('singularity').enabled


def test_warn_band(left_config):
    ev = Evaluator(left_config)
    h = left_config.geometry.home_position
    rep = ev.check(h + np.array([0.0, 0.0, 0.0295]), np.eye(3))  # 2.5 mm below z_max 0.565 m
    assert rep.ok and 'workspace' in rep.warnings and 'warn: workspace' in rep.describe()
    assert not ev.check(h, np.eye(3)).warnings


# ----------------------------------------------------------------------------- bad input


def test_non_finite_and_non_rotation_inputs_report_the_input_layer(left_config):
    ev = Evaluator(left_config)
    h = left_config.geometry.home_position
    rep = ev.check([np.nan, 0.0, 0.5], np.eye(3))
    assert not rep.ok and rep.first_violated_layer == 'input' and 'NaN' in rep.describe()
    rep = ev.check(h, np.eye(3), [0, 0, np.inf, 0, 0, 0], np.zeros(6))
    assert rep.first_violated_layer == 'input'
    rep = ev.check(h, np.diag([1.0, 1.0, -1.0]))
    assert rep.first_violated_layer == 'input' and 'rotation' in rep.input_error
    assert rep.bitmask == LAYER_BITS['input']


@pytest.mark.parametrize(
    ('position', 'orientation', 'match'),
    [
        ([0, 0, 0.5], [0, 0, 0.1, 1.0], 'not unit'),
        ([0, 0, 0.5], [0, 0, 1], 'quaternion'),
        ([0, 0], [0, 0, 0, 1], r'shape \(3,\)'),
    ],
    ids=['non-unit-quaternion', 'short-quaternion', 'short-position'],
)
def test_malformed_arguments_raise_a_clear_error(left_config, position, orientation, match):
    with pytest.raises(GuardInputError, match=match):
        Evaluator(left_config).check(position, orientation)


@pytest.mark.parametrize(
    ('kwargs', 'match'),
    [
        ({'layers': ['workspace', 'gravity']}, 'unknown'),
        ({'leg_radius': 0.031}, 'leg_radius'),
        ({'base_half_angle': 4.0}, 'half-angle'),
        (
            {'workspace': {'position_radius': 0.04, 'position_z_min': 0.6, 'position_z_max': 0.5}},
            'position_z_min',
        ),
        ({'brake_fraction': 2.0}, 'brake_fraction'),
        ({'leg_force_max': [300.0] * 5}, 'leg_force_max'),
        ({'validation_dtt': 0.1}, 'unknown guard parameters'),
        ({'stop_band': {'lenght': 0.001}}, 'unknown check'),
    ],
    ids=['layer', 'radius', 'half-angle', 'z-range', 'brake', 'force-size', 'param', 'band'],
)
def test_config_errors_name_the_field(left, kwargs, match):
    with pytest.raises(GuardConfigError, match=match):
        GuardConfig.from_preset(left, **kwargs)


def test_pi_preset_box_workspace():
    pi = load_preset('pi_h811')
    cfg = GuardConfig.from_preset(pi)
    assert cfg.workspace_kind == 'box'
    ev = Evaluator(cfg)
    h = cfg.geometry.home_position
    assert ev.check(h, np.eye(3)).ok
    rep = ev.check(h + np.array([0.0171, 0.0, 0.0]), np.eye(3))
    assert rep.first_violated_layer == 'workspace'
    np.testing.assert_allclose(rep.margins[kn.I_POSITION], -0.0001, atol=1e-12)

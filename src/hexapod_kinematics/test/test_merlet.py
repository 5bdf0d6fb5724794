"""Merlet §9.3 analytic model: the book's oracles (§9.6), the T2 sign fix, and agreement with the
Pinocchio closed chain configured to the book's hypotheses."""

import numpy as np
import pinocchio as pin
import pytest
from numpy.testing import assert_allclose

from hexapod_kinematics.dynamics.closed_chain import ClosedChainModel
from hexapod_kinematics.dynamics.merlet import (
    MerletInputError,
    MerletModel,
    combine_rigid_bodies,
    leg_transverse_inertias,
)
from hexapod_kinematics.geometry import LegInertia, RigidBodyInertia, load_preset
from hexapod_kinematics.jacobian import inverse_jacobian
from hexapod_kinematics.rotations import exp_so3, matrix_to_euler_zxz

ZERO_BODY = RigidBodyInertia(0.0, np.zeros(3), np.zeros((3, 3)))
HOME = np.array([0.0, 0.0, 0.533])  # m, seed L2716 / L5488


@pytest.fixture(scope='module')
def left_hand():
    return load_preset('inria_left_hand')


@pytest.fixture(scope='module')
def book_model(left_hand):
    """§9.6.1 (seed L5482): m = 1 kg, I = 400 kg cm², J_i = 2500 kg cm², G = C, g = 9.81."""
    platform = RigidBodyInertia(1.0, np.zeros(3), 0.04 * np.eye(3))
    return MerletModel(platform, 0.25, [0.0, 0.0, -9.81], left_hand.geometry, coriolis=False)


def reference_model(C, R, Om, m, I_r, GC_r, Jleg, A, B_r, g):
    """The digest's loop implementation of eq. 9.12-9.24 with the T2 sign fix (seed-ch8-11
    §3.9), kept verbatim as an independent oracle for the closed-form sums."""

    def hat(v):
        return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])

    CB = (R @ B_r.T).T
    L = C + CB - A
    rho = np.linalg.norm(L, axis=1)
    n = L / rho[:, None]
    Jinv = np.hstack([n, np.cross(CB, n)])
    GC = R @ GC_r
    I = R @ I_r @ R.T  # noqa: E741
    w = np.cross(np.cross(Om, GC), Om)
    T1 = np.block([[m * np.eye(3), m * hat(GC)], [-m * hat(GC), I - m * hat(GC) @ hat(GC)]])
    T2 = np.r_[m * w - m * g, np.cross(Om, I @ Om) - m * hat(GC) @ (w - g)]
    V1 = np.zeros((6, 6))
    V2 = np.zeros(6)
    for i in range(6):
        U1 = np.hstack([np.eye(3), -hat(CB[i])])
        U2 = np.cross(Om, np.cross(Om, CB[i]))
        nn = hat(n[i]) @ hat(n[i])
        c = Jleg[i] / rho[i] ** 2
        V1[:3] += c * nn @ U1
        V1[3:] += c * hat(CB[i]) @ nn @ U1
        V2[:3] += c * nn @ U2
        V2[3:] += c * hat(CB[i]) @ nn @ U2
    return Jinv, T1 - V1, T2 - V2


def random_state(preset, rng):
    g = preset.geometry
    span = 0.3 * (g.leg_length_max - g.leg_length_min).min()
    p = g.home_position + rng.uniform(-span, span, 3)
    R = exp_so3(rng.uniform(-0.15, 0.15, 3))
    W = np.r_[rng.normal(0, 0.05, 3), rng.normal(0, 0.5, 3)]
    return p, R, W


def test_closed_form_sums_equal_the_digest_reference_loop(left_hand):
    rng = np.random.default_rng(0)
    inertia = np.array([[0.04, 0.001, 0], [0.001, 0.05, 0], [0, 0, 0.03]])
    platform = RigidBodyInertia(1.3, np.array([0.01, -0.02, 0.03]), inertia)
    J = np.array([0.2, 0.25, 0.3, 0.22, 0.18, 0.27])
    model = MerletModel(platform, J, [0.1, -0.2, -9.8], left_hand.geometry, coriolis=False)
    g = left_hand.geometry
    for _ in range(5):
        p, R, W = random_state(left_hand, rng)
        Mx, hx, Jinv = model.terms(p, R, W)
        Jr, Mr, hr = reference_model(
            p, R, W[3:], 1.3, platform.inertia, -platform.com, J,
            g.base_points, g.platform_points, np.array([0.1, -0.2, -9.8]),
        )  # fmt: skip
        assert_allclose(Jinv, Jr, atol=1e-15)
        assert_allclose(Mx, Mr, atol=1e-13)
        assert_allclose(hx, hr, atol=1e-12)
        assert_allclose(Mx, Mx.T, atol=1e-14)


@pytest.mark.parametrize('eps', [1e-7, 1e-10], ids=['eps1e-7', 'eps1e-10'])
@pytest.mark.parametrize('preset_name', ['inria_left_hand', 'pi_h811'])
def test_pinocchio_chain_with_the_book_hypotheses_gives_the_same_dynamics(preset_name, eps):
    """Legs: mass ε, cylinder inertia diag(J, J, 0) about A_i, rod inertia 0 (§9.3.1). The exact
    Merlet model (with the derived leg Coriolis term) agrees to O(ε): the relative mismatch is
    ~8ε here (measured from ε = 1e-5 down to 1e-13), so the bound is 100ε."""
    preset = load_preset(preset_name)
    J = 0.25 if preset_name == 'inria_left_hand' else 2e-4
    legs = LegInertia(
        RigidBodyInertia(eps, np.zeros(3), np.diag([J, J, 0.0])),
        RigidBodyInertia(eps, np.zeros(3), np.zeros((3, 3))),
    )
    platform = RigidBodyInertia(
        preset.platform.mass + 0.3, np.array([0.004, -0.003, 0.01]), np.diag([2e-3, 3e-3, 1e-3])
    )
    chain = ClosedChainModel(preset, platform=platform, payload=ZERO_BODY, legs=legs)
    exact = MerletModel(platform, J, preset.gravity, preset.geometry, coriolis=True)
    book = MerletModel(platform, J, preset.gravity, preset.geometry, coriolis=False)
    rng = np.random.default_rng(1)
    hold = np.abs(exact.gravity_forces(preset.geometry.home_position, np.eye(3))).max()
    worst_book = 0.0
    for _ in range(8):
        p, R, W = random_state(preset, rng)
        f = hold * (1.0 + rng.normal(0, 0.5, 6))
        wrench = rng.normal(0, hold, 6)
        a_chain = chain.forward_dynamics(p, R, W, f, wrench)
        scale = np.abs(a_chain).max()
        assert_allclose(
            exact.forward_dynamics(p, R, W, f, wrench), a_chain, atol=100 * eps * scale
        )
        a_book = book.forward_dynamics(p, R, W, f, wrench)
        worst_book = max(worst_book, np.abs(a_book - a_chain).max() / scale)
        Wd = a_chain + rng.normal(0, 0.1 * scale, 6)
        f_chain = chain.inverse_dynamics(p, R, W, Wd, wrench)
        f_exact = exact.inverse_dynamics(p, R, W, Wd, wrench)
        assert_allclose(f_exact, f_chain, atol=100 * eps * np.abs(f_chain).max())
    # The book-literal model (no Coriolis term) is measurably different at these speeds.
    assert worst_book > 1e-4


def test_coriolis_term_vanishes_at_rest(book_model, left_hand):
    exact = MerletModel(book_model.platform, 0.25, [0, 0, -9.81], left_hand.geometry)
    rng = np.random.default_rng(2)
    p, R, _ = random_state(left_hand, rng)
    f = rng.normal(1.6, 0.3, 6)
    assert_allclose(
        exact.forward_dynamics(p, R, np.zeros(6), f),
        book_model.forward_dynamics(p, R, np.zeros(6), f),
        atol=1e-14,
    )


def test_forward_inverse_round_trip(book_model, left_hand):
    rng = np.random.default_rng(3)
    for _ in range(5):
        p, R, W = random_state(left_hand, rng)
        f = rng.normal(1.6, 0.5, 6)
        ext = rng.normal(0, 1, 6)
        Wd = book_model.forward_dynamics(p, R, W, f, ext)
        assert_allclose(book_model.inverse_dynamics(p, R, W, Wd, ext), f, atol=1e-12)


def test_t2_sign_fix_static_moment_with_offset_com(left_hand):
    """Digest §8 oracle 7 (eq. 9.10/9.12 sign error): GC = (5 cm, 0, 0), m = 1 kg, static:
    the legs supply F = (0, 0, 9.81) N and M = (0, +0.4905, 0) N·m about C (book's sign: −)."""
    platform = RigidBodyInertia(1.0, np.array([-0.05, 0.0, 0.0]), 0.04 * np.eye(3))  # CG = −GC
    model = MerletModel(platform, 0.25, [0, 0, -9.81], left_hand.geometry)
    f = model.gravity_forces(HOME, np.eye(3))
    wrench = inverse_jacobian(left_hand.geometry, HOME, np.eye(3)).T @ f
    assert_allclose(wrench, [0, 0, 9.81, 0, 0.4905, 0], atol=1e-12)


@pytest.mark.parametrize(
    ('t', 'pos_cm', 'vel_cms', 'acc_cms2', 'expected'),
    [
        (0.0, (0, 0), (0, 0), (1, 5),
         [0.69147, 2.21232, 2.09477, 2.40967, 1.84590, 0.63995]),
        (1.0, (0.5, 2.5), (1, 5), (1, 5),
         [2.11441, 1.37337, 1.43119, 1.27636, 1.55207, 2.13821]),
        (4.0, (4.0, 40.0), (0, 20), (-1, 5),
         [28.868, -11.654, -13.759, -19.049, -5.837, 29.377]),
    ],
    ids=['L5486-t0plus', 'L5486-t1', 'L5486-t4'],
)  # fmt: skip
def test_inverse_dynamics_example_9_6_1(book_model, t, pos_cm, vel_cms, acc_cms2, expected):
    """§9.6.1 (seed L5478-L5496): γ_x = ±1 cm/s², γ_y = 5 cm/s² from rest at (0, 0, 53.3) cm;
    the digest's oracle values (§3.10, [DERIVED]); the book prints only Fig. 9.6."""
    p = HOME + 0.01 * np.array([*pos_cm, 0.0])
    W = 0.01 * np.array([*vel_cms, 0, 0, 0, 0])
    Wd = 0.01 * np.array([*acc_cms2, 0, 0, 0, 0])
    tau = book_model.inverse_dynamics(p, np.eye(3), W, Wd)
    decimals = 5 if t < 4 else 3
    assert_allclose(tau, expected, atol=0.6 * 10.0**-decimals)


def test_static_force_per_leg_l5502(book_model):
    """1.64901 N per leg holds the 1 kg platform at the nominal pose (book: "1.65 N", L5502)."""
    assert_allclose(book_model.gravity_forces(HOME, np.eye(3)), 1.64901, atol=5e-6)


def _final_state(model, tau):
    p, R, _ = model.simulate(tau, HOME, np.eye(3), duration=2.0, dt=1e-3)
    tilt = np.degrees(matrix_to_euler_zxz(R)[1])
    return 100.0 * p, tilt, 100.0 * np.linalg.norm(p[:2])


@pytest.fixture(scope='module')
def perturbed_run(book_model):
    tau = np.full(6, 1.65)
    tau[0] = 1.6665  # seed L5502: a 1 % error on actuator 1
    return _final_state(book_model, tau)


def test_direct_dynamics_example_9_6_2_perfect_forces(book_model):
    """1.65 N on every leg: a slow vertical climb; the book's (0, 0, 54.57) cm (L5513) at the
    inferred horizon 2 s; the digest's reproduction gives z = 54.486 cm."""
    p_cm, tilt, horizontal = _final_state(book_model, np.full(6, 1.65))
    assert abs(p_cm[2] - 54.57) < 0.15
    assert_allclose(p_cm[2], 54.486, atol=2e-3)
    # Table 5.1 is not exactly symmetric: a residual 1e-5 cm / 1e-3° drift.
    assert horizontal < 1e-3 and tilt < 1e-2


def test_direct_dynamics_example_9_6_2_perturbed_leg_1(perturbed_run):
    """Book (L5513): (−0.186, −0.0521, 57.864) cm, θ = 4.7031°. Digest §8 oracle 4 tolerances:
    z ± 0.15 cm, tilt ± 0.1°, drift magnitude ± 10 % (not its direction, which depends on
    the leg numbering); and the digest's own reproduction: 57.798 cm, 4.736°, 0.189 cm."""
    p_cm, tilt, horizontal = perturbed_run
    assert abs(p_cm[2] - 57.864) < 0.15
    assert abs(tilt - 4.7031) < 0.1
    assert abs(horizontal - np.hypot(0.186, 0.0521)) < 0.1 * np.hypot(0.186, 0.0521)
    assert_allclose(p_cm[2], 57.798, atol=2e-3)
    assert_allclose(tilt, 4.736, atol=2e-3)
    assert_allclose(horizontal, 0.189, atol=1e-3)


def test_direct_dynamics_example_without_leg_inertia_drifts_away(left_hand):
    """Digest §3.10: with J_i = 0 the same run drifts by tens of cm, so the book had J_i."""
    platform = RigidBodyInertia(1.0, np.zeros(3), 0.04 * np.eye(3))
    model = MerletModel(platform, 0.0, [0, 0, -9.81], left_hand.geometry, coriolis=False)
    tau = np.full(6, 1.65)
    tau[0] = 1.6665
    _, _, horizontal = _final_state(model, tau)
    assert horizontal > 10.0


def test_direct_dynamics_example_with_the_exact_coriolis_term(left_hand, perturbed_run):
    """The exact model (verified against Pinocchio above) stays within the book's tolerance and
    moves z by < 0.03 cm. (The digest's (0.137, −0.119, 57.781) cm, 4.735° for this run is what
    the *opposite* sign of the Coriolis term gives; its printed formula is the right one.)"""
    platform = RigidBodyInertia(1.0, np.zeros(3), 0.04 * np.eye(3))
    exact = MerletModel(platform, 0.25, [0, 0, -9.81], left_hand.geometry, coriolis=True)
    tau = np.full(6, 1.65)
    tau[0] = 1.6665
    p_cm, tilt, _ = _final_state(exact, tau)
    assert abs(p_cm[2] - 57.864) < 0.15 and abs(tilt - 4.7031) < 0.1
    assert 0.0 < abs(p_cm[2] - perturbed_run[0][2]) < 0.03


def test_from_preset_combines_payload_and_derives_leg_inertia():
    preset = load_preset('pi_h811')
    model = MerletModel.from_preset(preset)
    body = model.platform
    total = pin.Inertia(preset.platform.mass, preset.platform.com, preset.platform.inertia) + (
        pin.Inertia(preset.payload.mass, preset.payload.com, preset.payload.inertia)
    )
    assert_allclose(body.mass, total.mass)
    assert_allclose(body.com, total.lever, atol=1e-15)
    assert_allclose(body.inertia, total.inertia, atol=1e-15)
    # J_i by hand for leg 1: cylinder + rod about A_i, transverse axes averaged.
    g = preset.geometry
    rho = np.linalg.norm(g.home_position + g.platform_points[0] - g.base_points[0])
    cyl, rod = preset.leg.cylinder, preset.leg.rod
    J1 = (
        0.5 * (cyl.inertia[0, 0] + cyl.inertia[1, 1]) + cyl.mass * cyl.com[2] ** 2
        + 0.5 * (rod.inertia[0, 0] + rod.inertia[1, 1]) + rod.mass * (rho + rod.com[2]) ** 2
    )  # fmt: skip
    assert_allclose(leg_transverse_inertias(g, preset.leg)[0], J1, rtol=1e-12)
    assert_allclose(model.leg_transverse_inertia, leg_transverse_inertias(g, preset.leg))


def test_combine_rigid_bodies_matches_pinocchio():
    a = RigidBodyInertia(1.0, np.array([0.1, 0, 0]), np.diag([1e-3, 2e-3, 3e-3]))
    b = RigidBodyInertia(0.5, np.array([0, 0.2, -0.1]), np.diag([4e-3, 1e-3, 2e-3]))
    c = combine_rigid_bodies(a, b)
    ref = pin.Inertia(1.0, a.com, a.inertia) + pin.Inertia(0.5, b.com, b.inertia)
    assert_allclose([c.mass, *c.com], [ref.mass, *ref.lever], atol=1e-15)
    assert_allclose(c.inertia, ref.inertia, atol=1e-15)


def test_bad_inputs_raise(book_model):
    p, R, z = HOME, np.eye(3), np.zeros(6)
    with pytest.raises(MerletInputError, match='non-finite'):
        book_model.forward_dynamics(p, R, z, np.r_[np.nan, np.ones(5)])
    with pytest.raises(MerletInputError, match=r'leg_forces must have shape \(6,\)'):
        book_model.forward_dynamics(p, R, z, np.ones(7))
    with pytest.raises(MerletInputError, match='not a rotation'):
        book_model.inverse_dynamics(p, 2 * R, z, z)
    with pytest.raises(MerletInputError, match='twist W has a non-finite'):
        book_model.inverse_dynamics(p, R, np.r_[z[:5], np.inf], z)
    with pytest.raises(MerletInputError, match='non-finite'):
        book_model.inverse_dynamics(p, R, z, np.r_[z[:5], np.inf])
    with pytest.raises(MerletInputError, match='mass must be > 0'):
        MerletModel(ZERO_BODY, 0.25, [0, 0, -9.81], book_model.geometry)
    with pytest.raises(MerletInputError, match='multiple of dt'):
        book_model.simulate(np.ones(6), p, R, duration=0.0)

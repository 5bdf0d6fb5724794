"""The certificate decides (issue 12 part 1): the tracking-safety test of Merlet §4.6.1.3 (seed
L2675) on the direct kinematics, in both backends and in the observer's fused compiled tick.

The constructed failure: the Table 5.1 robot has a parallel singularity at the home position with
a torsion of −π/2 (det J⁻¹ changes sign there; the Fichter singularity). A platform that turns
through it at the per-axis speed limit, sampled at 1 kHz, is tracked by plain Newton into the
mirror solution: after the crossing an estimate is in the other assembly mode, milliradians from
the truth. The certified solver refuses every such estimate.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from hexapod_kinematics import dk_compiled as dkc
from hexapod_kinematics.direct_kinematics import (
    TRACK_CERTIFIED,
    TRACK_NO_START,
    TRACK_OFF,
    TRACK_REFUSED,
    DirectKinematics,
    DKInputError,
)
from hexapod_kinematics.geometry import load_preset
from hexapod_kinematics.inverse_kinematics import leg_lengths, leg_lengths_batch
from hexapod_kinematics.jacobian import inverse_jacobian
from hexapod_kinematics.ros import conversions as cv
from hexapod_kinematics.ros import loop_kernels as lk
from hexapod_kinematics.rotations import exp_so3, log_so3, rot_z

PRESET = load_preset('inria_left_hand')
G = PRESET.geometry
VMAX = PRESET.raw['motion']['velocity_max']
PHI_S = -math.pi / 2  # the singular torsion at the home position (det J⁻¹ = 0)
DT = 1e-3
BACKENDS = ('compiled', 'numpy')


def crossing(n: int = 60, rate: float = 0.6, start: float = 0.0303):
    """Torsion from PHI_S + start through the singularity at ``rate`` rad/s (the per-axis limit),
    sampled every DT: poses, leg lengths and the sign of det J⁻¹ of each sample."""
    phi = PHI_S + start - rate * DT * np.arange(n)
    P = np.tile(G.home_position, (n, 1))
    Rs = np.array([rot_z(x) for x in phi])
    signs = np.array(
        [np.sign(np.linalg.det(inverse_jacobian(G, p, R))) for p, R in zip(P, Rs, strict=True)]
    )
    return phi, P, Rs, leg_lengths_batch(G, P, Rs), signs


def angle(Ra, Rb) -> float:
    return float(np.linalg.norm(log_so3(Ra @ Rb.T)))


def tracked(dk: DirectKinematics, rho: np.ndarray, dt: float = DT):
    """Solve and test every sample (dt since the last certified one); (verdicts, poses)."""
    verdicts, poses = [], []
    elapsed = dt
    for r in rho:
        assert dk.solve_into(r) == 0
        v = dk.track(elapsed)
        verdicts.append(v)
        poses.append((dk.out_position.copy(), dk.out_rotation.copy(), dk.out_assembly_mode_sign))
        elapsed = dt if v == TRACK_CERTIFIED else elapsed + dt
    return np.array(verdicts), poses


@pytest.mark.parametrize('backend', BACKENDS)
def test_newton_jumps_to_the_mirror_mode_through_a_singularity_and_the_certificate_refuses(
    backend,
):
    phi, P, Rs, rho, signs = crossing()
    assert signs[0] != signs[-1]  # the path crosses det J⁻¹ = 0
    # Plain Newton, warm-started from the true start: it follows the mirror solution.
    naive = DirectKinematics(G, backend=backend)
    naive.reset(P[0], Rs[0])
    wrong = []
    for k, r in enumerate(rho):
        assert naive.solve_into(r) == 0
        if naive.out_assembly_mode_sign != signs[k]:
            wrong.append(k)
            assert angle(naive.out_rotation, Rs[k]) > 1e-4  # another solution, not rounding
    assert wrong, 'Newton did not jump to the other mode'
    # Certified: every estimate it lets through is the true pose, in the true assembly mode.
    dk = DirectKinematics(G, backend=backend, velocity_max=VMAX)
    dk.reset(P[0], Rs[0])  # the platform is known to start there
    assert dk.start(rho[0]).certified
    verdicts, poses = tracked(dk, rho)
    refused = np.nonzero(verdicts == TRACK_REFUSED)[0]
    assert set(wrong) <= set(refused), 'a wrong-mode estimate was certified'
    for k in np.nonzero(verdicts == TRACK_CERTIFIED)[0]:
        p, R, sign = poses[k]
        assert sign == signs[k] and angle(R, Rs[k]) < 1e-7 and np.abs(p - P[k]).max() < 1e-7
    # It lets the far part through and refuses the approach before the crossing itself.
    assert verdicts[0] == TRACK_CERTIFIED and np.sum(verdicts == TRACK_CERTIFIED) >= 3
    assert phi[refused[0]] > PHI_S
    # The refused estimates never became the warm start: the reference is the last good pose.
    _, R_cert, valid = dk.certified_pose
    last_good = int(np.nonzero(verdicts == TRACK_CERTIFIED)[0][-1])
    assert valid and angle(R_cert, Rs[last_good]) < 1e-7


@pytest.mark.parametrize('backend', BACKENDS)
def test_a_large_jump_between_samples_is_refused_and_the_next_good_sample_recovers(backend):
    """A sensor glitch: one sample's lengths are those of a pose 20 mm / 0.2 rad away (a true
    solution, which Newton finds): refused, the estimate goes back to the last certified pose, and
    the next consistent sample is certified with the motion bound of the two periods."""
    dk = DirectKinematics(G, backend=backend, velocity_max=VMAX)
    p0, R0 = G.home_position + np.array([0.002, -0.001, 0.0]), exp_so3(np.array([0.01, 0, 0.02]))
    assert dk.start(leg_lengths(G, p0, R0)).certified
    v = np.array([0.05, 0.0, 0.0])
    good = [leg_lengths(G, p0 + v * DT * k, R0) for k in range(6)]
    for k in range(1, 4):
        assert dk.solve_into(good[k]) == 0 and dk.track(DT) == TRACK_CERTIFIED
    glitch = leg_lengths(G, p0 + np.array([0.02, 0.0, 0.0]), exp_so3(np.array([0.0, 0.0, 0.2])))
    assert dk.solve_into(glitch) == 0
    assert abs(dk.out_position[0] - p0[0] - 0.02) < 1e-9  # Newton found the glitch's pose
    assert dk.track(DT) == TRACK_REFUSED
    t = dk.tracking
    assert t[2] < 0 and t[5] == pytest.approx(0.02 - 3 * 0.05 * DT, rel=1e-6)
    p_est, _ = dk.estimate
    p_cert, _, _ = dk.certified_pose
    np.testing.assert_array_equal(p_est, p_cert)
    assert np.abs(p_cert - (p0 + v * DT * 3)).max() < 1e-12
    assert dk.solve_into(good[5]) == 0 and dk.track(2 * DT) == TRACK_CERTIFIED
    assert dk.tracking[7] == 2 * DT
    assert dk.tracking[3] == pytest.approx(2 * 0.05 * DT + VMAX[0] * 2 * DT, rel=1e-6)


@pytest.mark.parametrize('backend', BACKENDS)
def test_accept_uncertified_keeps_the_refused_estimate(backend):
    dk = DirectKinematics(G, backend=backend, velocity_max=VMAX, accept_uncertified=True)
    assert dk.start(leg_lengths(G, G.home_position, G.home_rotation)).certified
    far = G.home_position + np.array([0.02, 0.0, 0.0])
    assert dk.solve_into(leg_lengths(G, far, G.home_rotation)) == 0
    assert dk.track(DT) == TRACK_REFUSED
    p_cert, _, _ = dk.certified_pose
    assert np.abs(p_cert - far).max() < 1e-12  # the next test is about the estimate kept


def _stream():
    """A random walk at the speed limits, a glitch and the singular crossing: every branch."""
    rng = np.random.default_rng(4)
    p, w = G.home_position.copy(), np.zeros(3)
    rho = []
    for _ in range(200):
        p = p + rng.uniform(-1, 1, 3) * 0.08 * DT
        w = w + rng.uniform(-1, 1, 3) * 0.6 * DT
        rho.append(leg_lengths(G, p, exp_so3(w)))
    rho[120] = leg_lengths(G, p + np.array([0.0, 0.015, 0.0]), exp_so3(w))
    return np.array(rho)


def test_compiled_and_numpy_backends_give_the_same_certificate():
    rho = _stream()
    runs = {}
    for backend in BACKENDS:
        dk = DirectKinematics(G, backend=backend, velocity_max=VMAX)
        assert dk.start(rho[0]).certified
        rows = []
        elapsed = DT
        for r in rho:
            assert dk.solve_into(r) == 0
            v = dk.track(elapsed)
            elapsed = DT if v == TRACK_CERTIFIED else elapsed + DT
            rows.append(dk.tracking.copy())
        runs[backend] = np.array(rows)
    a, b = runs['compiled'], runs['numpy']
    np.testing.assert_array_equal(a[:, 1], b[:, 1])  # the verdicts
    assert np.sum(a[:, 1] == TRACK_REFUSED) == 1
    np.testing.assert_allclose(a[:, [0, 2, 3, 4, 5, 7]], b[:, [0, 2, 3, 4, 5, 7]], rtol=1e-9)
    np.testing.assert_allclose(a[:, 6], b[:, 6], atol=1e-12)  # angles near 0: absolute
    # The compiled stream loop gives the per-call numbers.
    dk = DirectKinematics(G, velocity_max=VMAX)
    assert dk.start(rho[0]).certified
    codes = np.zeros((len(rho), 2), np.int64)
    out = np.zeros((len(rho), dkc.TRACK_LEN))
    dkc.dk_track_stream(dk._buf, np.ascontiguousarray(rho), DT, codes, out)
    np.testing.assert_array_equal(codes[:, 1], a[:, 1])
    np.testing.assert_array_equal(out, a)


def test_start_continues_from_home_and_what_track_needs():
    p, R = G.home_position + np.array([0.012, 0.0, 0.002]), exp_so3(np.array([0.0, 0.05, 0.0]))
    rho = leg_lengths(G, p, R)
    dk = DirectKinematics(G, velocity_max=VMAX)
    assert dk.solve_into(rho) == 0 and dk.track(DT) == TRACK_NO_START
    dk.reset()
    short = dk.start(rho, max_steps=2)
    assert not short.certified and 'steps' in short.reason and 0 < short.t < 1
    np.testing.assert_array_equal(dk.estimate[0], G.home_position)  # unchanged on failure
    assert not dk.certified_pose[2]
    result = dk.start(rho)
    assert result.certified and result.steps >= 2
    p_cert, R_cert, valid = dk.certified_pose
    assert valid and np.abs(p_cert - p).max() < 1e-9 and angle(R_cert, R) < 1e-9
    assert dk.solve_into(rho) == 0 and dk.track(0.0) == TRACK_CERTIFIED
    with pytest.raises(DKInputError, match='dt'):
        dk.track(-1e-3)
    # No speed bound, or no certification: the test is off.
    assert DirectKinematics(G).solve_into(rho) == 0
    off = DirectKinematics(G)
    off.solve_into(rho)
    assert off.track(DT) == TRACK_OFF and not off.tracking_configured
    uncert = DirectKinematics(G, velocity_max=VMAX, certify=False)
    uncert.solve_into(rho)
    assert uncert.track(DT) == TRACK_OFF
    # The start keeps the start pose's assembly mode: lengths measured across the singularity
    # are (nearly) those of the mirror pose on the start's side, and that is what it certifies.
    near = DirectKinematics(G, velocity_max=VMAX)
    start_pose = (G.home_position, rot_z(PHI_S + 0.01))
    near.reset(*start_pose)
    across = rot_z(PHI_S - 0.01)
    result = near.start(leg_lengths(G, G.home_position, across))
    assert result.certified
    _, R_start, _ = near.certified_pose
    sign = np.sign(np.linalg.det(inverse_jacobian(G, G.home_position, R_start)))
    assert sign == np.sign(np.linalg.det(inverse_jacobian(G, *start_pose)))
    assert sign != np.sign(np.linalg.det(inverse_jacobian(G, G.home_position, across)))


def test_the_fused_observer_tick_does_the_same_check():
    """ros/loop_kernels.observe (CDR bytes in, the pose and twist messages out) refuses and
    certifies exactly like the numpy reference solver on the same stream (the plant's encoder
    writes the bytes: the fused tick reads the loop's own layout)."""
    rho = _stream()
    stamps = (np.arange(len(rho)) + 1) * 1_000_000
    reference = DirectKinematics(G, backend='numpy', velocity_max=VMAX)
    fused = DirectKinematics(G, velocity_max=VMAX)
    js, writer = cv.JS3, cv.PoseWriter()
    last = np.full(2, -1, dtype=np.int64)
    twist = np.zeros(6)
    pose_t, twist_t = writer.pose, writer.twist
    args = (
        js.const, js.spans, js.stamp, js.offsets[0], js.offsets[1], last, 10**10,
        fused._buf, twist,
        pose_t.view, pose_t.stamp, pose_t.offset, twist_t.view, twist_t.stamp, twist_t.offset,
    )  # fmt: skip
    ref_last = -1
    for k, (stamp, r) in enumerate(zip(stamps, rho, strict=True)):
        data = js.encode(int(stamp), position=r, velocity=np.zeros(6), effort=np.zeros(6))
        code, got = lk.observe(lk.as_bytes_view(data), *args)
        assert got == stamp
        if k == 0:  # no certified pose yet: the node runs the start
            assert code == lk.NO_START
            assert fused.start(r).certified and reference.start(r).certified
            last[1] = ref_last = stamp
            code, got = lk.observe(lk.as_bytes_view(data), *args)
        assert reference.solve_into(r) == 0
        verdict = reference.track((stamp - ref_last) * 1e-9)
        if verdict == TRACK_CERTIFIED:
            ref_last = stamp
            assert code == dkc.CONVERGED
            p, R = cv.pose_from_cdr(bytes(pose_t.buf))[2:]
            assert np.abs(p - reference.out_position).max() < 1e-12
            assert angle(R, reference.out_rotation) < 1e-9
        else:
            assert verdict == TRACK_REFUSED and code == lk.UNCERTIFIED
        np.testing.assert_allclose(
            fused.tracking[[0, 2, 3, 4, 7]],
            reference.tracking[[0, 2, 3, 4, 7]],
            rtol=1e-9,
            atol=1e-15,
        )
    assert last[1] == ref_last and last[0] == stamps[-1]

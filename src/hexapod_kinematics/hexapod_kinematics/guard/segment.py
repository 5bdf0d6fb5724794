"""Exact check of a straight segment at constant orientation (Merlet §7.7.1, seed L4699-4763).

C moves on OC = OM1 + λ M1M2, λ ∈ [0, 1] (eq. 7.8), with the orientation R fixed, so every leg
vector is affine in λ: AB_i(λ) = AM1 + CB_i + λ M1M2 (eq. 7.9, CB_i = R CB_i,r constant).

* **Leg lengths**, eq. 7.11 (correct as printed; eq. 7.10's last term must read 2 AO·CB, not
  2 OA·CB, digest §8 item 17): ρ_i²(λ) = a λ² + b λ + c with a = ‖M1M2‖², b = 2 (AM1 + CB)·M1M2,
  c = ‖AM1 + CB‖². Too long where aλ² + bλ + c − ρ_max² > 0 (eq. 7.12): outside the roots, and
  since ρ² is convex, never inside [0, 1] if both ends are short enough (Ex. 7.13). Too short
  where aλ² + bλ + c − ρ_min² < 0 (eq. 7.13): between the roots.
* **Joint cones** (the guard's joint model): the set of vectors within a half-angle ≤ π/2 of an
  axis is a convex cone; AB_i(λ) (base joint) and −AB_i(λ) (platform joint, axis R m_i fixed
  here) are affine in λ, so the λ-set inside each cone is an interval: if both ends are inside,
  the whole segment is, and the largest angle along it is at an end. Exact, no sampling.
* **Pyramid faces** (the book's model, eq. 7.14-7.15, optional here): AB·n_k ≤ 0 is linear in λ;
  eq. 7.15 as printed has M2M1 where (7.8) gives M1M2 (digest §8 item 18), corrected here.
* **Assembly mode**: det J⁻¹(λ) = P(λ)/Πρ_i(λ) with P(λ) = det[AB_i(λ), CB_i × AB_i(λ)]. The λ
  parts of the rows are (M1M2, CB_i × M1M2) = (u, −û CB_i): they span at most 1 + rank(û) = 3
  dimensions, so P is a polynomial of degree ≤ 3 in λ (cf. the cubic structure of seed L3226).
  The sign of det J⁻¹ is constant on the segment iff the cubic P has no root in [0, 1].
* **Workspace**: a cylinder or box is convex and the tilt/torsion are constant: the segment is
  inside iff its ends are.

Leg interference, the conditioning index and the static forces have no closed form along the
segment; ``validate_path`` certifies them with its Lipschitz bounds (same hypotheses, seed L4759).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from hexapod_kinematics.guard import kernel as kn
from hexapod_kinematics.guard.config import GuardConfig

Interval = tuple[float, float]


def stroke_quadratics(config_or_geometry, M1, M2, R) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(a, b, c), each (6,): ρ_i²(λ) = a λ² + b_i λ + c_i along M1 → M2 at orientation R
    (Merlet eq. 7.11). M1, M2 (3,) m, base frame."""
    geometry = getattr(config_or_geometry, 'geometry', config_or_geometry)
    M1 = np.asarray(M1, dtype=float)
    u = np.asarray(M2, dtype=float) - M1  # M1M2
    w = M1 + geometry.platform_points @ np.asarray(R, float).T - geometry.base_points  # AM1 + CB
    a = np.full(6, float(u @ u))
    b = 2.0 * (w @ u)
    c = np.einsum('ij,ij->i', w, w)
    return a, b, c


def _quadratic_roots(a: float, b: float, c: float) -> tuple[float, float] | None:
    """Real roots x1 ≤ x2 of a x² + b x + c (a ≥ 0), numerically stable; None if none."""
    if a == 0.0:
        if b == 0.0:
            return None
        r = -c / b
        return (r, r)
    disc = b * b - 4.0 * a * c
    if disc < 0.0:
        return None
    sq = math.sqrt(disc)
    q = -0.5 * (b + math.copysign(sq, b))
    r1 = q / a
    r2 = c / q if q != 0.0 else r1
    return (min(r1, r2), max(r1, r2))


def _clip(lo: float, hi: float) -> Interval | None:
    lo, hi = max(lo, 0.0), min(hi, 1.0)
    return (lo, hi) if lo <= hi else None


def too_long_intervals(a: float, b: float, c: float, rho_max: float) -> list[Interval]:
    """λ-intervals of [0, 1] where ρ > ρ_max (Merlet eq. 7.12): ]−∞, x1[ ∪ ]x2, +∞[ ∩ [0, 1].

    a = 0 only for a segment of zero length (then b = 0 too): ρ is constant."""
    if a == 0.0:
        return [(0.0, 1.0)] if c > rho_max**2 else []
    roots = _quadratic_roots(a, b, c - rho_max**2)
    if roots is None:
        return [(0.0, 1.0)]  # no real root: f > 0 everywhere, the whole segment is too long
    x1, x2 = roots
    out = []
    if x1 > 0.0:
        out.append((0.0, min(x1, 1.0)))
    if x2 < 1.0:
        out.append((max(x2, 0.0), 1.0))
    if len(out) == 2 and out[0][1] >= out[1][0]:
        out = [(0.0, 1.0)]
    return out


def too_short_intervals(a: float, b: float, c: float, rho_min: float) -> list[Interval]:
    """λ-intervals of [0, 1] where ρ < ρ_min (Merlet eq. 7.13): ]x1, x2[ ∩ [0, 1]."""
    if a == 0.0:
        return [(0.0, 1.0)] if c < rho_min**2 else []
    roots = _quadratic_roots(a, b, c - rho_min**2)
    if roots is None:
        return []
    x1, x2 = roots
    lo, hi = max(x1, 0.0), min(x2, 1.0)
    return [(lo, hi)] if lo < hi else []


def stroke_min_margins(a, b, c, rho_min, rho_max) -> np.ndarray:
    """(6,) m: exact min over λ ∈ [0, 1] of min(ρ_i − ρ_min, ρ_max − ρ_i).

    ρ is convex in λ (the norm of an affine map), so max ρ is at an end; min ρ² is at
    λ* = clamp(−b/(2a), 0, 1) (digest §5.1's fast test)."""
    out = np.empty(6)
    for i in range(6):
        r0 = math.sqrt(max(c[i], 0.0))
        r1 = math.sqrt(max(a[i] + b[i] + c[i], 0.0))
        lam = min(max(-b[i] / (2.0 * a[i]), 0.0), 1.0) if a[i] > 0.0 else 0.0
        rmin = math.sqrt(max(a[i] * lam * lam + b[i] * lam + c[i], 0.0))
        rmin = min(rmin, r0, r1)
        out[i] = min(rmin - rho_min[i], rho_max[i] - max(r0, r1))
    return out


def linear_violation_interval(c0: float, c1: float) -> Interval | None:
    """λ-interval of [0, 1] where c0 + λ c1 > 0 (a pyramid face violated, Merlet eq. 7.15)."""
    if c1 == 0.0:
        return (0.0, 1.0) if c0 > 0.0 else None
    root = -c0 / c1
    return _clip(root, math.inf) if c1 > 0.0 else _clip(-math.inf, root)


def inscribed_pyramid_normals(axis, half_angle: float, faces: int) -> np.ndarray:
    """(faces, 3) external unit face normals of the regular pyramid inscribed in the cone of
    ``half_angle`` about ``axis`` (a conservative model of the cone, digest §4.6: the face-centre
    half-angle α' satisfies tan α' = tan α cos(π/N); here the pyramid's edges lie on the cone)."""
    axis = np.asarray(axis, dtype=float)
    axis = axis / np.linalg.norm(axis)
    helper = np.array([1.0, 0.0, 0.0]) if abs(axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(axis, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    edges = []
    for k in range(faces):
        phi = 2.0 * math.pi * k / faces
        edges.append(
            math.cos(half_angle) * axis
            + math.sin(half_angle) * (math.cos(phi) * e1 + math.sin(phi) * e2)
        )
    normals = []
    for k in range(faces):
        nrm = np.cross(edges[k], edges[(k + 1) % faces])
        if nrm @ axis > 0.0:
            nrm = -nrm  # external: the axis is inside the pyramid
        normals.append(nrm / np.linalg.norm(nrm))
    return np.array(normals)


def pyramid_face_intervals(apex, M1, M2, arm, normals) -> list[tuple[int, Interval]]:
    """Faces violated along the segment and where: for the base joint at A (apex) with external
    face normals n_k (base frame), AB(λ)·n_k ≤ 0 must hold (Merlet eq. 7.14), i.e.
    λ M1M2·n_k + (OM1 + AO + CB)·n_k ≤ 0 (eq. 7.15 with M2M1 corrected to M1M2).
    ``arm`` = CB (3,), base frame. Returns [(face, λ-interval), ...]."""
    apex = np.asarray(apex, float)
    M1 = np.asarray(M1, float)
    u = np.asarray(M2, float) - M1
    w = M1 - apex + np.asarray(arm, float)
    out = []
    for k, nk in enumerate(np.asarray(normals, float)):
        iv = linear_violation_interval(float(w @ nk), float(u @ nk))
        if iv is not None:
            out.append((k, iv))
    return out


def assembly_polynomial(config_or_geometry, M1, M2, R) -> np.ndarray:
    """Coefficients (highest degree first, 4 values) of P(λ) = det[AB_i(λ), CB_i × AB_i(λ)], whose
    sign is the sign of det J⁻¹ along the segment (degree ≤ 3, see the module docstring).

    Built by exact interpolation at λ = 0, 1/3, 2/3, 1 (determinants evaluated directly)."""
    geometry = getattr(config_or_geometry, 'geometry', config_or_geometry)
    R = np.asarray(R, float)
    M1 = np.asarray(M1, float)
    u = np.asarray(M2, float) - M1
    arms = geometry.platform_points @ R.T
    nodes = np.array([0.0, 1.0 / 3.0, 2.0 / 3.0, 1.0])
    values = []
    for lam in nodes:
        legs = M1 + lam * u + arms - geometry.base_points
        values.append(np.linalg.det(np.hstack([legs, np.cross(arms, legs)])))
    return np.polyfit(nodes, np.array(values), 3)


def sign_change_roots(coefficients, tol: float = 1e-12) -> list[float]:
    """Real (or near-real, see below) roots in [0, 1] of the polynomial (highest degree first);
    an exactly vanishing polynomial returns [0.0] (singular everywhere)."""
    coeffs = np.asarray(coefficients, dtype=float)
    scale = float(np.max(np.abs(coeffs))) if coeffs.size else 0.0
    if scale == 0.0:
        return [0.0]
    coeffs = coeffs / scale
    nz = np.nonzero(np.abs(coeffs) > 1e-14)[0]
    if nz.size == 0:
        return [0.0]
    coeffs = coeffs[nz[0] :]
    if coeffs.size == 1:
        return []
    roots = np.roots(coeffs)
    # A double (touching) or triple root comes back from np.roots as a complex pair with an
    # imaginary part of order √ε or ∛ε: keep near-real roots (conservative: det ≈ 0 there).
    real = [float(r.real) for r in roots if abs(r.imag) <= 1e-5 * max(1.0, abs(r))]
    return sorted(r for r in real if -tol <= r <= 1.0 + tol)


@dataclasses.dataclass(frozen=True)
class SegmentAnalysis:
    """Exact results of one straight segment.

    exact_min : (K,) float, the exact minimum of each exact slot over λ ∈ [0, 1] (NaN where the
        slot is not exact on a segment: interference, conditioning, static force, actuators).
        For the assembly slot: +0.0 when the sign of det J⁻¹ is certified constant and equal to
        the home sign, −inf otherwise (the exact minimum of σ_min is not computed).
    violations : {slot: [λ-intervals]} where an exact slot is below its stop band.
    first_lambda : the smallest λ of any violation (None if none).
    """

    exact_min: np.ndarray
    violations: dict
    first_lambda: float | None


def analyse_straight_segment(config: GuardConfig, evaluator, M1, M2, R) -> SegmentAnalysis:
    """Exact analysis of the straight segment M1 → M2 at the orientation R (module docstring)."""
    K = kn.K
    exact = np.full(K, np.nan)
    violations: dict[int, list[Interval]] = {}
    thr = config.stop_band
    M1 = np.asarray(M1, float)
    M2 = np.asarray(M2, float)
    R = np.ascontiguousarray(R, dtype=float)
    ends = np.vstack([M1, M2])
    Me, _, _ = evaluator.check_batch(ends, np.stack([R, R]), want_rates=False)
    end_min = Me.min(axis=0)

    def record(slot: int, value: float, intervals: list[Interval] | None = None) -> None:
        exact[slot] = value
        if value < thr[slot]:
            violations[slot] = intervals if intervals else [(0.0, 1.0)]

    def exit_interval(slot: int) -> list[Interval]:
        # The λ-set inside a convex constraint is an interval; if the start is inside, the
        # violation begins where it leaves that interval (bisection on the margin).
        if Me[0, slot] < thr[slot]:
            return [(0.0, 1.0)]
        lo, hi = 0.0, 1.0
        for _ in range(50):
            mid = 0.5 * (lo + hi)
            rep = evaluator.check(M1 + mid * (M2 - M1), R)
            if rep.margins[slot] < thr[slot]:
                hi = mid
            else:
                lo = mid
        return [(hi, 1.0)]

    # Workspace: convex set, constant orientation.
    for slot in (kn.I_POSITION, kn.I_TILT, kn.I_TORSION):
        if math.isfinite(end_min[slot]):
            value = float(end_min[slot])
            record(slot, value, exit_interval(slot) if value < thr[slot] else None)
    # Leg stroke: eq. 7.11-7.13.
    if 'leg_stroke' in config.enabled:
        a, b, c = stroke_quadratics(config, M1, M2, R)
        mins = stroke_min_margins(
            a, b, c, config.geometry.leg_length_min, config.geometry.leg_length_max
        )
        for i in range(6):
            slot = kn.I_STROKE + i
            lo = config.geometry.leg_length_min[i] + thr[slot]
            hi = config.geometry.leg_length_max[i] - thr[slot]
            ivs = too_long_intervals(a[i], b[i], c[i], hi) + too_short_intervals(
                a[i], b[i], c[i], lo
            )
            record(slot, float(mins[i]), sorted(ivs))
    # Joint cones: convex cones, the extreme angle is at an end.
    if 'joint_angle' in config.enabled and config.joint_cones_convex:
        for slot in range(kn.I_BASE_JOINT, kn.I_PAIR):
            value = float(end_min[slot])
            record(slot, value, exit_interval(slot) if value < thr[slot] else None)
    # Assembly mode: sign of the cubic P(λ).
    if 'singularity' in config.enabled:
        coeffs = assembly_polynomial(config, M1, M2, R)
        roots = sign_change_roots(coeffs)
        p0 = np.polyval(coeffs, 0.0)
        if roots:
            record(kn.I_ASSEMBLY, -math.inf, [(roots[0], 1.0)])
        elif np.sign(p0) != config.assembly_sign:
            record(kn.I_ASSEMBLY, -math.inf, [(0.0, 1.0)])
        else:
            exact[kn.I_ASSEMBLY] = 0.0
    first = None
    for ivs in violations.values():
        for lo, _ in ivs:
            first = lo if first is None else min(first, lo)
    return SegmentAnalysis(exact_min=exact, violations=violations, first_lambda=first)

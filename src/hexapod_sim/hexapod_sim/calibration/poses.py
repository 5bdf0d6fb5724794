"""Calibration poses (Merlet §10.6, digest §4.6): N poses inside the guard's workspace, away from
singularities and stroke ends, that maximise the observability index O_1 of the identification
Jacobian, written as a trajectory program (move, settle, measure) the trajectory node runs.

Method:

1. Candidates: poses drawn at random in the guard's workspace (``GuardConfig.from_preset``:
   cylinder or box for C, tilt and torsion bounds), shrunk by ``shrink`` toward the home pose,
   kept if every guard layer accepts them with a margin: no slot of any layer within its warn
   band (so non-singular: the conditioning index stays above its warning level; joints inside
   their cones; legs apart) and every leg ``stroke_margin`` inside its stroke (the machine as
   built differs from the nominal one by its offsets).
2. D-optimal greedy selection (Daney's O_1 = √det(JᵀJ) per leg, as a product over the legs,
   equivalently Borm-Menq's geometric mean of the singular values): starting from the home pose
   (measured anyway while the platform waits for the first move), add the candidate that
   increases Σ_i log det(J_iᵀJ_i) most, by the determinant lemma det(M + j jᵀ) = det M
   (1 + jᵀM⁻¹j); then Fedorov exchanges (swap a chosen pose for a candidate while that raises
   the criterion). The Jacobian is the nominal model's, column-scaled (``identification``).
   Maximisers drift to the workspace edges and toward singularities (digest §4.6): the
   candidate filter of step 1 is what keeps them usable.
3. Order: nearest neighbour from home, each move verified as the trajectory node will
   (``would_accept`` along the straight / geodesic move); a move that is rejected goes through
   home, and a pose that cannot be reached even so is dropped (and reported).

The program (``program_mapping``) follows the schema of ``hexapod_control.trajectory_program``
(a contract: this package may not import that one): ``start_time``, then per pose a ``pose`` step
(position, quaternion) and a ``wait`` of settle + measure seconds, and home at the end.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence

import numpy as np

from hexapod_kinematics.geometry import N_LEGS, RobotPreset
from hexapod_kinematics.guard import Evaluator, GuardConfig, would_accept
from hexapod_kinematics.inverse_kinematics import leg_lengths
from hexapod_kinematics.rotations import log_so3, matrix_to_quaternion, rot_y, rot_z
from hexapod_sim.calibration.identification import (
    Observability,
    PoseSet,
    column_scales,
    identification_jacobian,
    observability,
    parameter_names,
    parameter_vector,
    parameters_per_leg,
)

DEFAULT_TILT = 0.5
"""rad: the tilt range sampled when the workspace does not bound it."""
DEFAULT_TORSION = 0.5
"""rad: the torsion range sampled when the workspace does not bound it."""
TICK_MARGIN = 0.01
"""s added to each move's duration bound: the trajectory node rounds every command up to a tick
(≤ 10 ms at ≥ 100 Hz)."""
REGULARISATION = 1e-6
"""Added to each leg's JᵀJ while it has fewer poses than parameters (greedy start)."""


@dataclasses.dataclass(frozen=True)
class PoseSelection:
    """The chosen poses in program order (home first, then the calibration poses).

    positions (N, 3) m, rotations (N, 3, 3); observability of the full-pose identification at
    these poses (nominal model; home included); candidates drawn / accepted by the guard;
    dropped: poses chosen but unreachable by a validated move; std_per_noise: the worst leg
    parameter standard deviation per unit residual noise (m/m) the design gives.
    """

    positions: np.ndarray
    rotations: np.ndarray
    observability: Observability
    candidates: int
    accepted: int
    dropped: int
    std_per_noise: float

    def __len__(self) -> int:
        return self.positions.shape[0]


def _sample(config: GuardConfig, rng, n: int, shrink: float) -> tuple[np.ndarray, np.ndarray]:
    """``n`` random poses in the guard's workspace shrunk by ``shrink`` toward home."""
    g = config.geometry
    home = g.home_position
    w = config.workspace_params
    if config.workspace_kind == 'cylinder':
        r = w[2] * shrink * np.sqrt(rng.uniform(size=n))
        a = rng.uniform(0.0, 2 * math.pi, n)
        zc, zh = 0.5 * (w[3] + w[4]), 0.5 * (w[4] - w[3]) * shrink
        P = np.column_stack([w[0] + r * np.cos(a), w[1] + r * np.sin(a),
                             rng.uniform(zc - zh, zc + zh, n)])  # fmt: skip
    elif config.workspace_kind == 'box':
        lo, hi = w[:3], w[3:6]
        c, h = 0.5 * (lo + hi), 0.5 * (hi - lo) * shrink
        P = rng.uniform(c - h, c + h, (n, 3))
    else:
        span = 0.1 * float(np.mean(g.stroke)) * shrink
        P = home + rng.uniform(-span, span, (n, 3))
    tilt_max = config.tilt_max if math.isfinite(config.tilt_max) else DEFAULT_TILT
    torsion_max = config.torsion_max if math.isfinite(config.torsion_max) else DEFAULT_TORSION
    tilt = tilt_max * shrink * np.sqrt(rng.uniform(size=n))
    phi = rng.uniform(-math.pi, math.pi, n)
    sigma = rng.uniform(-torsion_max * shrink, torsion_max * shrink, n)
    # Bonev's tilt-and-torsion form R = Rz(φ) Ry(θ) Rz(σ − φ) (the guard's convention).
    Rs = np.array(
        [rot_z(f) @ rot_y(t) @ rot_z(s - f) @ g.home_rotation
         for f, t, s in zip(phi, tilt, sigma, strict=True)]
    )  # fmt: skip
    return P, Rs


def candidate_poses(
    preset: RobotPreset,
    count: int,
    rng,
    *,
    shrink: float = 0.9,
    stroke_margin: float = 2e-3,
    config: GuardConfig | None = None,
) -> tuple[np.ndarray, np.ndarray, int]:
    """(P (K, 3), Rs (K, 3, 3), drawn): up to ``count`` poses the guard accepts with margin (no
    slot within its warn band, legs ``stroke_margin`` m inside their stroke)."""
    config = GuardConfig.from_preset(preset) if config is None else config
    g = preset.geometry
    ev = Evaluator(config)
    lo = g.leg_length_min + stroke_margin
    hi = g.leg_length_max - stroke_margin
    keep_p, keep_R, drawn = [], [], 0
    for _ in range(20):
        P, Rs = _sample(config, rng, count, shrink)
        drawn += count
        for p, R in zip(P, Rs, strict=True):
            L = leg_lengths(g, p, R)
            if np.any(lo > L) or np.any(hi < L):
                continue
            report = ev.check(p, R)
            if not report.ok or np.any(report.margins < config.warn_band):
                continue
            keep_p.append(p)
            keep_R.append(R)
            if len(keep_p) == count:
                return np.array(keep_p), np.array(keep_R), drawn
    if not keep_p:
        raise ValueError(
            f'no pose in the workspace of {preset.name} passes the guard with margin '
            f'(stroke margin {stroke_margin} m, shrink {shrink})'
        )
    return np.array(keep_p), np.array(keep_R), drawn


def _leg_rows(preset: RobotPreset, P, Rs, model: int) -> np.ndarray:
    """(K, 6, k) each candidate's scaled Jacobian row for each leg (nominal model)."""
    k = parameters_per_leg(model)
    g = preset.geometry
    readings = np.array(
        [g.readings_from_lengths(leg_lengths(g, p, R)) for p, R in zip(P, Rs, strict=True)]
    )
    fake = PoseSet(P, Rs, np.ones(len(P), bool), readings)
    J = identification_jacobian(parameter_vector(g, k), fake, k) * column_scales(model, readings)
    rows = np.empty((len(P), N_LEGS, k))
    for i in range(N_LEGS):
        rows[:, i, :] = J[i::N_LEGS, i * k : (i + 1) * k]
    return rows


def _criterion(rows: np.ndarray, chosen: Sequence[int]) -> float:
    k = rows.shape[2]
    total = 0.0
    for i in range(N_LEGS):
        Ji = rows[list(chosen), i, :]
        total += np.linalg.slogdet(Ji.T @ Ji + REGULARISATION * np.eye(k))[1]
    return total


def _greedy(rows: np.ndarray, n: int, first: int) -> list[int]:
    K, _, k = rows.shape
    chosen = [first]
    M = np.array([np.outer(rows[first, i], rows[first, i]) + REGULARISATION * np.eye(k)
                  for i in range(N_LEGS)])  # fmt: skip
    while len(chosen) < min(n, K):
        gain = np.zeros(K)
        for i in range(N_LEGS):
            Minv = np.linalg.inv(M[i])
            gain += np.log1p(np.einsum('kj,jl,kl->k', rows[:, i], Minv, rows[:, i]))
        gain[chosen] = -np.inf
        c = int(np.argmax(gain))
        chosen.append(c)
        for i in range(N_LEGS):
            M[i] += np.outer(rows[c, i], rows[c, i])
    return chosen


def _exchange(rows: np.ndarray, chosen: list[int], passes: int = 3) -> list[int]:
    """Fedorov exchange: replace a chosen pose (not the first) by the candidate that raises the
    criterion most, while one does."""
    K, _, k = rows.shape
    chosen = list(chosen)
    best = _criterion(rows, chosen)
    for _ in range(passes):
        improved = False
        for slot in range(1, len(chosen)):
            rest = chosen[:slot] + chosen[slot + 1 :]
            gain = np.zeros(K)
            for i in range(N_LEGS):
                Ji = rows[rest, i, :]
                Minv = np.linalg.inv(Ji.T @ Ji + REGULARISATION * np.eye(k))
                gain += np.log1p(np.einsum('kj,jl,kl->k', rows[:, i], Minv, rows[:, i]))
            gain[rest] = -np.inf
            c = int(np.argmax(gain))
            trial = [*rest[:slot], c, *rest[slot:]]
            value = _criterion(rows, trial)
            if value > best + 1e-9:
                chosen, best, improved = trial, value, True
        if not improved:
            break
    return chosen


def _move_cost(p0, R0, p1, R1) -> float:
    """~ seconds of a move: translation at 0.05 m/s, rotation at 0.5 rad/s (for ordering)."""
    return float(np.linalg.norm(p1 - p0)) / 0.05 + float(np.linalg.norm(log_so3(R1 @ R0.T))) / 0.5


def _order(P, Rs, config: GuardConfig, home) -> tuple[list[tuple[np.ndarray, np.ndarray]], int]:
    """Program order from home: nearest neighbour, every move verified by ``would_accept``;
    unreachable poses go through home or are dropped. Returns (poses incl. vias, dropped)."""
    ev = Evaluator(config)
    remaining = list(range(len(P)))
    current = home
    out, dropped = [], 0

    def ok(a, b) -> bool:
        return would_accept(config, (b[0], b[1]), current_pose=(a[0], a[1]), evaluator=ev).accepted

    while remaining:
        remaining.sort(key=lambda j: _move_cost(current[0], current[1], P[j], Rs[j]))
        j = remaining.pop(0)
        target = (P[j], Rs[j])
        if ok(current, target):
            out.append(target)
            current = target
        elif ok(current, home) and ok(home, target):
            out += [home, target]
            current = target
        else:
            dropped += 1
    if not ok(current, home):
        raise ValueError('the last calibration pose cannot move back home')
    return out, dropped


def select_poses(
    preset: RobotPreset,
    n_poses: int = 24,
    *,
    model: int = 42,
    candidates: int = 2000,
    seed: int = 0,
    shrink: float = 0.9,
    stroke_margin: float = 2e-3,
) -> PoseSelection:
    """``n_poses`` calibration poses (besides home) for ``preset`` (module docstring)."""
    k = parameters_per_leg(model)
    if n_poses < k:
        raise ValueError(f'n_poses: need at least {k} for the {model}-parameter model')
    config = GuardConfig.from_preset(preset)
    g = preset.geometry
    rng = np.random.default_rng(seed)
    P, Rs, drawn = candidate_poses(
        preset, candidates, rng, shrink=shrink, stroke_margin=stroke_margin, config=config
    )
    P = np.vstack([g.home_position[None], P])
    Rs = np.concatenate([g.home_rotation[None], Rs])
    rows = _leg_rows(preset, P, Rs, model)
    chosen = _exchange(rows, _greedy(rows, n_poses + 1, 0))
    home = (g.home_position, g.home_rotation)
    ordered, dropped = _order(P[chosen[1:]], Rs[chosen[1:]], config, home)
    positions = np.array([home[0]] + [p for p, _ in ordered])
    rotations = np.array([home[1]] + [R for _, R in ordered])
    readings = np.array(
        [
            g.readings_from_lengths(leg_lengths(g, p, R))
            for p, R in zip(positions, rotations, strict=True)
        ]
    )
    design = PoseSet(positions, rotations, np.ones(len(positions), bool), readings)
    J = identification_jacobian(parameter_vector(g, k), design, k)
    scales = column_scales(model, readings)
    obs = observability(J * scales, len(positions), parameter_names(model))
    worst = math.inf
    if obs.full_rank:  # the length parameters' std per unit residual noise (m per m)
        worst = 0.0
        for i in range(N_LEGS):
            Ji = J[i::N_LEGS, i * k : (i + 1) * k] * scales[i * k : (i + 1) * k]
            worst = max(worst, float(np.sqrt(np.max(np.diag(np.linalg.inv(Ji.T @ Ji))[:7]))))
    return PoseSelection(
        positions=positions,
        rotations=rotations,
        observability=obs,
        candidates=drawn,
        accepted=len(P) - 1,
        dropped=dropped,
        std_per_noise=worst,
    )


# --- the program -------------------------------------------------------------------------------


def move_duration_bound(p0, R0, p1, R1, motion: dict) -> float:
    """s, an upper bound on a rest-to-rest jerk-limited move, phase-synchronised on (p, φ) (every
    axis follows one profile s(t) ∈ [0, 1] scaled by its distance Δ_k): with the preset's
    ``motion`` limits per axis, s̈ and its derivatives are bounded by v_s = min v_k/|Δ_k|, a_s, j_s
    likewise, and a 1-D profile over 1 takes at most 1/v_s + v_s/a_s + a_s/j_s."""
    delta = np.abs(np.concatenate([np.asarray(p1) - p0, log_so3(np.asarray(R1) @ R0.T)]))
    v = np.asarray(motion.get('velocity_max', [0.05] * 3 + [0.5] * 3), dtype=float)
    a = np.asarray(motion.get('acceleration_max', [0.5] * 3 + [5.0] * 3), dtype=float)
    j = np.asarray(motion.get('jerk_max', [10.0] * 3 + [100.0] * 3), dtype=float)
    v, a, j = (np.broadcast_to(x, (6,)) for x in (v, a, j))
    moving = delta > 0.0
    if not np.any(moving):
        return 0.0
    vs, as_, js = (float(np.min(x[moving] / delta[moving])) for x in (v, a, j))
    return 1.0 / vs + vs / as_ + as_ / js


def program_mapping(
    selection: PoseSelection,
    preset: RobotPreset,
    *,
    settle: float = 0.3,
    measure: float = 0.3,
    start_time: float = 0.5,
) -> tuple[dict, float]:
    """(program mapping, end time bound s): the trajectory program of ``selection``
    (``hexapod_control.trajectory_program`` schema), and an upper bound on when its last step
    ends (``move_duration_bound`` + ``TICK_MARGIN`` a move)."""
    if settle < 0.0 or measure <= 0.0 or start_time < 0.0:
        raise ValueError('settle >= 0, measure > 0 and start_time >= 0 (s)')
    motion = dict(preset.raw.get('motion') or {})
    steps = []
    t = start_time
    P, Rs = selection.positions, selection.rotations
    targets = [(P[j], Rs[j]) for j in range(1, len(P))] + [(P[0], Rs[0])]
    previous = (P[0], Rs[0])
    for p, R in targets:
        q = matrix_to_quaternion(R)
        steps.append({'pose': {'position': [round(float(x), 9) for x in p],
                               'quaternion': [float(x) for x in q]}})  # fmt: skip
        steps.append({'wait': float(settle + measure)})
        t += move_duration_bound(previous[0], previous[1], p, R, motion) + TICK_MARGIN
        t += settle + measure
        previous = (p, R)
    return {'start_time': float(start_time), 'steps': steps}, t

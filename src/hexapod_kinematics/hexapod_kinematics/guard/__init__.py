"""Singularity and workspace guard (Merlet ch. 6-8): layered limits, validate-before-move, and a
runtime guard that brakes to a controlled stop. Core only: no ROS imports.

Layers (stable names, fixed order): ``workspace``, ``leg_stroke``, ``joint_angle``,
``leg_interference``, ``singularity``, ``actuator_limits`` (plus ``input`` for malformed commands).

* ``GuardConfig.from_preset(preset)``: the limits; ``Evaluator(config).check(p, q, twist, acc)``:
  every layer at one pose (``GuardReport``: per-layer margins, first violation, warn flags).
* ``validate_path(config, path)``, ``validate_pose``, ``would_accept``: verify a whole planned
  motion before it starts (exact on straight segments, Lipschitz-certified elsewhere).
* ``RuntimeGuard(config).update(t, reference, measured_pose)``: pass, or brake, latch, ``reset``.
"""

from hexapod_kinematics.guard.config import (
    INPUT,
    LAYER_BITS,
    LAYERS,
    GuardConfig,
    GuardConfigError,
)
from hexapod_kinematics.guard.layers import (
    Evaluator,
    GuardInputError,
    GuardReport,
    LayerResult,
    Margin,
    evaluate,
)
from hexapod_kinematics.guard.runtime import BrakeProfile, Fault, GuardState, RuntimeGuard
from hexapod_kinematics.guard.segment import SegmentAnalysis, analyse_straight_segment
from hexapod_kinematics.guard.validate import (
    GeodesicPath,
    LayerSummary,
    ValidationResult,
    Violation,
    validate_path,
    validate_pose,
    would_accept,
)

__all__ = [
    'INPUT',
    'LAYERS',
    'LAYER_BITS',
    'BrakeProfile',
    'Evaluator',
    'Fault',
    'GeodesicPath',
    'GuardConfig',
    'GuardConfigError',
    'GuardInputError',
    'GuardReport',
    'GuardState',
    'LayerResult',
    'LayerSummary',
    'Margin',
    'RuntimeGuard',
    'SegmentAnalysis',
    'ValidationResult',
    'Violation',
    'analyse_straight_segment',
    'evaluate',
    'validate_path',
    'validate_pose',
    'would_accept',
]

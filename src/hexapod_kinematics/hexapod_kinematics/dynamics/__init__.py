"""The dynamic model of the machine: the closed-chain Pinocchio model or the book's analytic one.

Part of the model of the machine, like the geometry: the controller builds one from its copy of
the inertial parameters (which may differ from the plant's: that is what the payload-mismatch
tests exercise) and the plant integrates the same code with the true parameters.

- ``closed_chain``: ``ClosedChainModel``, Pinocchio 4 closed chain (legs as two bodies each).
- ``merlet``: ``MerletModel``, Merlet §9.3 (legs massless with transverse inertia J_i).
- ``kernels``: their compiled kernels (the primitives are in ``hexapod_kinematics.primitives``).
"""

from __future__ import annotations

from hexapod_kinematics.geometry import RobotPreset

MODELS = ('pinocchio', 'merlet')


def build_model(
    kind: str, preset: RobotPreset, payload_mass: float | None = None, payload_com=None
):
    """``'pinocchio'``: ``closed_chain.ClosedChainModel`` (legs as two bodies each, exact);
    ``'merlet'``: ``merlet.MerletModel`` (legs massless with transverse inertia J_i about their
    base joint, Merlet §9.3), both with the given payload estimate."""
    payload = preset.payload.with_mass(
        preset.payload.mass if payload_mass is None else payload_mass, payload_com
    )
    if kind == 'pinocchio':
        from hexapod_kinematics.dynamics.closed_chain import ClosedChainModel

        return ClosedChainModel(preset, payload=payload)
    if kind == 'merlet':
        from hexapod_kinematics.dynamics.merlet import MerletModel

        return MerletModel.from_preset(preset, payload=payload)
    raise ValueError(f'controller.model must be one of {MODELS}, got {kind!r}')

"""The controller's own dynamic model: the closed-chain Pinocchio model or the book's analytic one.

Built from the controller's copy of the inertial parameters, which may differ from the plant's
(that is what the payload-mismatch tests exercise). Both models come from hexapod_sim, where the
plant uses the same code with the true parameters.
"""

from __future__ import annotations

from hexapod_kinematics.geometry import RobotPreset

MODELS = ('pinocchio', 'merlet')


def build_model(
    kind: str, preset: RobotPreset, payload_mass: float | None = None, payload_com=None
):
    """``'pinocchio'``: hexapod_sim.model.ClosedChainModel (legs as two bodies each, exact);
    ``'merlet'``: hexapod_sim.merlet_dynamics.MerletModel (legs massless with transverse inertia
    J_i about their base joint, Merlet §9.3), both with the given payload estimate."""
    payload = preset.payload.with_mass(
        preset.payload.mass if payload_mass is None else payload_mass, payload_com
    )
    if kind == 'pinocchio':
        from hexapod_sim.model import ClosedChainModel

        return ClosedChainModel(preset, payload=payload)
    if kind == 'merlet':
        from hexapod_sim.merlet_dynamics import MerletModel

        return MerletModel.from_preset(preset, payload=payload)
    raise ValueError(f'controller.model must be one of {MODELS}, got {kind!r}')

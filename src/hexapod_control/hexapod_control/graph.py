"""The node graph, written once: the venv launcher (``bringup``) and the ROS launch file
(``launch/hexapod.launch.py``) both read this list.

Each entry names the ROS package, the executable (= node name = module, STYLE.md), and the node
class that the composed layout instantiates in one process.
"""

from __future__ import annotations

import dataclasses
import importlib

DEFAULT_NAMESPACE = 'hexapod'
DEFAULT_PARAMS = 'hexapod.yaml'


@dataclasses.dataclass(frozen=True)
class NodeSpec:
    """One node of the graph."""

    package: str
    executable: str
    module: str
    cls: str
    drives_time: bool = False
    """True for the plant: in the composed layout its ``run(executor)`` is the process's loop."""

    @property
    def name(self) -> str:
        return self.executable

    def node_class(self):
        """Import and return the node class (for the composed layout)."""
        return getattr(importlib.import_module(self.module), self.cls)


GRAPH: tuple[NodeSpec, ...] = (
    NodeSpec(
        'hexapod_kinematics',
        'dk_observer',
        'hexapod_kinematics.nodes.dk_observer',
        'DirectKinematicsObserver',
    ),
    NodeSpec(
        'hexapod_control', 'controller', 'hexapod_control.nodes.controller', 'ControllerNode'
    ),
    NodeSpec('hexapod_kinematics', 'ik', 'hexapod_kinematics.nodes.ik', 'InverseKinematicsNode'),
    NodeSpec('hexapod_kinematics', 'guard', 'hexapod_kinematics.nodes.guard', 'GuardNode'),
    NodeSpec(
        'hexapod_control', 'trajectory', 'hexapod_control.nodes.trajectory', 'TrajectoryNode'
    ),
    NodeSpec('hexapod_sim', 'plant', 'hexapod_sim.nodes.plant', 'PlantNode', drives_time=True),
)
"""Start order: consumers first, the plant (which waits for the loop to close) last."""


def select(names: str | None = None, without: str | None = None) -> tuple[NodeSpec, ...]:
    """The graph restricted to comma-separated ``names`` and/or minus ``without``."""
    known = {s.name for s in GRAPH}
    chosen = (
        [s.strip() for s in names.split(',') if s.strip()] if names else [s.name for s in GRAPH]
    )
    dropped = {s.strip() for s in without.split(',') if s.strip()} if without else set()
    unknown = (set(chosen) | dropped) - known
    if unknown:
        raise ValueError(f'unknown node(s) {sorted(unknown)}; the graph has {sorted(known)}')
    return tuple(s for s in GRAPH if s.name in chosen and s.name not in dropped)

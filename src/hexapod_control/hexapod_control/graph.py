"""The node graph, written once: the venv launcher (``bringup``) and the ROS launch file
(``launch/hexapod.launch.py``) both read this list.

Each entry names the ROS package, the executable (= node name = module, STYLE.md), and the node
class that the composed layout instantiates in one process. The extras (the live view) start
only when asked for (``bringup --with foxglove``, ``with:=foxglove``) and always in a process of
their own, never on the loop's executor.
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
    extra: bool = False
    """An optional extra: started only when asked for (``--with``), in a process of its own in
    every layout, and its failure is reported without stopping the loop."""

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
    NodeSpec(
        'hexapod_control', 'foxglove', 'hexapod_control.nodes.foxglove', 'FoxgloveNode', extra=True
    ),
)
"""The loop's nodes in start order (consumers first, the plant, which waits for the loop to
close, last), then the extras."""

EXTRAS = tuple(s.name for s in GRAPH if s.extra)


def _names(text: str | None) -> list[str]:
    return [s.strip() for s in text.split(',') if s.strip()] if text else []


def select(
    names: str | None = None, without: str | None = None, extras: str | None = None
) -> tuple[NodeSpec, ...]:
    """The loop's nodes restricted to comma-separated ``names`` and/or minus ``without``, plus
    the comma-separated ``extras`` (``--with``)."""
    known = {s.name for s in GRAPH if not s.extra}
    chosen = _names(names) or sorted(known)
    dropped = set(_names(without))
    unknown = (set(chosen) | dropped) - known
    if unknown:
        raise ValueError(f'unknown node(s) {sorted(unknown)}; the graph has {sorted(known)}')
    added = set(_names(extras))
    if added - set(EXTRAS):
        raise ValueError(
            f'unknown extra(s) {sorted(added - set(EXTRAS))}; --with takes {list(EXTRAS)}'
        )

    def wanted(spec: NodeSpec) -> bool:
        if spec.extra:
            return spec.name in added
        return spec.name in chosen and spec.name not in dropped

    return tuple(s for s in GRAPH if wanted(s))

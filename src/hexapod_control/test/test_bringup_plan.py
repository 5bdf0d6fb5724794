"""How bringup lays the graph out over processes and cores (no processes started)."""

from __future__ import annotations

import os

import pytest

from hexapod_control.bringup import plan_processes
from hexapod_control.graph import GRAPH, select


def test_processes_layout_is_one_process_per_node_and_unpinned():
    plans = plan_processes('processes', GRAPH)
    assert [p.name for p in plans] == [s.name for s in GRAPH]
    assert all(len(p.specs) == 1 and p.cpus is None for p in plans)


def test_split_layout_is_the_stack_and_the_plant_on_a_core_each(monkeypatch):
    monkeypatch.setattr(os, 'sched_getaffinity', lambda _pid: {0, 1})
    stack, plant = plan_processes('split', GRAPH)
    assert plant.name == 'plant' and [s.name for s in plant.specs] == ['plant']
    assert {s.name for s in stack.specs} == {
        'trajectory', 'guard', 'ik', 'dk_observer', 'controller',
    }  # fmt: skip
    assert plant.cpus == {0} and stack.cpus == {1}
    unpinned = plan_processes('split', GRAPH, pin='none')
    assert all(p.cpus is None for p in unpinned)


@pytest.mark.parametrize('cores', [{0}, {3}])
def test_split_layout_on_one_core_pins_nothing(monkeypatch, cores):
    monkeypatch.setattr(os, 'sched_getaffinity', lambda _pid: cores)
    assert all(p.cpus is None for p in plan_processes('split', GRAPH))


def test_split_layout_keeps_a_selection():
    plans = plan_processes('split', select(without='guard'), pin='none')
    assert 'guard' not in {s.name for p in plans for s in p.specs}

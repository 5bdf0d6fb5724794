"""How bringup lays the graph out over processes and cores (no processes started)."""

from __future__ import annotations

import os

import pytest

from hexapod_control.bringup import plan_processes
from hexapod_control.graph import GRAPH, select


def test_processes_layout_is_one_process_per_node_and_unpinned():
    plans = plan_processes('processes', GRAPH)
    assert [p.name for p in plans] == [s.name for s in GRAPH if not s.extra]  # extras beside
    assert all(len(p.specs) == 1 and p.cpus is None for p in plans)
    assert 'foxglove' in {s.name for s in GRAPH if s.extra}
    split = plan_processes('split', GRAPH)
    assert not any(s.extra for p in split for s in p.specs)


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


# --- the failure policy (hexapod_control.supervision) ---------------------------------------


def test_a_dead_node_stops_the_graph_without_respawn_and_names_how_it_died():
    from hexapod_control.supervision import STOP, Supervisor

    s = Supervisor({'plant'})
    d = s.exited('controller', -9, 10.0)
    assert d.action == STOP and d.code == 1
    assert (
        d.message
        == 'node controller killed by SIGKILL; stopping the graph (--respawn restarts it)'
    )
    assert s.exited('ik', 3, 0.0).message.startswith('node ik exited with code 3')


def test_respawn_restarts_a_node_after_the_delay_at_most_max_times():
    from hexapod_control.supervision import RESPAWN, STOP, Supervisor

    s = Supervisor({'plant'}, respawn=True, max_respawns=2, delay_s=0.5)
    for i in (1, 2):
        d = s.exited('dk_observer', -9, 10.0 * i)
        assert d.action == RESPAWN and d.at == 10.0 * i + 0.5 and f'({i} of 2)' in d.message
        assert s.due(10.0 * i + 0.4) == [] and s.due(10.0 * i + 0.5) == ['dk_observer']
        assert s.due(10.0 * i + 1.0) == []  # once
    d = s.exited('dk_observer', 1, 40.0)
    assert d.action == STOP and 'after 2 respawns' in d.message and d.code == 1


def test_the_clock_is_never_respawned_and_its_normal_end_ends_the_graph():
    from hexapod_control.supervision import END, STOP, Supervisor

    s = Supervisor({'plant'}, respawn=True)
    assert s.exited('plant', 0, 1.0).action == END
    d = s.exited('plant', -9, 1.0)
    assert d.action == STOP and d.code == 1 and "graph's clock: never respawned" in d.message
    d = s.exited('plant', 2, 1.0)  # a configuration error keeps its code
    assert d.code == 2 and 'configuration error' in d.message
    with pytest.raises(ValueError):
        Supervisor({'plant'}, max_respawns=-1)

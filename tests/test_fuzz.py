"""The seeded fuzzer (bench/fuzz_graph.py) against the running graph at 200 messages per input
(issue 11, "Fuzz"; ``make fuzz`` runs it at 1,000): malformed and boundary messages on every
input topic and service, then no node exited, no end stop, the true pose inside the strokes,
every command answered by a status, and a final valid command tracked."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

pytestmark = pytest.mark.system
ROOT = Path(__file__).resolve().parents[1]


def _fuzzer():
    spec = importlib.util.spec_from_file_location('fuzz_graph', ROOT / 'bench' / 'fuzz_graph.py')
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_graph_survives_200_fuzzed_messages_per_input(ros_env, tmp_path):
    fuzz = _fuzzer()
    report = fuzz.run(ros_env, per_input=200, seed=7, workdir=tmp_path)
    table = fuzz.table(report)
    print(table)
    assert report['messages'] + report['refused_by_sender'] >= 200 * len(fuzz.INPUTS) - 10, table
    assert report['node_exits'] == 0 and report['graph_alive'], table
    assert report['end_stops'] == 0 and report['out_of_stroke_samples'] == 0, table
    assert not any(report['unanswered'].values()), table
    assert report['final_command_tracked'], table
    assert report['tracebacks'] == 0, table
    assert report['graph_exit_code'] == 0, table

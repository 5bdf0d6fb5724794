"""bench/bench_loop.py's own logic, without a graph: the verdicts (the worst repeat counts, a
failed or braked run is reported with its reason, never passed), the rate search over known
samples, and the per-process CPU reader on a real process tree."""

from __future__ import annotations

import importlib.util
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[1] / 'bench' / 'bench_loop.py'


@pytest.fixture(scope='module')
def bench():
    spec = importlib.util.spec_from_file_location('bench_loop', BENCH)
    module = importlib.util.module_from_spec(spec)
    sys.modules['bench_loop'] = module  # dataclasses look their module up there
    try:
        spec.loader.exec_module(module)
        yield module
    finally:
        sys.modules.pop('bench_loop', None)


def _run(bench, p99=400.0, out=0.001, brakes=0, fault='', error=None):
    summary = {
        'ticks': 30000,
        'misses': int(out * 30000) + 5,
        'misses_outside_stalls': int(out * 30000),
        'miss_rate': out + 5 / 30000,
        'miss_rate_outside_stalls': out,
        'stalls': 2,
        'latency_p50_us': 200.0,
        'latency_p99_us': p99,
        'latency_max_us': 2 * p99,
        'rate_hz': 1000.0,
        'fault': fault,
        'brake_engagements': brakes,
    }
    o = bench.Outcome('run', summary=None if error else summary, error=error)
    return bench.run_record(o)


def test_a_realtime_row_counts_its_worst_repeat_and_says_why(bench):
    target = bench.REALTIME[0]  # composed 1 kHz: p99 <= 600 µs, <= 0.5 % out
    assert (target.layout, target.rate, target.max_p99_us) == ('composed', 1000, 600)
    good = bench.realtime_verdict(target, [_run(bench), _run(bench, p99=590, out=0.004)])
    assert good['met'] is True
    assert good['worst']['p99_us'] == 590
    assert good['reason'] == ''

    repeats = [
        _run(bench),
        _run(bench, p99=700),
        _run(bench, out=0.006),
        _run(bench, brakes=1, fault='end stop: leg_3'),
        _run(bench, error='exit 1: no summary'),
    ]
    row = bench.realtime_verdict(target, repeats)
    assert row['met'] is False
    assert row['worst']['p99_us'] == 700
    assert row['worst']['out_rate'] == pytest.approx(0.006)
    assert '#2: p99 700 > 600 µs' in row['reason']
    assert '#3: 0.60 % out > 0.5 %' in row['reason']
    assert '#4: fault: end stop: leg_3, braked 1x' in row['reason']
    assert '#5: failed: exit 1: no summary' in row['reason']
    assert '#1' not in row['reason']
    assert row['measured'].startswith('worst of 5: p99 700 µs') and '(1 failed)' in row['measured']

    text = bench.format_summary([good, row])
    assert 'MET' in text and 'NOT MET' in text and '#2: p99 700 > 600 µs' in text
    assert 'targets met: 1 of 2' in text
    assert '#5' in bench.format_sections([row])


def test_the_rate_search_uses_known_samples_and_never_passes_a_braked_run(bench):
    known = {1000: [_run(bench)] * 2, 1500: [_run(bench), _run(bench, brakes=1)]}
    row = bench.search_row('composed', known, seconds=10, max_new=0)
    assert row['rate_hz'] == 1000
    down = bench.search_row('composed', {1000: [_run(bench, out=0.02)]}, 10, max_new=0)
    assert down['rate_hz'] is None and 'cut short' in down['measured']


def test_process_names_from_command_lines(bench):
    py = '/venv/bin/python'
    assert bench.process_name([py, '/venv/bin/plant', '--executor', 'events']) == 'plant'
    assert bench.process_name([py, '-m', 'hexapod_kinematics.nodes.guard']) == 'guard'
    assert bench.process_name([py, '-m', 'hexapod_control.bringup', '--layout', 'split']) == (
        'bringup'
    )
    stack = [py, '-m', 'hexapod_control.bringup', '--layout', 'composed', '--nodes', 'ik,guard']
    assert bench.process_name(stack) == 'stack (ik,guard)'
    assert bench.process_name([py, '-m', 'hexapod_sim.mcap_log.sink', 'x.mcap']) == (
        'hexapod_sim.mcap_log.sink'
    )


WORKER = """
import os, sys, time
go, done = sys.argv[1], sys.argv[2]
while not os.path.exists(go):
    time.sleep(0.005)
t = time.thread_time()
while time.thread_time() - t < 0.3:
    pass
open(done, 'w').close()
time.sleep(30)
"""

PARENT = """
import subprocess, sys, time
subprocess.Popen([sys.executable, sys.argv[1], *sys.argv[2:]])
time.sleep(30)
"""


def test_cpu_of_a_real_process_tree_per_process_over_a_window(bench, tmp_path):
    (tmp_path / 'worker.py').write_text(WORKER)
    (tmp_path / 'controller').write_text(PARENT)  # named like a node, as a console script is
    go, done = tmp_path / 'go', tmp_path / 'done'
    argv = [sys.executable, str(tmp_path / 'controller'), str(tmp_path / 'worker.py')]
    proc = subprocess.Popen([*argv, str(go), str(done)], start_new_session=True)
    try:
        deadline = time.monotonic() + 20
        while len(bench.descendants(proc.pid)) < 2 and time.monotonic() < deadline:
            time.sleep(0.01)
        first = bench.CpuSnapshot.take(proc.pid)
        names = sorted(v[0] for v in first.procs.values())
        assert names == ['controller', 'controller: worker.py']
        go.touch()
        while not done.exists() and time.monotonic() < deadline:
            time.sleep(0.01)
        assert done.exists()
        last = bench.CpuSnapshot.take(proc.pid, {p: v[0] for p, v in first.procs.items()})
        window = bench.cpu_window(first, last)
        worker = window['controller: worker.py']
        assert 0.28e9 <= worker['main_thread_ns'] <= worker['process_ns'] < 1.5e9
        assert window['controller']['process_ns'] < 0.1e9
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        with pytest.raises(RuntimeError, match='ended before its CPU was read'):
            bench.cpu_window(first, bench.CpuSnapshot.take(proc.pid, {proc.pid: 'controller'}))
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()

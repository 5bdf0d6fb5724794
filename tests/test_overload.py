"""Overload degrades, never collapses (issue 10): the whole graph in realtime past its capacity.

Behaviour, not timing (the numbers are in bench/bench_loop.py): at a rate no machine gives this
graph, and at 500 Hz while a CPU hog takes both cores, the run ends with no fault and no brake
engagement, every leg inside its stroke at every tick, and the platform within 1 mm of its
reference throughout. Misses rise (at 5 kHz most ticks are answered late or not at all, the
plant holding the last command): the loop answers the newest measurement, drops what it
superseded, and keeps tracking.
"""

from __future__ import annotations

import contextlib
import json
import re
import subprocess
import sys
import time

import numpy as np
import pytest

from hexapod_kinematics.geometry import load_preset
from hexapod_kinematics.ros import conversions as cv
from hexapod_sim.mcap_log import LogReader

pytestmark = pytest.mark.system
PRESET = load_preset('inria_left_hand')
LIMITS = PRESET.geometry


def _summary(tmp_path, name):
    return tmp_path / f'{name}.summary.json'


def _start(graph, tmp_path, name, rate, duration, sets=()):
    return graph.start(
        layout='composed',
        mode='realtime',
        duration=duration,
        program='demo_program.yaml',
        name=name,
        sets=(
            f'*:timing.rate={rate}',
            f'plant:plant.summary_path={_summary(tmp_path, name)}',
            *sets,
        ),
    )


def _check_degraded_not_collapsed(graph, tmp_path, name, log, timeout=180.0):
    rc = graph.wait(timeout)
    out = graph.processes.output(name)
    assert rc == 0, f'graph exited with {rc}:\n{out[-4000:]}'
    summary = json.loads(_summary(tmp_path, name).read_text())
    assert summary['fault'] == '', summary
    assert summary['brake_engagements'] == 0, (summary, out[-3000:])
    # every leg inside its stroke at every measured tick
    lengths = np.array(
        [
            cv.legs_from_joint_state_cdr(m.data)[1]
            for m in LogReader(log).messages(topics=['/hexapod/legs/joint_states'])
        ]
    )
    assert len(lengths) > 0
    assert np.all(lengths >= LIMITS.leg_length_min), lengths.min(axis=0)
    assert np.all(lengths <= LIMITS.leg_length_max), lengths.max(axis=0)
    # tracking: truth against the reference the controller was given, matched by stamp
    from hexapod_sim.report import compute_metrics

    metrics = compute_metrics(log)
    assert metrics['tracking_samples'] > 0.05 * summary['ticks'], metrics
    assert metrics['position_error_max_m'] <= 1e-3, metrics
    return summary, out


STARVED = 0.1
"""A run whose plant thread the host did not run (VM stalls: ``stall_time_s``) for more than this
share of it measures the host, not the graph: the overload test runs again, once."""


def test_five_kilohertz_composed_degrades_and_keeps_tracking(graph, tmp_path):
    """5 kHz is several times what one core gives the composed graph (the plant alone takes
    about half of each 200 µs tick): the controller answers every few ticks, the plant holds
    the last force in between (and paces its measurements: one in flight)."""
    starved = []
    for attempt in range(2):
        name = f'rt5k{attempt}'
        log = _start(
            graph,
            tmp_path,
            name,
            5000,
            5.0,
            # RK4's 4 dynamics evaluations a tick (~60 µs of the 200 µs here) would make the
            # simulated plant, not the controller, the overload. Semi-implicit Euler (one) at
            # dt = 0.2 ms drifts ~10 µm over 17 mm of free motion in 0.3 s (RK4: < 0.1 µm):
            # first order, and 100x finer than this test's 1 mm.
            sets=('plant:plant.integrator=semi_implicit_euler',),
        )
        assert graph.wait(180.0) == 0, graph.processes.output(name)[-4000:]
        summary = json.loads(_summary(tmp_path, name).read_text())
        if summary['stall_time_s'] <= STARVED * summary['sim_time_s']:
            break
        starved.append(summary)  # the host, not the graph: once more
    else:
        pytest.fail(
            f'the host stalled the plant for more than {STARVED:.0%} of both runs: {starved}'
        )
    summary, _ = _check_degraded_not_collapsed(graph, tmp_path, name, log)
    assert summary['misses'] > 0.5 * summary['ticks'], summary  # it was overloaded
    assert summary['answered'] > 0.05 * summary['ticks'], summary  # and kept answering
    assert summary['paced'] > 0, summary  # the plant held measurements back


def _hog(n: int) -> list[subprocess.Popen]:
    code = 'while True:\n    pass\n'
    return [
        subprocess.Popen([sys.executable, '-c', code], start_new_session=True) for _ in range(n)
    ]


def _wait_for_line(graph, name, pattern, timeout):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if re.search(pattern, graph.processes.output(name)):
            return True
        if graph.current.poll() is not None:
            return False
        time.sleep(0.05)
    return False


HOG_SETS = ('plant:timing.realtime_priority=40',)
"""The loop thread at SCHED_FIFO, as an installation runs it (CI runs as root): without it the
kernel shares each core between the loop and a hog, and the loop waits a whole time slice
(3-4 ms here) now and then."""


def test_500_hz_rides_through_a_cpu_hog_on_both_cores(graph, tmp_path):
    """A busy process on each core for 2 s in the middle of a 6 s run at 500 Hz; 100 ms after
    the hogs end the loop is back to its miss rate from before them (the plant's per-tick trace:
    wall times on the same monotonic clock as this process's)."""
    trace = tmp_path / 'hog.npz'
    log = _start(
        graph, tmp_path, 'hog', 500, 6.0, sets=(*HOG_SETS, f'plant:plant.trace_path={trace}')
    )
    hogs = []
    try:
        assert _wait_for_line(graph, 'hog', r'warm-up done', 120.0), graph.processes.output('hog')
        time.sleep(1.5)
        hogs_start = time.perf_counter_ns()
        hogs = _hog(2)
        time.sleep(2.0)
    finally:
        for h in hogs:
            with contextlib.suppress(ProcessLookupError):
                h.kill()
            h.wait(timeout=10)
        hogs_end = time.perf_counter_ns()
    _check_degraded_not_collapsed(graph, tmp_path, 'hog', log)
    t = np.load(trace)
    due, missed = t['due'], t['missed'].astype(bool)
    before = missed[(due > hogs_start - 1_000_000_000) & (due < hogs_start)]
    after = missed[due > hogs_end + 100_000_000]
    assert before.size > 200 and after.size > 200, (before.size, after.size)
    # nominal again: no worse than before the hogs, give or take this VM's own 1-3 % of stalls
    assert after.mean() <= max(2 * before.mean(), 0.03), (before.mean(), after.mean())

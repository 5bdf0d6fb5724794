"""System-test helpers: run the whole graph through the real launcher and read its log back."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from hexapod_sim.report import compute_metrics

ROOT = Path(__file__).resolve().parents[1]


class Graph:
    """One run of ``bringup`` (the venv launcher) on this test's ROS domain."""

    def __init__(self, node_processes, tmp_path: Path):
        self.processes = node_processes
        self.tmp_path = tmp_path
        self.runs = 0

    def start(
        self,
        *,
        layout='processes',
        duration=2.0,
        program='',
        without=(),
        extras=(),
        sets=(),
        mode='lockstep',
        name=None,
        extra=(),
    ) -> Path:
        """Start the graph (``extra``: more bringup arguments); returns the MCAP path the plant
        records to."""
        self.runs += 1
        name = name or f'run{self.runs}'
        log = self.tmp_path / f'{name}.mcap'
        argv = [
            'bringup',
            '--layout',
            layout,
            '--set',
            f'*:timing.mode={mode}',
            '--set',
            f'plant:timing.duration={duration}',
            '--set',
            f'plant:recording.path={log}',
            '--set',
            f'trajectory:trajectory.program={program}',
        ]
        if without:
            argv += ['--without', ','.join(without)]
        if extras:
            argv += ['--with', ','.join(extras)]
        for s in sets:
            argv += ['--set', s]
        argv += list(extra)
        self.current = self.processes.start(name, argv)
        self.current_name = name
        return log

    def wait(self, timeout: float = 240.0) -> int:
        """Wait for the graph to end by itself (the plant's duration); returns its exit code."""
        deadline = time.monotonic() + timeout
        while self.current.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        if self.current.poll() is None:
            out = self.processes.output(self.current_name)
            raise AssertionError(f'graph did not finish in {timeout} s:\n{out[-4000:]}')
        return self.current.returncode

    def run(self, timeout: float = 240.0, **kwargs) -> dict:
        """Start, wait, check the exit code; returns the report metrics of the log."""
        log = self.start(**kwargs)
        rc = self.wait(timeout)
        out = self.processes.output(self.current_name)
        assert rc == 0, f'graph exited with {rc}:\n{out[-4000:]}'
        assert log.is_file(), f'no log written:\n{out[-4000:]}'
        metrics = compute_metrics(log)
        metrics['log'] = log
        metrics['output'] = out
        return metrics


@pytest.fixture
def graph(node_processes, tmp_path):
    return Graph(node_processes, tmp_path)

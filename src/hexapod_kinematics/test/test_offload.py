"""``ros.offload``: a worker process answers requests in order, a handler error is an answer,
a dead worker's requests are answered with the reason and the next request starts a new one,
and ``close`` ends it. The handler is ``operator.itemgetter(0)`` (importable in the worker)."""

from __future__ import annotations

import time

from hexapod_kinematics.ros.offload import Offload, OffloadError


def _wait(offload: Offload, n: int, timeout: float = 30.0) -> list:
    got, deadline = [], time.monotonic() + timeout
    while len(got) < n and time.monotonic() < deadline:
        got += offload.poll()
        time.sleep(0.005)
    return got


def test_requests_are_answered_in_order_and_a_handler_error_is_an_answer():
    off = Offload('operator:itemgetter', 0, name='test-offload')
    try:
        t0 = time.perf_counter()
        for key, request in enumerate([(1, 2), 'ab', 5, [b'x' * 1_000_000]]):
            off.submit(key, request)
        submit_s = time.perf_counter() - t0
        got = _wait(off, 4)
        assert [k for k, _ in got] == [0, 1, 2, 3] and off.in_flight == 0
        assert got[0][1] == 1 and got[1][1] == 'a' and got[3][1] == b'x' * 1_000_000
        assert isinstance(got[2][1], OffloadError) and 'TypeError' in got[2][1].message
        assert submit_s < 0.5  # submit never waits for the worker
        assert off.running
    finally:
        off.close()
    assert not off.running


def test_a_dead_worker_answers_what_was_in_flight_and_is_started_again():
    off = Offload('operator:itemgetter', 0, name='test-offload')
    try:
        off.submit('a', (1,))
        assert _wait(off, 1) == [('a', 1)]
        proc = off._worker.proc
        proc.kill()
        proc.wait()
        off.submit('b', (2,))  # a new worker
        got = _wait(off, 1)
        assert got == [('b', 2)], got
        off._worker.proc.kill()
        time.sleep(0.1)
        got = _wait(off, 0, timeout=0.5)
        assert off.exits and off.exits[0] != 0
    finally:
        off.close()

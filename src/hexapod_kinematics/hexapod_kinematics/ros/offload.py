"""Work that must not run on the loop's thread, done by a process of its own.

Planning and validating a command costs from ~2 ms (a pose move) to tens of seconds (a 20,000
waypoint trajectory), and a guard/validate query 4-13 ms. Composed in one process, a callback
that long stalls every node of the loop (issue 11, row 8: a rejected 10,000-point trajectory
stalled the loop 0.67 s, the plant braked); in separate processes it stalls the node's own
ticks. A thread does not help: Python's GIL gave the loop thread wake-up delays of 90-400 ms at
the 99th percentile while a planner thread ran (measured here). So a node hands the work to an
``Offload``: a child process (``python -m hexapod_kinematics.ros.offload``, started on the
first request) running a handler, with a sender and a reader thread on the node's side that
only move bytes (the pipe's system calls release the GIL). The loop's thread only queues a
request and, when it polls, takes the results that are in: a few microseconds.

Protocol: frames of an 8-byte little-endian length and a pickle, on the worker's stdin and
stdout. The first frame is ``(factory, argument)``: the worker imports ``module:function`` and
calls it with the argument to get the handler; every further frame is ``(key, request)`` and is
answered by ``(key, handler(request))``, in order. A handler that raises answers
``OffloadError(message)`` instead; the worker keeps going. The worker ignores SIGINT and SIGTERM
(a Ctrl-C to the group stops its owner, whose ``close`` ends it), runs at niceness +19 (the
loop's processes come first) and exits when its stdin closes, so an owner killed with SIGKILL
leaves no worker behind. A worker that dies is reported by ``poll`` (every request in flight
answered with an ``OffloadError``) and started again on the next ``submit``.
"""

from __future__ import annotations

import contextlib
import fcntl
import importlib
import os
import pickle
import queue
import signal
import struct
import subprocess
import sys
import threading
from collections.abc import Callable

_LENGTH = struct.Struct('<Q')
F_SETPIPE_SZ = 1031
PIPE_SIZE = 1 << 20
NICE = 19
"""The worker's niceness increment: its work (plans, validations) yields the CPU to the loop."""


class OffloadError:
    """The answer to a request the worker could not handle (``message`` says why)."""

    def __init__(self, message: str):
        self.message = message

    def __repr__(self) -> str:
        return f'OffloadError({self.message!r})'


def _write_frame(fd: int, obj) -> None:
    data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    view = memoryview(_LENGTH.pack(len(data)) + data)
    while view:
        n = os.write(fd, view)
        view = view[n:]


def _read_exact(fd: int, n: int) -> bytes | None:
    parts, left = [], n
    while left:
        chunk = os.read(fd, min(left, 1 << 20))
        if not chunk:
            return None
        parts.append(chunk)
        left -= len(chunk)
    return b''.join(parts)


def _read_frame(fd: int):
    """The next frame's object, or raises EOFError."""
    head = _read_exact(fd, _LENGTH.size)
    if head is None:
        raise EOFError
    data = _read_exact(fd, _LENGTH.unpack(head)[0])
    if data is None:
        raise EOFError
    return pickle.loads(data)


class _Worker:
    """One worker process and what is in flight to it (requests are answered in order)."""

    def __init__(self, proc: subprocess.Popen):
        self.proc = proc
        self.outbox: queue.SimpleQueue = queue.SimpleQueue()
        self.keys: list = []
        self.lock = threading.Lock()


class Offload:
    """A worker process for one kind of request (module docstring).

    ``factory`` ('package.module:function') and ``argument`` make the worker's handler;
    ``on_result(key, result)``, if given, runs on the reader thread as each result arrives
    (e.g. to map files it names) and returns what ``poll`` hands out. ``submit`` never blocks;
    ``poll`` returns the (key, result) pairs that are in; ``in_flight`` counts the rest.
    """

    def __init__(
        self,
        factory: str,
        argument,
        name: str = 'offload',
        on_result: Callable | None = None,
        python: str = sys.executable,
    ):
        self.factory = factory
        self.argument = argument
        self.name = name
        self.on_result = on_result
        self.python = python
        self.in_flight = 0
        self.exits: list[int] = []
        """Exit codes of workers that died (for the owner to report)."""
        self._worker: _Worker | None = None
        self._inbox: queue.SimpleQueue = queue.SimpleQueue()
        self._closed = False

    # --- the owner's side ------------------------------------------------------------------

    def submit(self, key, request) -> None:
        """Queue ``request``; its answer comes back from ``poll`` as ``(key, result)``."""
        if self._closed:
            raise RuntimeError(f'{self.name}: closed')
        w = self._worker
        if w is None or w.proc.poll() is not None:
            w = self._worker = self._start()
        with w.lock:
            w.keys.append(key)
        self.in_flight += 1
        w.outbox.put((key, request))

    def start(self) -> None:
        """Start the worker now if none is running (``submit`` does it otherwise)."""
        if self._closed:
            raise RuntimeError(f'{self.name}: closed')
        w = self._worker
        if w is None or w.proc.poll() is not None:
            self._worker = self._start()

    def poll(self) -> list:
        """The (key, result) pairs that have arrived (an ``OffloadError`` as the result of each
        request a dead worker did not answer)."""
        if not self.in_flight:
            return []
        out = []
        while True:
            try:
                item = self._inbox.get_nowait()
            except queue.Empty:
                break
            out.append(item)
            self.in_flight -= 1
        return out

    @property
    def running(self) -> bool:
        """A worker process is up."""
        return self._worker is not None and self._worker.proc.poll() is None

    def close(self, timeout: float = 5.0) -> None:
        """End the worker (its stdin closed; killed after ``timeout`` s)."""
        self._closed = True
        w, self._worker = self._worker, None
        if w is None:
            return
        w.outbox.put(None)  # the sender closes the pipe
        try:
            w.proc.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            w.proc.kill()
            w.proc.wait()

    # --- threads ---------------------------------------------------------------------------

    def _start(self) -> _Worker:
        argv = [self.python, '-m', 'hexapod_kinematics.ros.offload', self.name]
        proc = subprocess.Popen(
            argv, stdin=subprocess.PIPE, stdout=subprocess.PIPE, env=dict(os.environ)
        )
        for f in (proc.stdin, proc.stdout):
            with contextlib.suppress(OSError):
                fcntl.fcntl(f.fileno(), F_SETPIPE_SZ, PIPE_SIZE)
        w = _Worker(proc)
        w.outbox.put((self.factory, self.argument))
        threading.Thread(
            target=self._send, args=(w,), name=f'{self.name}-send', daemon=True
        ).start()
        threading.Thread(
            target=self._receive, args=(w,), name=f'{self.name}-receive', daemon=True
        ).start()
        return w

    def _send(self, w: _Worker) -> None:
        fd = w.proc.stdin.fileno()
        try:
            while True:
                item = w.outbox.get()
                if item is None:
                    break
                _write_frame(fd, item)
        except OSError:
            pass  # the worker is gone: the reader reports it
        finally:
            with contextlib.suppress(OSError):
                w.proc.stdin.close()

    def _receive(self, w: _Worker) -> None:
        fd = w.proc.stdout.fileno()
        why = ''
        try:
            while True:
                key, result = _read_frame(fd)
                with w.lock:
                    if w.keys:
                        w.keys.pop(0)
                if self.on_result is not None and not isinstance(result, OffloadError):
                    try:
                        result = self.on_result(key, result)
                    except Exception as exc:  # reported as the request's answer
                        result = OffloadError(f'{type(exc).__name__}: {exc}')
                self._inbox.put((key, result))
        except (EOFError, OSError):
            pass
        except Exception as exc:  # an answer that cannot be read: the worker is no use
            why = f' after an unreadable answer ({type(exc).__name__}: {exc})'
            w.proc.kill()
        code = w.proc.wait()
        with w.lock:
            lost, w.keys = w.keys, []
        if self._closed:
            return
        self.exits.append(code)
        for key in lost:
            self._inbox.put(
                (key, OffloadError(f'{self.name} process exited with code {code}{why}'))
            )


def main() -> int:
    """The worker: handler from the first frame, then answer every request (module docstring)."""
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, signal.SIG_IGN)
    with contextlib.suppress(OSError):  # the loop's processes come first on a busy machine
        os.nice(NICE)
    rfd, wfd = sys.stdin.fileno(), os.dup(sys.stdout.fileno())
    os.dup2(sys.stderr.fileno(), sys.stdout.fileno())  # a stray print must not corrupt frames
    try:
        factory, argument = _read_frame(rfd)
    except EOFError:
        return 0
    module, _, function = factory.partition(':')
    handler = getattr(importlib.import_module(module), function)(argument)
    # run as __main__, this module's OffloadError would pickle as __main__.OffloadError, which
    # the owner cannot unpickle: answer with the importable class
    error = importlib.import_module('hexapod_kinematics.ros.offload').OffloadError
    while True:
        try:
            key, request = _read_frame(rfd)
        except EOFError:
            return 0
        try:
            result = handler(request)
        except Exception as exc:  # the owner gets the reason; go on
            result = error(f'{type(exc).__name__}: {exc}')
        _write_frame(wfd, (key, result))


if __name__ == '__main__':
    sys.exit(main())

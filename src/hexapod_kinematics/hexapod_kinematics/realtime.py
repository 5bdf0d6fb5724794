"""Real-time scheduling of a loop thread where the OS permits it, as ros2_control's
controller_manager does for its update thread: SCHED_FIFO priority, CPU affinity, locked memory.

``apply(settings)`` acts on the *calling thread* (Linux: ``sched_setscheduler`` and
``sched_setaffinity`` with pid 0 are per thread; ``mlockall`` is per process) and never fails:
what the OS refuses (no CAP_SYS_NICE, no RLIMIT_MEMLOCK, a core that does not exist) comes back
as a warning in the report, for the node to log and publish. Threads created afterwards inherit
the thread's policy and affinity, so a node applies it once its middleware threads exist.

Measured here (bench/bench_loop.py): SCHED_FIFO on a thread that busy-waits on a core it shares
with the DDS threads of its own process starves them (a 500 Hz run went from 0 % to 18.8 %
misses with the whole process under ``chrt -f 50``), so it is off by default.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import dataclasses
import os

MCL_CURRENT = 1
MCL_FUTURE = 2


@dataclasses.dataclass(frozen=True)
class RealtimeSettings:
    """``priority``: SCHED_FIFO priority 1-98 (0: leave the policy alone); ``cpus``: cores the
    thread may run on (empty: leave it); ``lock_memory``: mlockall(MCL_CURRENT | MCL_FUTURE)."""

    priority: int = 0
    cpus: tuple[int, ...] = ()
    lock_memory: bool = False

    def __post_init__(self) -> None:
        if not 0 <= int(self.priority) <= 98:
            raise ValueError(f'realtime priority must be 0 (off) to 98, got {self.priority}')
        if any(int(c) < 0 for c in self.cpus):
            raise ValueError(f'cpu affinity: core numbers must be >= 0, got {list(self.cpus)}')


@dataclasses.dataclass
class RealtimeReport:
    """What was applied, and why the rest was not."""

    priority: int = 0  # the SCHED_FIFO priority now in effect (0: normal scheduling)
    cpus: tuple[int, ...] = ()  # the thread's cores now
    memory_locked: bool = False
    warnings: list[str] = dataclasses.field(default_factory=list)

    def as_values(self) -> dict[str, object]:
        return {
            'realtime_priority': self.priority,
            'cpu_affinity': ' '.join(str(c) for c in self.cpus),
            'memory_locked': self.memory_locked,
            'realtime_warnings': '; '.join(self.warnings),
        }


def apply(settings: RealtimeSettings) -> RealtimeReport:
    """Apply ``settings`` to the calling thread (and, for memory, the process)."""
    report = RealtimeReport()
    if settings.cpus:
        try:
            os.sched_setaffinity(0, set(settings.cpus))
        except (OSError, ValueError) as exc:
            report.warnings.append(f'cpu affinity {list(settings.cpus)} not applied: {exc}')
    if settings.priority:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(settings.priority))
        except (OSError, AttributeError) as exc:
            report.warnings.append(
                f'SCHED_FIFO priority {settings.priority} not permitted: {exc} (needs '
                'CAP_SYS_NICE or an rtprio limit; running with normal scheduling)'
            )
    if settings.lock_memory:
        err = _mlockall()
        if err:
            report.warnings.append(f'mlockall not permitted: {os.strerror(err)}')
        else:
            report.memory_locked = True
    try:
        if os.sched_getscheduler(0) == os.SCHED_FIFO:
            report.priority = os.sched_getparam(0).sched_priority
        report.cpus = tuple(sorted(os.sched_getaffinity(0)))
    except (OSError, AttributeError):  # pragma: no cover - non-Linux
        pass
    return report


def _mlockall() -> int:
    """0, or the errno of ``mlockall(MCL_CURRENT | MCL_FUTURE)``."""
    name = ctypes.util.find_library('c')
    if name is None:  # pragma: no cover - no libc
        return 38  # ENOSYS
    libc = ctypes.CDLL(name, use_errno=True)
    if libc.mlockall(MCL_CURRENT | MCL_FUTURE) != 0:
        return ctypes.get_errno()
    return 0

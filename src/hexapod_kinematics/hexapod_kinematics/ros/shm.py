"""Fast DDS shared-memory files that a killed process left behind, found and removed.

Fast DDS's shared-memory transport keeps, per participant, a segment ``/dev/shm/fastrtps_<id>``
and, per listening port, ``fastrtps_port<N>`` with a named mutex ``sem.fastrtps_port<N>_mutex``;
each has a lock file ``<name>_el`` that its owner holds (``flock``) while it lives. A process
that dies without closing them (SIGKILL: a crashed or killed node, a respawn's predecessor, a
timed-out test) leaves them, and they cost the living: measured here, with such files in
``/dev/shm`` a loop publish of a graph started later blocked ~0.33 s at a time (0.330-0.335 s,
every few seconds in one run with 744 of them; the plant braked, the controller held), while
with them removed the same scenario ran without one. This is what ``fastdds shm clean`` does,
without needing the Fast DDS tools: a file set whose ``_el`` lock nobody holds is a dead
owner's. A living participant's lock is held, so its files are never touched; nor are files
younger than ``MIN_AGE_S``, which a participant starting this moment may not have locked yet (two
graphs started together, as the split layout's two bringups are). ROS-free.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import time
from pathlib import Path

SHM_DIR = Path('/dev/shm')
PREFIX = 'fastrtps_'
LOCK_SUFFIX = '_el'
MIN_AGE_S = 5.0
"""s: a lock file younger than this is left alone (its owner may be creating it)."""


def _companions(directory: Path, name: str) -> list[Path]:
    """The files of one segment or port ``name`` other than its lock file."""
    files = [directory / name, directory / f'{name}_sl']
    if name.startswith(f'{PREFIX}port'):
        files.append(directory / f'sem.{name}_mutex')
    return files


def remove_dead_segments(directory: Path = SHM_DIR, min_age_s: float = MIN_AGE_S) -> list[str]:
    """Remove the Fast DDS segments and ports of dead processes in ``directory`` (lock files
    at least ``min_age_s`` old); the names removed (empty when there were none, or no such
    directory)."""
    removed: list[str] = []
    try:
        entries = sorted(os.listdir(directory))
    except OSError:
        return removed
    now = time.time()
    for entry in entries:
        if not (entry.startswith(PREFIX) and entry.endswith(LOCK_SUFFIX)):
            continue
        lock = directory / entry
        try:
            if now - lock.stat().st_mtime < min_age_s:
                continue  # maybe being created: not yet locked by its owner
            fd = os.open(lock, os.O_RDWR)
        except OSError:
            continue  # gone meanwhile, or not ours to open
        try:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                continue  # held: its owner lives
            name = entry[: -len(LOCK_SUFFIX)]
            for path in _companions(directory, name):
                with contextlib.suppress(FileNotFoundError):
                    path.unlink()
            with contextlib.suppress(FileNotFoundError):
                lock.unlink()  # last, while held: a new owner makes a new one
            removed.append(name)
        finally:
            os.close(fd)
    return removed

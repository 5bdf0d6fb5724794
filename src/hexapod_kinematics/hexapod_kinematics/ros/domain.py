"""Private ROS domains on a shared host: a ROS_DOMAIN_ID that no other hexapod run holds.

Tests, ``make demo`` and ``make bench`` each take a domain with :func:`private_domain` (an
advisory lock file per domain id under ``/tmp/hexapod-ros-domains``), so parallel sessions and CI
runs on one machine never cross-talk, and run with LOCALHOST discovery.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import random
import time
from collections.abc import Iterator
from pathlib import Path

LOCK_DIR = Path('/tmp/hexapod-ros-domains')
DOMAIN_IDS = range(1, 233)  # 0 is everyone's default; Fast DDS allows up to 232


@contextlib.contextmanager
def private_domain(lock_dir: Path = LOCK_DIR) -> Iterator[int]:
    """Hold a free domain id for the ``with`` block; raises RuntimeError when none is free."""
    lock_dir.mkdir(parents=True, exist_ok=True)
    candidates = list(DOMAIN_IDS)
    random.Random(os.getpid() ^ time.time_ns()).shuffle(candidates)
    for domain in candidates:
        fd = os.open(lock_dir / f'{domain}.lock', os.O_CREAT | os.O_RDWR, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            continue
        try:
            yield domain
        finally:
            fcntl.flock(fd, fcntl.LOCK_UN)
            os.close(fd)
        return
    raise RuntimeError(f'no free ROS domain id in {DOMAIN_IDS.start}..{DOMAIN_IDS.stop - 1}')


def domain_env(domain: int, base: dict[str, str] | None = None) -> dict[str, str]:
    """The environment for node processes on ``domain`` (LOCALHOST discovery, unbuffered)."""
    env = dict(os.environ if base is None else base)  # the ROS wheels need all of it
    env['ROS_DOMAIN_ID'] = str(domain)
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['PYTHONUNBUFFERED'] = '1'
    env.pop('RMW_IMPLEMENTATION', None)
    return env

"""SHA-256 of the decoded ``legs/effort_command`` stream of MCAP logs: the bit-identity check of a
restructure (the lockstep demo before and after must print the same digest).

    .venv/bin/python scripts/effort_digest.py runs/demo-*-lockstep.mcap

Decodes with mcap_ros2 from the log's own schemas (independent of the project's reader). Each
distinct (stamp, six efforts) pair counts once, in stamp order: a tick re-answered during the
start handshake repeats the same bytes, and how often it is repeated depends on the wall clock.
"""

from __future__ import annotations

import hashlib
import struct
import sys

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory


def effort_digest(path: str, topic: str = '/hexapod/legs/effort_command') -> tuple[int, str]:
    """(number of distinct commands, hex digest) of the log at ``path``."""
    rows = set()
    with open(path, 'rb') as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _, _, _, msg in reader.iter_decoded_messages(topics=[topic]):
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            rows.add((stamp, tuple(msg.effort)))
    h = hashlib.sha256()
    for stamp, effort in sorted(rows):
        h.update(struct.pack('<q', stamp))
        h.update(struct.pack(f'<{len(effort)}d', *effort))
    return len(rows), h.hexdigest()


if __name__ == '__main__':
    for arg in sys.argv[1:]:
        count, digest = effort_digest(arg)
        print(f'{digest}  {count} commands  {arg}')

"""``make bench``: every benchmark of bench/, one after the other, each in its own process.

    .venv/bin/python bench/run_all.py [--quick] [--only dk,loop,...]

Each script prints its own table (rows measured in that run next to their baselines; see
bench/README.md for what each row means). They run in separate processes so that one script's
process-wide settings (the interpreter's switch interval, numba's threading layer, the garbage
collector) never colour another's numbers, and in this order: the kernels first (short, CPU
bound), the whole-graph loop last (it starts node graphs and takes minutes). Exit code 1 if any
script failed; the others still run.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent

# name, script, takes --quick, what it measures
BENCHES = (
    ('dk', 'bench_dk.py', False, 'direct kinematics per warm-started solve, against baselines'),
    ('modes', 'bench_assembly_modes.py', True, 'every assembly mode: homotopy vs multistart'),
    ('guard', 'bench_guard.py', True, 'guard check per reference; whole-path validation'),
    ('trajectory', 'bench_trajectory.py', False, 'trajectory planning and sampling'),
    ('plant', 'bench_plant.py', True, 'plant step, dynamics calls, in-process real-time factor'),
    ('recorder', 'bench_recorder.py', True, 'MCAP recorder cost per message'),
    ('sources', 'bench_sources.py', True, 'source gates and stamp checks per loop message'),
    ('loop', 'bench_loop.py', True, 'the whole graph over DDS: realtime, overload, lockstep, CPU'),
    ('live', 'bench_live_view.py', True, "the live view's cost: off, on, with a client"),
)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    p.add_argument('--quick', action='store_true', help='short runs (a smoke test, noisier)')
    p.add_argument(
        '--only', default='', help='comma-separated subset: ' + ','.join(b[0] for b in BENCHES)
    )
    opts = p.parse_args(argv)
    wanted = {s for s in opts.only.split(',') if s}
    unknown = wanted - {b[0] for b in BENCHES}
    if unknown:
        p.error(f'unknown benchmarks: {sorted(unknown)}')
    failed = []
    started = time.monotonic()
    for name, script, quick, what in BENCHES:
        if wanted and name not in wanted:
            continue
        argv_b = [sys.executable, str(HERE / script)]
        if opts.quick and quick:
            argv_b.append('--quick')
        print(f'\n### {name}: {what}\n### {" ".join(argv_b[1:])}', flush=True)
        t0 = time.monotonic()
        code = subprocess.call(argv_b)
        print(f'### {name}: exit {code} after {time.monotonic() - t0:.0f} s', flush=True)
        if code != 0:
            failed.append(name)
    total = time.monotonic() - started
    print(f'\nbench: {total:.0f} s' + (f'; FAILED: {", ".join(failed)}' if failed else ''))
    return 1 if failed else 0


if __name__ == '__main__':
    sys.exit(main())

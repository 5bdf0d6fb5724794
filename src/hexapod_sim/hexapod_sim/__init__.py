"""Simulated 6-UPS plant with closed-chain Pinocchio dynamics, sensors, timing modes, MCAP
recorder, replay and report; nodes plant, replay.
"""

import os as _os

# The math here is 6x6 and 24x24: BLAS threads only add wake-up latency (up to 4x slower
# np.linalg.solve on this 2-core VM). Set before numpy loads, which importing any module of
# this package does after this line.
_os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')

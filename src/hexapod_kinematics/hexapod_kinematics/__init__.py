"""6-UPS Gough-Stewart kinematics: geometry, inverse kinematics, Jacobians, certified quasi-Newton
direct kinematics, singularity and workspace guard; nodes ik, dk_observer, guard.
"""

import os as _os

# The math here is 6x6 and 24x24: BLAS threads only add wake-up latency (up to 4x slower
# np.linalg.solve on this 2-core VM). Set before numpy loads, which importing any module of
# this package does after this line.
_os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')

"""6-UPS Gough-Stewart kinematics: geometry, inverse kinematics, Jacobians, certified quasi-Newton
direct kinematics, singularity and workspace guard; nodes ik, dk_observer, guard.
"""

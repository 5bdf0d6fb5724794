"""Trajectory generation (Ruckig) and computed-torque control of the 6-UPS; nodes trajectory,
controller; the bringup (launcher and ROS launch file).
"""

"""Simulated 6-UPS plant with closed-chain Pinocchio dynamics, sensors, timing modes, MCAP
recorder, replay and report; nodes plant, replay.
"""

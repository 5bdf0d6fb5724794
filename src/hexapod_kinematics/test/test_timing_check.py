"""The graph's one clock: what the plant says when a node ticks at another rate or mode
(``ros.timing_check.describe_mismatch``; the check over the parameter services is exercised by
tests/test_faults.py)."""

from __future__ import annotations

from hexapod_kinematics.ros.timing_check import describe_mismatch


def test_matching_or_undeclared_peers_are_fine():
    peers = {'controller': (1000.0, 'lockstep'), 'probe': (None, None), 'ik': (None, 'lockstep')}
    assert describe_mismatch('plant', 1000.0, 'lockstep', peers) is None
    # rates compared as integer-ns periods: 1000 and 1000.0000001 Hz are one tick
    assert describe_mismatch('plant', 1000.0, 'lockstep', {'c': (1000.0000001, None)}) is None


def test_a_rate_or_mode_mismatch_names_the_nodes_their_values_and_the_fix():
    peers = {
        'controller': (1000.0, 'lockstep'),
        'trajectory': (1000.0, 'realtime'),
        'guard': (250.0, 'lockstep'),
        'ik': (None, 'lockstep'),
    }
    why = describe_mismatch('plant', 500.0, 'lockstep', peers)
    assert why.startswith('timing.rate: plant ticks at 500 Hz but guard at 250 Hz; controller, ')
    assert 'trajectory at 1000 Hz' in why and "--set '*:timing.rate=500'" in why
    assert 'timing.mode: plant runs in lockstep but trajectory in realtime' in why
    assert "--set '*:timing.mode=lockstep'" in why

"""``hexapod reset``'s procedure (``hexapod_control.recovery``) against scripted service answers:
which services it asks, in which order, and when it asks the observer."""

from __future__ import annotations

from hexapod_control.recovery import names_observer, recover
from hexapod_control.servo_loop import ESTIMATE_WITHHELD
from hexapod_kinematics.guard.runtime import ESTIMATE_REFUSED


class Graph:
    """Answers per service, the last one repeated; every call and pause recorded."""

    def __init__(self, **answers):
        self.answers = {k.replace('_', '/'): list(v) for k, v in answers.items()}
        self.log: list[str] = []

    def call(self, name):
        self.log.append(name)
        queue = self.answers.get(name, [(True, 'ok')])
        return queue.pop(0) if len(queue) > 1 else queue[0]

    def pause(self, seconds):
        self.log.append(f'pause {seconds}')


def test_nothing_latched_asks_plant_guard_controller_once_each():
    g = Graph()
    answers = recover(g.call, g.pause)
    assert g.log == ['plant/reset', 'guard/reset', 'controller/reset']
    assert list(answers) == ['plant/reset', 'guard/reset', 'controller/reset']


def test_a_guard_refusal_naming_the_observer_resets_the_observer_and_asks_again():
    refused = (False, f'condition not cleared: {ESTIMATE_REFUSED} (radius 4 mm; needed 80 mm)')
    g = Graph(guard_reset=[refused, (True, 'reset')])
    answers = recover(g.call, g.pause)
    assert g.log[:5] == [
        'plant/reset',
        'guard/reset',
        'observer/reset',
        'pause 0.3',
        'guard/reset',
    ]
    assert g.log[5] == 'controller/reset' and len(g.log) == 6
    assert answers['guard/reset'] == (True, 'reset') and 'observer/reset' in answers


def test_a_controller_refusal_naming_the_observer_resets_it_once():
    withheld = (False, f'no certified estimate since tick 5: {ESTIMATE_WITHHELD} (...)')
    g = Graph(controller_reset=[withheld, (True, 'resumed computed_torque')])
    answers = recover(g.call, g.pause)
    assert g.log.count('observer/reset') == 1
    assert answers['controller/reset'] == (True, 'resumed computed_torque')


def test_a_stop_the_platform_did_not_follow_asks_the_guard_again_until_it_clears():
    not_yet = (False, 'no reference received since the fault: send one at the hold pose')
    g = Graph(guard_reset=[not_yet, not_yet, not_yet, (True, 'reset')])
    answers = recover(g.call, g.pause)
    assert g.log.count('guard/reset') == 4 and 'observer/reset' not in g.log
    assert answers['guard/reset'] == (True, 'reset')


def test_other_refusals_and_silence_never_touch_the_observer():
    assert not names_observer(None)
    assert not names_observer((True, ESTIMATE_REFUSED))
    assert not names_observer((False, 'inputs still stale: estimate stale (0.317 s)'))
    g = Graph(guard_reset=[None], controller_reset=[(False, 'inputs still stale')])
    answers = recover(g.call, g.pause)
    assert 'observer/reset' not in g.log and answers['guard/reset'] is None

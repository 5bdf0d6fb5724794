"""The operator's way back from a hold or a guard stop (``hexapod reset``), as one procedure over
the graph's ``Trigger`` services, free of ROS: ``call(name)`` asks one service and returns its
answer ``(success, message)`` (None: no answer), ``pause(s)`` lets the graph run meanwhile.

The order matters, and each step is taken only when an answer asks for it:

1. ``plant/reset``: the brake and a latched plant fault (refused, with the reason, into a loop
   that does not run).
2. ``guard/reset``. When it is refused because dk_observer withholds its estimates (the
   certificate refused them after a loss of samples longer than ``observer.recertify_gap``: a
   cut link, a stalled host), ``observer/reset`` certifies afresh from the start assumption (the
   platform in the assembly mode of the home pose) and the guard is asked again.
3. ``controller/reset``: the reference restarts at the measured pose; refused while the
   estimates are withheld (then as in 2) or the inputs are stale.
4. ``guard/reset`` again, for up to ``guard_again_s``, while it is refused: a stop the platform
   did not follow clears only once the re-based reference is at rest at the measured pose.

``observer/reset`` is asked only when an answer names the observer's refusal: the start
assumption is the operator's to make, and this is the operator's command.
"""

from __future__ import annotations

from collections.abc import Callable

from hexapod_control.servo_loop import ESTIMATE_WITHHELD
from hexapod_kinematics.guard.runtime import ESTIMATE_REFUSED

Answer = tuple[bool, str] | None

GUARD_AGAIN_S = 1.5
"""s: how long the guard is asked again after the controller's reset (step 4)."""
CERTIFY_S = 0.3
"""s: after ``observer/reset``, time for the next measurement to be certified and sent."""
GUARD_POLL_S = 0.2


def names_observer(answer: Answer) -> bool:
    """Is ``answer`` a refusal because dk_observer withholds its estimates?"""
    return (
        answer is not None
        and not answer[0]
        and (ESTIMATE_REFUSED in answer[1] or ESTIMATE_WITHHELD in answer[1])
    )


def recover(
    call: Callable[[str], Answer],
    pause: Callable[[float], None],
    guard_again_s: float = GUARD_AGAIN_S,
) -> dict[str, Answer]:
    """Steps 1-4 above; every service's last answer, in the order first asked."""
    answers: dict[str, Answer] = {'plant/reset': call('plant/reset')}

    def ask(name: str) -> Answer:
        answer = call(name)
        if names_observer(answer) and 'observer/reset' not in answers:
            answers['observer/reset'] = call('observer/reset')
            pause(CERTIFY_S)
            answer = call(name)
        answers[name] = answer
        return answer

    guard = ask('guard/reset')
    controller = ask('controller/reset')
    if guard is not None and not guard[0] and controller is not None:
        waited = 0.0
        while waited < guard_again_s:
            pause(GUARD_POLL_S)  # the re-based reference reaches the guard
            waited += GUARD_POLL_S
            again = call('guard/reset')
            if again is None or again[0]:
                answers['guard/reset'] = again
                break
    return answers

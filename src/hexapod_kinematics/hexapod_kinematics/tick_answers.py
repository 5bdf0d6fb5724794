"""The re-answer protocol of the loop's nodes: a tick seen again gets the same answer again.

The plant's start handshake republishes tick 0 until the loop answers it (the first answer may be
lost while discovery finishes), so every node between the plant and the controller can see the
same tick twice. A node must then send the answer it already sent, byte for byte, and change
nothing: no new computation, no state advanced twice. ``TickAnswers`` remembers the last few
answers by the stamp of the tick they answer; the node asks it before doing any work.
"""

from __future__ import annotations

from collections import OrderedDict


class TickAnswers:
    """The answers (any payload, usually CDR bytes) a node sent for its last ``depth`` ticks.

    ``remember(stamp, answer)`` after sending; ``recall(stamp)`` returns the answer already sent
    for that tick, or None when the tick is new (or so old it was forgotten).
    """

    __slots__ = ('_answers', 'depth')

    def __init__(self, depth: int = 4):
        if depth < 1:
            raise ValueError(f'depth must be >= 1, got {depth}')
        self.depth = int(depth)
        self._answers: OrderedDict[int, object] = OrderedDict()

    def remember(self, stamp: int, answer) -> None:
        """``answer`` was sent for the tick stamped ``stamp`` (ns)."""
        self._answers[stamp] = answer
        self._answers.move_to_end(stamp)
        while len(self._answers) > self.depth:
            self._answers.popitem(last=False)

    def recall(self, stamp: int):
        """The answer already sent for ``stamp``, else None."""
        return self._answers.get(stamp)

    def clear(self) -> None:
        self._answers.clear()

    def __len__(self) -> int:
        return len(self._answers)

"""Progress of long work (a replay, a report or a calibration of a long log, a benchmark) on
stderr: a bar redrawn in place on a terminal, plain lines a few seconds apart otherwise (a log
file, CI), nothing at all for work that ends within ``delay``.

    progress = Progress('report', total=reader.message_count, unit='messages')
    for m in progress.track(reader.messages()):
        ...
    progress.close()

:meth:`Progress.update` (absolute) and :meth:`Progress.advance` (relative) are cheap enough to
call per message (a clock read and a comparison); drawing is throttled to ``period``. Used by
every package's commands and the bench scripts, so it lives in the base package and imports
nothing but the standard library.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Iterable, Iterator
from typing import TextIO, TypeVar

T = TypeVar('T')
BAR_WIDTH = 24
TTY_PERIOD_S = 0.2
LINE_PERIOD_S = 5.0
DELAY_S = 1.0


def _seconds(s: float) -> str:
    s = round(s)
    return f'{s // 60}:{s % 60:02d}' if s >= 60 else f'{s} s'


def _amount(x: float) -> str:
    return f'{int(x)}' if float(x).is_integer() else f'{x:.1f}'


class Progress:
    """One job's progress.

    ``total``: the amount of work (None: unknown, then no bar and no estimate; an estimate is
    raised to what was done when exceeded); ``unit`` names it. ``enabled`` False makes every
    call but :meth:`write` a no-op. ``interactive``: redraw in place (default: when ``stream``
    is a terminal). ``period``: s between draws (0.2 on a terminal, 5 in a log). ``delay``: s
    before the first draw. ``detail``: what is being done (each update may change it).
    """

    def __init__(
        self,
        label: str,
        total: float | None = None,
        unit: str = '',
        *,
        stream: TextIO | None = None,
        enabled: bool = True,
        interactive: bool | None = None,
        period: float | None = None,
        delay: float = DELAY_S,
        detail: str = '',
    ):
        self.label = label
        self.total = total
        self.unit = unit
        self.stream = stream if stream is not None else sys.stderr
        self.enabled = enabled
        if interactive is None:
            isatty = getattr(self.stream, 'isatty', None)
            interactive = bool(isatty and isatty())
        self.interactive = interactive
        if period is None:
            period = TTY_PERIOD_S if interactive else LINE_PERIOD_S
        self.period = period
        self.done = 0.0
        self.detail = detail
        self.start = time.monotonic()
        self._next = self.start + delay
        self._drawn = False
        self._width = 0
        self._last = ''

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def update(self, done: float, detail: str | None = None) -> None:
        """``done`` of ``total`` so far (and what is being done now)."""
        self.done = done
        if self.total is not None and done > self.total:
            self.total = done
        if detail is not None:
            self.detail = detail
        if self.enabled:
            now = time.monotonic()
            if now >= self._next:
                self._next = now + self.period
                self._draw(now)

    def advance(self, amount: float = 1, detail: str | None = None) -> None:
        self.update(self.done + amount, detail)

    def track(self, items: Iterable[T], detail: str | None = None) -> Iterator[T]:
        """Yield ``items``, advancing by one after each."""
        if detail is not None:
            self.detail = detail
        for item in items:
            yield item
            self.advance()

    def write(self, text: str) -> None:
        """A line of its own (always written, also when disabled): on a terminal above the bar,
        which is then redrawn."""
        if self.interactive and self._drawn and self.enabled:
            self.stream.write('\r' + text.ljust(self._width) + '\n')
            self._draw(time.monotonic())
        else:
            self.stream.write(text + '\n')
            self.stream.flush()

    def close(self, detail: str | None = None) -> None:
        """The final state, if anything was drawn (a terminal's bar then ends its line)."""
        if detail is not None:
            self.detail = detail
        if self.enabled and self._drawn:
            self._draw(time.monotonic(), final=True)
        self.enabled = False

    def _text(self, now: float, bar: bool) -> str:
        elapsed = now - self.start
        unit = f' {self.unit}' if self.unit else ''
        parts = [f'{self.label}:']
        if self.total:
            fraction = min(1.0, max(0.0, self.done / self.total))
            if bar:
                filled = round(fraction * BAR_WIDTH)
                parts.append('[' + '#' * filled + '.' * (BAR_WIDTH - filled) + ']')
            parts.append(
                f'{100 * fraction:5.1f} % ({_amount(self.done)}/{_amount(self.total)}{unit})'
            )
            left = elapsed * (1 - fraction) / fraction if 0 < fraction < 1 else None
            parts.append(f'[{_seconds(elapsed)}' + (f', ~{_seconds(left)} left]' if left else ']'))
        else:
            parts.append(f'{_amount(self.done)}{unit} [{_seconds(elapsed)}]')
        if self.detail:
            parts.append(self.detail)
        return ' '.join(parts)

    def _draw(self, now: float, final: bool = False) -> None:
        self._drawn = True
        if self.interactive:
            text = self._text(now, bar=True)
            pad = max(0, self._width - len(text))
            self._width = len(text)
            self.stream.write('\r' + text + ' ' * pad + ('\n' if final else ''))
        else:
            text = self._text(now, bar=False)
            if final and text.split(' [')[0] == self._last.split(' [')[0]:
                return  # the last line already said it
            self._last = text
            self.stream.write(text + '\n')
        self.stream.flush()

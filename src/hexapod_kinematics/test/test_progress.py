"""Progress on a terminal (a bar redrawn in place) and in a log (plain lines), throttled, and
silent for work that ends before the first draw."""

from __future__ import annotations

import io
import itertools

from hexapod_kinematics import progress as pg


class Clock:
    def __init__(self):
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def _progress(monkeypatch, **kwargs):
    clock = Clock()
    monkeypatch.setattr(pg.time, 'monotonic', clock)
    out = io.StringIO()
    return pg.Progress('replay', stream=out, **kwargs), out, clock


def test_a_log_gets_plain_throttled_lines_and_a_final_one(monkeypatch):
    p, out, clock = _progress(monkeypatch, total=200, unit='s of log')
    assert not p.interactive  # a StringIO is no terminal
    p.update(10)
    assert out.getvalue() == ''  # within the first second
    for k in range(1, 101):
        clock.t = 100.0 + 0.1 * k
        p.update(2 * k, detail=f'{k} messages')
    lines = out.getvalue().splitlines()
    assert len(lines) == 2  # at 1 s, then 5 s later
    assert lines[0] == 'replay:  10.0 % (20/200 s of log) [1 s, ~9 s left] 10 messages'
    p.close()
    final = out.getvalue().splitlines()[-1]
    assert final.startswith('replay: 100.0 % (200/200 s of log) [10 s]'), final
    p.update(300)  # closed: nothing more
    assert len(out.getvalue().splitlines()) == 3


def test_a_terminal_gets_one_bar_redrawn_in_place(monkeypatch):
    p, out, clock = _progress(monkeypatch, total=4, unit='runs', interactive=True)
    for k in range(1, 5):
        clock.t += 1.0
        p.advance(detail=f'run {k}')
    p.close()
    text = out.getvalue()
    assert text.count('\n') == 1 and text.endswith('\n')
    frames = text.rstrip('\n').split('\r')[1:]
    assert frames[0].startswith('replay: [######..................]  25.0 % (1/4 runs)')
    assert frames[-1].startswith('replay: [########################] 100.0 % (4/4 runs)')
    for before, after in itertools.pairwise(frames):  # a shorter one is padded
        assert len(after) >= len(before.rstrip())


def test_short_work_prints_nothing_and_unknown_totals_count(monkeypatch):
    p, out, _ = _progress(monkeypatch)
    for _x in p.track(range(5)):
        pass
    p.close()
    assert out.getvalue() == ''
    q, out, _ = _progress(monkeypatch, unit='messages', delay=0.0)
    q.update(1234.0)
    assert out.getvalue() == 'replay: 1234 messages [0 s]\n'
    off, out, _clock = _progress(monkeypatch, enabled=False, delay=0.0)
    off.update(1)
    off.close()
    assert out.getvalue() == ''


def test_notes_go_above_the_bar_and_an_exceeded_estimate_grows(monkeypatch):
    p, out, clock = _progress(monkeypatch, total=2, unit='runs', interactive=True, delay=0.0)
    p.advance(detail='run 1')
    p.write('run 1: ok')
    clock.t += 1.0
    p.advance()
    p.advance()  # a third run (a retry): the estimate grows
    assert p.total == 3
    p.close()
    lines = out.getvalue().split('\n')
    assert lines[0].split('\r')[-1].startswith('run 1: ok')
    assert lines[1].split('\r')[-1].startswith('replay: [####')
    assert '100.0 % (3/3 runs)' in lines[1].split('\r')[-1]
    log, out, _ = _progress(monkeypatch, enabled=False)
    log.write('a note')  # a note is written even when the progress is off
    assert out.getvalue() == 'a note\n'

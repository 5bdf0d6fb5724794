"""The plant's loop bookkeeping: misses, latencies and the attribution of misses to VM stalls."""

import numpy as np
import pytest

from hexapod_sim.loop_stats import LoopStats

P = 1_000_000  # 1 kHz


def _run(seed: int, ticks: int = 3000):
    """A realtime-like run: ticks due every period, answers late or missing at random, and the
    loop now and then idle for a long gap (a stall) or busy for one (not a stall)."""
    rng = np.random.default_rng(seed)
    stats = LoopStats(P, stall_threshold_ns=3 * P)
    wall = cpu = 10 * P
    for k in range(ticks):
        due = 10 * P + k * P
        gap = rng.choice([0, 0, 0, 0, 4 * P, 7 * P]) if k % 50 == 0 else 0
        busy = rng.random() < 0.5
        wall = max(wall, due) + gap
        cpu += gap if busy else gap // 10  # a busy gap is our own work, not a stall
        stats.loop(wall, cpu, due)
        published = 0 if rng.random() < 0.02 else due + 1000
        stats.tick(k, due, published)
        if published and rng.random() < 0.9:
            stats.answer(k, due + int(rng.integers(50_000, 2 * P)))
        stats.close_tick(k, due + P)
    return stats


def _in_stall_brute_force(stats: LoopStats, first: int, last: int) -> int:
    count = 0
    for k in range(first, last):
        if stats.missed[k] and any(
            s < stats.due[k] + P and e > stats.due[k] for s, e in stats.stalls
        ):
            count += 1
    return count


@pytest.mark.parametrize('seed', range(5))
def test_misses_in_stalls_match_the_interval_rule_tick_by_tick(seed):
    stats = _run(seed)
    assert stats.stalls, 'the run has stalls to attribute'
    for first, last in [(0, None), (0, 1000), (1000, 2000), (1999, 3000)]:
        summary = stats.summary(first, last)
        stop = stats.decided if last is None else last
        assert summary.misses_in_stalls == _in_stall_brute_force(stats, first, stop)
    whole = stats.summary()
    assert 0 < whole.misses_in_stalls < whole.misses


def test_only_an_idle_gap_is_a_stall():
    stats = LoopStats(P, stall_threshold_ns=3 * P)
    stats.loop(0, 0)
    stats.loop(5 * P, 4 * P)  # 5 ms late, 4 ms of it on the CPU: our own long callback
    stats.loop(11 * P, 4 * P + P // 10)  # 6 ms late, almost no CPU: the VM did not run us
    assert stats.stalls == [(5 * P, 11 * P)]


def test_window_summaries_add_up_to_the_run():
    stats = _run(7)
    whole = stats.summary()
    parts = [stats.summary(a, a + 500) for a in range(0, stats.decided, 500)]
    for key in ('ticks', 'answered', 'misses', 'misses_in_stalls', 'skipped'):
        assert sum(getattr(p, key) for p in parts) == getattr(whole, key)
    lat = [
        (a - p) / 1e3
        for p, a in zip(stats.published.tolist(), stats.answered.tolist(), strict=True)
        if p > 0 and a > 0
    ]
    assert whole.latency_p99_us == pytest.approx(np.percentile(lat, 99))
    assert whole.latency_max_us == pytest.approx(max(lat))

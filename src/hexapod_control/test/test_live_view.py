"""The live view's policy without DDS or a server: client counts fed from other threads, log
times from stamps, and the graph's extras in the node list."""

from __future__ import annotations

import threading

import pytest

from hexapod_control.graph import EXTRAS, GRAPH, select
from hexapod_control.live_view import ClientSubscriptions, LogTimes


def test_a_channel_is_taken_while_some_client_subscribes_to_it():
    subs = ClientSubscriptions()
    assert subs.update() == set()
    subs.subscribe(1)
    subs.subscribe(1)  # a second client
    subs.subscribe(2)
    assert subs.update() == {1, 2}
    subs.unsubscribe(1)
    assert subs.update() == {1, 2}  # one client left on 1
    subs.unsubscribe(1)
    subs.unsubscribe(2)
    assert subs.update() == set()
    subs.unsubscribe(3)  # never subscribed: ignored
    subs.subscribe(4)
    subs.unsubscribe(4)  # both between two updates
    assert subs.update() == set()
    assert subs.counts == {}


def test_a_forgotten_channel_ignores_its_clients_late_unsubscribes():
    subs = ClientSubscriptions()
    subs.subscribe(5)
    subs.subscribe(5)
    subs.update()
    subs.forget(5)  # the node closed the channel
    subs.unsubscribe(5)  # then the server reports its clients
    subs.unsubscribe(5)
    subs.subscribe(6)
    assert subs.update() == {6}
    assert subs.counts == {6: 1}


def test_events_from_many_threads_are_all_counted():
    subs = ClientSubscriptions()

    def client(channel: int):
        for _ in range(1000):
            subs.subscribe(channel)
        for _ in range(999):
            subs.unsubscribe(channel)

    threads = [threading.Thread(target=client, args=(c % 3,)) for c in range(6)]
    for t in threads:
        t.start()
    while any(t.is_alive() for t in threads):
        subs.update()  # the reader applies events while the writers still queue them
    for t in threads:
        t.join()
    assert subs.update() == {0, 1, 2}
    assert subs.counts == {0: 2, 1: 2, 2: 2}


def test_log_times_follow_the_stamps():
    times = LogTimes()
    assert times.unstamped() == 0  # nothing seen yet
    assert times.stamped(5_000_000) == 5_000_000
    assert times.unstamped() == 5_000_000
    assert times.stamped(3_000_000) == 3_000_000  # an older stamp keeps its own time
    assert times.unstamped() == 5_000_000  # but never moves the newest back


def test_extras_start_only_when_asked_for():
    loop = {s.name for s in GRAPH if not s.extra}
    assert EXTRAS == ('foxglove',)
    assert {s.name for s in select()} == loop
    assert {s.name for s in select(extras='foxglove')} == loop | {'foxglove'}
    assert {s.name for s in select('plant', extras='foxglove')} == {'plant', 'foxglove'}
    assert {s.name for s in select(without='guard', extras=' foxglove, ')} == (
        loop - {'guard'} | {'foxglove'}
    )
    with pytest.raises(ValueError, match=r"unknown extra\(s\) \['rviz'\]; --with takes"):
        select(extras='foxglove,rviz')
    with pytest.raises(ValueError, match='unknown node'):
        select('foxglove')  # an extra is not a loop node

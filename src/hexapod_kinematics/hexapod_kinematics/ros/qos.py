"""QoS profiles of the hexapod graph's topics (one place, used by every node and client)."""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

# Loop topics (joint states, estimates, commands, references): reliable, so a lockstep run never
# depends on a lost sample; a deep enough writer history that the recorder's reader never loses
# one either. In lockstep the loop's subscribers keep every sample (each answer is needed, and
# they drop stale ones by stamp); in realtime only the newest (``loop_subscription_qos``).
LOOP_PUB_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=50,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
LOOP_SUB_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
LOOP_SUB_QOS_NEWEST = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
REFERENCE_SUB_QOS_NEWEST = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=2,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)


def loop_subscription_qos(timing_mode: str, reference: bool = False) -> QoSProfile:
    """The loop subscriptions' QoS in this timing mode.

    ``lockstep`` needs every answer (a reference a tick ahead must not be dropped): a few deep.
    ``realtime`` needs the newest sample: a consumer that falls behind finds only the newest
    message waiting (the executor's events for the ones it superseded take nothing), so no
    backlog builds and latency stays bounded when the host is busy: overload degrades (more
    misses, the zero-order hold) instead of collapsing into a queue of stale work. The
    ``reference`` topics keep two: one clock tick sends the references of ticks k and k+1
    together (at the start, and after the trajectory skipped ticks it was late for), and the
    controller answers tick k with the reference of tick k.
    """
    if timing_mode != 'realtime':
        return LOOP_SUB_QOS
    return REFERENCE_SUB_QOS_NEWEST if reference else LOOP_SUB_QOS_NEWEST


# User commands and statuses: reliable, a few deep.
COMMAND_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=10,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
# Commands in, their statuses out (trajectory): deep enough that a burst of commands, and the
# status of each, is not lost while the node plans (every command gets a status).
COMMAND_QUEUE_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1000,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
)
# Latched state (guard/state): a late joiner gets the last verdict.
LATCHED_QOS = QoSProfile(
    history=HistoryPolicy.KEEP_LAST,
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)

"""What rosbag2 (Jazzy) reads from an MCAP log beside the MCAP records themselves: QoS profiles
in its YAML (the channels' ``offered_qos_profiles``) and the BagMetadata of the ``rosbag2``
metadata record. No ROS import."""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import yaml

from hexapod_sim.mcap_log.errors import LogError

ROSBAG2_METADATA_VERSION = 9  # rosbag2 Jazzy (0.26.x): QoS policies as strings
ROS_DISTRO = 'jazzy'
DURATION_INFINITE_NS = 2**63 - 1  # RMW_DURATION_INFINITE = {9223372036 s, 854775807 ns}

# --- QoS profiles in rosbag2's format ---------------------------------------------------------

# rmw enum value -> the string of rmw_qos_*_policy_to_str (rmw/qos_string_conversions.c)
_HISTORY = {0: 'system_default', 1: 'keep_last', 2: 'keep_all', 3: 'unknown'}
_RELIABILITY = {
    0: 'system_default',
    1: 'reliable',
    2: 'best_effort',
    3: 'unknown',
    4: 'best_available',
}
_DURABILITY = {
    0: 'system_default',
    1: 'transient_local',
    2: 'volatile',
    3: 'unknown',
    4: 'best_available',
}
# 2 is the deprecated MANUAL_BY_NODE, which has no string
_LIVELINESS = {
    0: 'system_default',
    1: 'automatic',
    3: 'manual_by_topic',
    4: 'unknown',
    5: 'best_available',
}


def _rmw_time(ns: int) -> dict[str, int]:
    ns = int(ns)
    if ns < 0:
        raise LogError(f'QoS duration must be >= 0 ns, got {ns}')
    sec, nsec = divmod(min(ns, DURATION_INFINITE_NS), 1_000_000_000)
    return {'sec': sec, 'nsec': nsec}


def qos_profile(
    history: str = 'keep_last',
    depth: int = 10,
    reliability: str = 'reliable',
    durability: str = 'volatile',
    deadline_ns: int = 0,
    lifespan_ns: int = 0,
    liveliness: str = 'automatic',
    liveliness_lease_duration_ns: int = 0,
    avoid_ros_namespace_conventions: bool = False,
) -> dict[str, Any]:
    """One QoS profile as rosbag2 serialises it for Jazzy (metadata version 9).

    rosbag2_storage ``qos.cpp`` (``convert<Rosbag2QoS>::encode`` with version 9): the policies are
    the strings of ``rmw_qos_*_policy_to_str`` (``keep_last``, ``reliable``, ``transient_local``,
    ``automatic``, ...), durations are ``{sec, nsec}`` maps (0/0 = unspecified, the middleware
    default; 9223372036/854775807 = infinite), keys in this order::

        - history: keep_last
          depth: 10
          reliability: reliable
          durability: volatile
          deadline: {sec: 0, nsec: 0}
          lifespan: {sec: 0, nsec: 0}
          liveliness: automatic
          liveliness_lease_duration: {sec: 0, nsec: 0}
          avoid_ros_namespace_conventions: false

    Endpoints discovered on the DDS graph report history ``unknown``, depth 0 and infinite
    durations; that is what rosbag2 records for them, and what the recorder records too.
    """
    for value, allowed, what in (
        (history, _HISTORY, 'history'),
        (reliability, _RELIABILITY, 'reliability'),
        (durability, _DURABILITY, 'durability'),
        (liveliness, _LIVELINESS, 'liveliness'),
    ):
        if value not in allowed.values():
            raise LogError(f'QoS {what} must be one of {tuple(allowed.values())}, got {value!r}')
    if int(depth) < 0:
        raise LogError(f'QoS depth must be >= 0, got {depth}')
    return {
        'history': history,
        'depth': int(depth),
        'reliability': reliability,
        'durability': durability,
        'deadline': _rmw_time(deadline_ns),
        'lifespan': _rmw_time(lifespan_ns),
        'liveliness': liveliness,
        'liveliness_lease_duration': _rmw_time(liveliness_lease_duration_ns),
        'avoid_ros_namespace_conventions': bool(avoid_ros_namespace_conventions),
    }


def qos_profiles_to_yaml(profiles: Sequence[Mapping[str, Any]]) -> str:
    """The channel-metadata string: a YAML block sequence of QoS dicts ('' for none, as rosbag2
    writes an empty vector)."""
    if not profiles:
        return ''
    return yaml.safe_dump(
        [dict(p) for p in profiles], sort_keys=False, default_flow_style=False
    ).rstrip('\n')


def qos_profiles_from_yaml(text: str) -> list[dict[str, Any]]:
    """Parse ``offered_qos_profiles`` channel metadata (version 9 strings, or the integer policies
    of older rosbag2 versions, mapped to their names)."""
    if not text or not text.strip():
        return []
    items = yaml.safe_load(text)
    if not isinstance(items, list):
        raise LogError(f'offered_qos_profiles is not a YAML list: {text[:80]!r}')
    out = []
    for item in items:
        prof = dict(item)
        for key, names in (
            ('history', _HISTORY),
            ('reliability', _RELIABILITY),
            ('durability', _DURABILITY),
            ('liveliness', _LIVELINESS),
        ):
            v = prof.get(key)
            if isinstance(v, int) and not isinstance(v, bool):
                prof[key] = names.get(v, 'unknown')
        out.append(prof)
    return out


# --- BagMetadata --------------------------------------------------------------------------------


@dataclass
class BagTopic:
    """One topic of a bag: its channel's type, offered QoS profiles, RIHS01 hash (None: none)
    and message count."""

    topic: str
    type_name: str
    qos_profiles: list[dict[str, Any]]
    type_hash: str | None
    count: int = 0


def bag_metadata(
    file_name: str,
    topics: Iterable[BagTopic],
    message_count: int,
    start_ns: int | None,
    end_ns: int | None,
    custom_data: Mapping[str, str] | None = None,
) -> dict[str, Any]:
    """The BagMetadata rosbag2 Jazzy serialises (``rosbag2_storage/yaml.hpp``
    ``convert<BagMetadata>::encode``, metadata version 9) for a one-file bag, as a dict in
    rosbag2's key order. ``start_ns``/``end_ns``: the log-time span (None: no message).

    ``compression_format``/``compression_mode`` are empty: chunk compression is MCAP's own,
    not rosbag2 compression. ``relative_file_paths`` and ``files`` name ``file_name`` alone.
    """
    start = start_ns or 0
    duration = (end_ns - start_ns) if start_ns is not None else 0
    return {
        'version': ROSBAG2_METADATA_VERSION,
        'storage_identifier': 'mcap',
        'duration': {'nanoseconds': duration},
        'starting_time': {'nanoseconds_since_epoch': start},
        'message_count': message_count,
        'topics_with_message_count': [
            {
                'topic_metadata': {
                    'name': t.topic,
                    'type': t.type_name,
                    'serialization_format': 'cdr',
                    'offered_qos_profiles': [dict(p) for p in t.qos_profiles],
                    'type_description_hash': t.type_hash or '',
                },
                'message_count': t.count,
            }
            for t in topics
        ],
        'compression_format': '',
        'compression_mode': '',
        'relative_file_paths': [file_name],
        'files': [
            {
                'path': file_name,
                'starting_time': {'nanoseconds_since_epoch': start},
                'duration': {'nanoseconds': duration},
                'message_count': message_count,
            }
        ],
        'custom_data': dict(custom_data or {}) or None,
        'ros_distro': ROS_DISTRO,
    }


def bag_metadata_yaml(metadata: Mapping[str, Any]) -> str:
    """The ``serialized_metadata`` text of the ``rosbag2`` metadata record."""
    return yaml.safe_dump(dict(metadata), sort_keys=False, default_flow_style=False)

"""MCAP logs that ``ros2 bag``, Foxglove, ``rosbags`` and ``mcap_ros2`` read unchanged: a writer
(``writer``), a validating reader (``reader``), the rosbag2 formats they carry (``rosbag2``:
QoS YAML, BagMetadata), publish times read from payloads (``stamps``) and the ``recover``
command for logs whose writer was killed. No ROS import (the ROS side is
:mod:`hexapod_sim.ros.recorder`).

File layout (what :class:`LogWriter` writes; DESIGN.md "Logs (MCAP)", reference/peers.md §4):

- MCAP header profile ``ros2``, library ``hexapod-mcap-log/<version> mcap-python/<version>``.
- One schema per message type: name ``pkg/msg/Type``, encoding ``ros2msg``, data the full
  concatenated definition exactly as rosbag2 writes it (:mod:`hexapod_kinematics.msgdefs`).
- One channel per topic: message encoding ``cdr``; metadata ``offered_qos_profiles`` (a YAML list
  of QoS dicts in rosbag2's metadata-version-9 format, the Jazzy one, see
  :func:`qos_profile`) and ``topic_type_hash`` (the RIHS01 hash rosidl generated for the type;
  omitted when the type description is not installed).
- Messages in zstd (or lz4) chunks, each with message indexes. A chunk is closed when it holds
  ``chunk_size`` bytes (1 MiB), when the next message would make it span more than
  ``chunk_interval_ns`` (1 s) of log time, or when it has been open that long in wall time; so a
  process killed with SIGKILL loses at most the open chunk, at most ~1 s of messages (plus the
  few ms still queued for the writer thread).
- At :meth:`LogWriter.finish`: a Metadata record named ``rosbag2`` with key
  ``serialized_metadata`` (the BagMetadata YAML rosbag2 Jazzy writes, version 9: see
  :func:`~hexapod_sim.mcap_log.rosbag2.bag_metadata`), then the summary section: schemas,
  channels, Statistics (rosbag2_storage_mcap reads message counts, start time and duration from
  it), chunk and metadata indexes, summary offsets, footer.

Timestamps are integer nanoseconds. ``log_time`` is when the recorder received (or produced) the
message on its clock, ``publish_time`` when the publisher sent it (see
:mod:`hexapod_sim.ros.recorder` for the clocks the recorder uses). Payloads are never decoded on
the write path; by default a writer thread builds the records and compresses the chunks, so the
caller's cost is a queue append.

Pitfall: ``rclpy.serialization.serialize_message`` returns the rmw's *estimated* length, which
for some messages with an empty float64 sequence (an effort-only JointState, a
JointTrajectoryPoint without efforts) is 8 bytes longer than the CDR: mcap_ros2, rclpy and
Foxglove ignore the tail, rosbags refuses the message ("CDR message size mismatch"). Bytes taken
from DDS (raw subscriptions) are exact.

:class:`LogReader` opens a log, checks it (missing, empty, not MCAP, wrong profile: ``LogError``
naming the file), and iterates ``(topic, type_name, data, log_time_ns, publish_time_ns)`` in
log-time order. A file without a valid footer/summary (the writing process was killed) is not an
error: every message of every complete chunk is recovered by a sequential read (``mcap``'s
StreamReader), with a ``LogTruncatedWarning`` saying the summary is missing. ``recover`` rewrites
such a file into a finalised one (:mod:`hexapod_sim.mcap_log.recover`).
"""

from hexapod_sim.mcap_log.errors import LogError, LogTruncatedWarning
from hexapod_sim.mcap_log.reader import LogMessage, LogReader, Scan, TopicInfo, decoded_messages
from hexapod_sim.mcap_log.rosbag2 import (
    DURATION_INFINITE_NS,
    qos_profile,
    qos_profiles_from_yaml,
    qos_profiles_to_yaml,
)
from hexapod_sim.mcap_log.stamps import cdr_stamp_ns, publish_time_ns, starts_with_stamp
from hexapod_sim.mcap_log.writer import LIBRARY, LogWriter, default_log_path

__all__ = [
    'DURATION_INFINITE_NS',
    'LIBRARY',
    'LogError',
    'LogMessage',
    'LogReader',
    'LogTruncatedWarning',
    'LogWriter',
    'Scan',
    'TopicInfo',
    'cdr_stamp_ns',
    'decoded_messages',
    'default_log_path',
    'publish_time_ns',
    'qos_profile',
    'qos_profiles_from_yaml',
    'qos_profiles_to_yaml',
    'starts_with_stamp',
]

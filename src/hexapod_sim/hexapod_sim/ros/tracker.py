"""The plant's simulated pose tracker on ``platform/pose_measured``
(geometry_msgs/PoseWithCovarianceStamped, frame ``hexapod_base``): the true pose of the tick it
samples plus noise (``hexapod_sim.sensors.PoseTracker``), stamped with that tick, every
``TrackerConfig.every`` ticks, as CDR bytes."""

from __future__ import annotations

import numpy as np
from geometry_msgs.msg import PoseWithCovarianceStamped
from rclpy.node import Node

from hexapod_kinematics.ros import cdr
from hexapod_kinematics.ros.conversions import BASE_FRAME
from hexapod_kinematics.ros.qos import LOOP_PUB_QOS
from hexapod_kinematics.ros.tap import LoopPublisher
from hexapod_sim.sensors import PoseTracker, TrackerConfig

TOPIC = 'platform/pose_measured'


class TrackerOutput:
    """The publisher and the sampling of one plant's tracker."""

    def __init__(self, node: Node, config: TrackerConfig, period_ns: int) -> None:
        self.tracker = PoseTracker(config)
        self.every = config.every(period_ns)
        self.encoder = cdr.pose_with_covariance_encoder(BASE_FRAME)
        self.publisher = LoopPublisher(node, PoseWithCovarianceStamped, TOPIC, LOOP_PUB_QOS)

    def sample(self, k: int, t_ns: int, p: np.ndarray, R: np.ndarray) -> bytes | None:
        """The message of tick ``k`` (at ``t_ns``) with the true pose (p, R), or None when tick
        ``k`` is not a sampling tick."""
        if k % self.every:
            return None
        return self.encoder.encode(t_ns, self.tracker.measure(p, R))

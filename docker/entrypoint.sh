#!/usr/bin/env bash
# Source ROS and the workspace, then run the command (default: ros2 launch ...).
set -e
. /opt/ros/jazzy/setup.bash
. /ws/install/setup.bash
exec "$@"

# hexapod on a ROS 2 Jazzy install: colcon build, then `ros2 launch`.
#
# NOT BUILT on the development machine (it has no Docker engine); kept minimal and written from
# the documented behaviour of the ros:jazzy image (Ubuntu 24.04, Python 3.12).
#
#   docker build -f docker/Dockerfile -t hexapod .
#   docker run --rm -it -v $PWD/runs:/ws/runs hexapod            # whole graph, default params
#   docker run --rm -it hexapod ros2 launch hexapod_control hexapod.launch.py layout:=composed

FROM ros:jazzy-ros-base

# ROS packages from apt: rclpy, messages, launch. ros-jazzy-pinocchio (3.x) is not used: the plant
# needs Pinocchio 4's closed-loop API, so pin comes from PyPI with the other non-apt packages.
RUN apt-get update && apt-get install -y --no-install-recommends \
        python3-pip python3-colcon-common-extensions \
        ros-jazzy-diagnostic-msgs ros-jazzy-visualization-msgs ros-jazzy-trajectory-msgs \
        ros-jazzy-std-srvs ros-jazzy-rosgraph-msgs \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /ws
COPY docker/requirements-ros.txt /tmp/requirements-ros.txt
# Ubuntu 24.04 marks the system Python as externally managed (PEP 668).
RUN pip3 install --no-cache-dir --break-system-packages -r /tmp/requirements-ros.txt

COPY config /ws/config
COPY src /ws/src
RUN . /opt/ros/jazzy/setup.sh && colcon build --base-paths src

COPY docker/entrypoint.sh /entrypoint.sh
ENTRYPOINT ["/entrypoint.sh"]
CMD ["ros2", "launch", "hexapod_control", "hexapod.launch.py"]

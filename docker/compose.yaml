# docker compose -f docker/compose.yaml up   (not run here: no Docker engine on the dev machine)
# The graph in one container (separate processes, Fast DDS on the host network so Foxglove or
# other hosts in the same ROS_DOMAIN_ID see the topics), the logs in ./runs.
services:
  hexapod:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    image: hexapod:latest
    network_mode: host
    ipc: host              # Fast DDS shared-memory transport between the node processes
    environment:
      - ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-0}
    volumes:
      - ../runs:/ws/runs
    command: ["ros2", "launch", "hexapod_control", "hexapod.launch.py"]

# micrl on ROS 2 Jazzy (Ubuntu 24.04). Build from the repository root:
#   docker build -f docker/Dockerfile -t micrl .
FROM ros:jazzy-ros-base

SHELL ["/bin/bash", "-o", "pipefail", "-c"]

# Ubuntu pins move with the base image; the ROS base tag fixes the distribution.
# hadolint ignore=DL3008
RUN apt-get update \
    && apt-get install -y --no-install-recommends python3-venv python3-pip make git \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /opt/micrl
COPY requirements.txt ./
# The image has ROS from apt; the venv adds the pinned Python stack beside it.
RUN python3 -m venv --system-site-packages .venv \
    && .venv/bin/pip install --no-cache-dir -r requirements.txt

COPY . .
RUN source /opt/ros/jazzy/setup.bash && make build

ENV AMENT_PREFIX_PATH=/opt/micrl/ros_ws/install/drone_sim:/opt/micrl/ros_ws/install/demo_recorder:/opt/micrl/ros_ws/install/micrl_planner:/opt/ros/jazzy
CMD ["/opt/micrl/.venv/bin/micrl", "demo"]

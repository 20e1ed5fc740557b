# micrl on ROS 2 Jazzy (Ubuntu 24.04, Python 3.12). Build from the repository root:
#   docker build -f docker/Dockerfile -t micrl .
#   docker run --rm micrl                      # make demo's job, headless
#   docker run --rm -it micrl bash -c 'source ros_ws/install/setup.bash && ros2 run micrl_planner evaluate'
# ROS (rclpy, common_interfaces, Fast DDS, the ros2 CLI) comes from the image's apt packages;
# the venv adds the rest of requirements.lock (its ros-* PyPI wheels are left out here).
FROM ros:jazzy-ros-base

SHELL ["/bin/bash", "-o", "pipefail", "-c"]

# Ubuntu pins move with the base image; the ROS base tag fixes the distribution.
# hadolint ignore=DL3008
RUN apt-get update \
    && apt-get install -y --no-install-recommends python3-venv python3-pip make git \
       ros-jazzy-rmw-fastrtps-cpp ros-jazzy-nav-msgs ros-jazzy-visualization-msgs \
       ros-jazzy-std-srvs \
    && rm -rf /var/lib/apt/lists/*

WORKDIR /opt/micrl
COPY requirements.lock ./
# The pinned set of requirements.lock, less its ROS wheels (ros-*: the apt packages above
# provide ROS) and torch, whose CPU build (the default PyPI wheel pulls several GB of CUDA
# libraries) comes from PyTorch's index at the locked version; the lock's torch hash is
# the Python 3.11 wheel's, so torch is installed first, by version, and then skipped.
RUN python3 -m venv --system-site-packages .venv \
    && awk '/^[^ #]/ { skip = /^(ros-|torch==)/ } !skip' requirements.lock \
       > /tmp/requirements-docker.lock \
    && .venv/bin/pip install --no-cache-dir --index-url https://download.pytorch.org/whl/cpu \
       "torch==$(sed -n 's/^torch==\([^ ]*\).*/\1/p' requirements.lock)" \
    && .venv/bin/pip install --no-cache-dir --require-hashes -r /tmp/requirements-docker.lock \
    && touch .venv/.installed

COPY . .
RUN source /opt/ros/jazzy/setup.bash && make build

ENV RMW_IMPLEMENTATION=rmw_fastrtps_cpp
CMD ["bash", "-c", "source /opt/ros/jazzy/setup.bash && source ros_ws/install/setup.bash && .venv/bin/micrl demo"]

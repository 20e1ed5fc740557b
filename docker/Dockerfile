# micrl on ROS 2 Jazzy (Ubuntu 24.04, Python 3.12), with what a PX4 or ArduPilot integrator
# needs beside it: MAVROS, nav2_msgs and eProsima's Micro XRCE-DDS Agent. Build from the
# repository root:
#   docker build -f docker/Dockerfile -t micrl .
#   docker run --rm -v "$PWD/out:/opt/micrl/out" micrl      # make demo's job, headless
#   docker run --rm -it -v "$PWD/out:/opt/micrl/out" micrl bash -c 'source ros_ws/install/setup.bash && ros2 run micrl_planner evaluate'
# The outputs (out/demo/: the bag and the .rrd) go to the volume /opt/micrl/out: with the -v
# above, to ./out on the host (written as root). docs/install.md has the rest.
# Against a SITL on the same host, with a bag the demo above wrote. --network host (Docker on
# Linux only) puts the container on the host's network: the UDP/TCP ports the autopilot talks
# on, and DDS discovery with ROS 2 nodes on the host (with --ipc host too for Fast DDS's shared
# memory transport between them).
#   PX4 SITL (its uXRCE-DDS client sends to UDP 8888 on localhost): the agent and adapt --px4
#   docker run --rm -it --network host -v "$PWD/out:/opt/micrl/out" micrl bash -c 'source ros_ws/install/setup.bash; MicroXRCEAgent udp4 -p 8888 & ros2 run micrl_planner adapt out/demo/demo-seed0-0 --px4'
#   ArduPilot SITL over MAVLink: tcp:127.0.0.1:5760 (SITL's own port, while no MAVProxy holds
#   it), or udpin:0.0.0.0:14550 (where sim_vehicle.py's MAVProxy forwards)
#   docker run --rm -it --network host -v "$PWD/out:/opt/micrl/out" micrl bash -c 'source ros_ws/install/setup.bash && ros2 run micrl_planner adapt out/demo/demo-seed0-0 --mavlink tcp:127.0.0.1:5760'
# ROS (rclpy, common_interfaces, Fast DDS, the ros2 CLI) comes from the image's apt packages;
# the venv adds the rest of requirements-py312.lock (its ros-* PyPI wheels are left out here).

# The Micro XRCE-DDS Agent, built from source as PX4's uXRCE-DDS guide does (PX4-Autopilot's
# docs/en/middleware/uxrce_dds.md: git clone -b v2.4.3, cmake, make, make install, ldconfig;
# v2.4.3 is also the tag it names for Jazzy, and PX4's client is not compatible with agent
# v3.x). The tag is pinned and checked against its commit (for another tag set both build
# args). The agent's superbuild fetches its own dependencies from GitHub (Fast-CDR 2.2.x and
# Fast-DDS 2.14.x release branches, foonathan memory v0.7-3, spdlog v1.9.2, the XRCE-DDS client
# v2.4.3) and gives its Fast-CDR and Fast-DDS full-version sonames, so they do not stand in for
# ROS's. It is installed into its own prefix, not /usr/local (where CMake and the compiler look
# by default), so that make build sees only ROS's Fast DDS; only that prefix is copied into the
# image, not this stage's build tree.
FROM ros:jazzy-ros-base AS xrce-agent
ARG XRCE_AGENT_TAG=v2.4.3
ARG XRCE_AGENT_COMMIT=73622810d984349b80bbac0ef55fc0b694d62222
SHELL ["/bin/bash", "-o", "pipefail", "-c"]
# hadolint ignore=DL3008
RUN apt-get update \
    && apt-get install -y --no-install-recommends cmake g++ make git ca-certificates \
    && rm -rf /var/lib/apt/lists/*
RUN git clone --depth 1 -b "$XRCE_AGENT_TAG" \
       https://github.com/eProsima/Micro-XRCE-DDS-Agent.git /tmp/xrce-agent \
    && test "$(git -C /tmp/xrce-agent rev-parse HEAD)" = "$XRCE_AGENT_COMMIT" \
    && cmake -S /tmp/xrce-agent -B /tmp/xrce-agent/build \
       -DCMAKE_BUILD_TYPE=Release -DCMAKE_INSTALL_PREFIX=/opt/micro-xrce-dds-agent \
    && make -C /tmp/xrce-agent/build -j"$(nproc)" \
    && make -C /tmp/xrce-agent/build install \
    && rm -rf /tmp/xrce-agent

FROM ros:jazzy-ros-base

# Where torch's CPU build is found (PyTorch's index; a mirror of it works too).
ARG TORCH_WHEELS=https://download.pytorch.org/whl/cpu/torch/

SHELL ["/bin/bash", "-o", "pipefail", "-c"]

# Ubuntu pins move with the base image; the ROS base tag fixes the distribution. g++ and
# python3-dev build pybullet 3.2.7, which has no wheel for Python 3.12 (pip compiles its sdist).
# nav2_msgs from apt, so make build skips building interfaces/nav2_msgs (the Makefile's IFACES
# rule); MAVROS for the MAVLink side; geographiclib-tools, wget and bzip2 for MAVROS's datasets.
# hadolint ignore=DL3008
RUN apt-get update \
    && apt-get install -y --no-install-recommends python3-venv python3-pip python3-dev g++ \
       make git ros-jazzy-rmw-fastrtps-cpp ros-jazzy-nav-msgs ros-jazzy-visualization-msgs \
       ros-jazzy-std-srvs ros-jazzy-nav2-msgs ros-jazzy-mavros ros-jazzy-mavros-extras \
       geographiclib-tools wget bzip2 ca-certificates \
    && rm -rf /var/lib/apt/lists/*

# The GeographicLib datasets MAVROS needs (geoid egm96-5, gravity egm96, magnetic emm2015).
# mavros/CMakeLists.txt (mavlink/mavros, branch ros2) installs
# scripts/install_geographiclib_datasets.sh into lib/mavros, i.e.
# /opt/ros/jazzy/lib/mavros/install_geographiclib_datasets.sh here. The script reports a failed
# download but exits 0, so the datasets are checked after it.
RUN /opt/ros/jazzy/lib/mavros/install_geographiclib_datasets.sh \
    && for m in geoids/egm96-5 gravity/egm96 magnetic/emm2015; do \
         compgen -G "/usr/share/GeographicLib/$m*" || compgen -G "/usr/local/share/GeographicLib/$m*" \
         || { echo "GeographicLib dataset $m is missing" >&2; exit 1; }; \
       done

# The agent from its stage; its libraries found through ld.so.conf.d (PX4's ldconfig step).
COPY --from=xrce-agent /opt/micro-xrce-dds-agent /opt/micro-xrce-dds-agent
RUN find /opt/micro-xrce-dds-agent -name '*.so*' -printf '%h\n' | sort -u \
       > /etc/ld.so.conf.d/micro-xrce-dds-agent.conf \
    && ldconfig \
    && ln -s /opt/micro-xrce-dds-agent/bin/MicroXRCEAgent /usr/local/bin/MicroXRCEAgent \
    && test -x /usr/local/bin/MicroXRCEAgent \
    && ! ldd /usr/local/bin/MicroXRCEAgent | grep 'not found'

WORKDIR /opt/micrl
COPY requirements-py312.lock ./
# The lock for the image's Python (3.12), hash-checked, less its ROS wheels (ros-*: the apt
# packages above provide ROS); torch==2.13.0+cpu comes from TORCH_WHEELS, the rest from PyPI.
RUN test "$(python3 -c 'import sys; print("%d.%d" % sys.version_info[:2])')" = 3.12 \
    && python3 -m venv --system-site-packages .venv \
    && awk '/^[^ #]/ { skip = /^ros-/ } !skip' requirements-py312.lock \
       > /tmp/requirements-docker.lock \
    && .venv/bin/pip install --no-cache-dir --require-hashes --find-links "$TORCH_WHEELS" \
       -r /tmp/requirements-docker.lock \
    && touch .venv/.installed

COPY . .
# make build: px4_msgs (no apt package) is built from interfaces/px4_msgs into the venv,
# tf2_msgs and nav2_msgs come from ROS.
RUN source /opt/ros/jazzy/setup.bash && make build

ENV RMW_IMPLEMENTATION=rmw_fastrtps_cpp
# px4_msgs' libraries in the venv (natively the ros-wheels-bootstrapper wheel, left out here,
# adds them); sourcing ROS's setup.bash prepends its own paths and keeps this one.
ENV LD_LIBRARY_PATH=/opt/micrl/.venv/lib
VOLUME /opt/micrl/out
CMD ["bash", "-c", "source /opt/ros/jazzy/setup.bash && source ros_ws/install/setup.bash && .venv/bin/micrl demo"]

# Active-perception nodes on ROS 2 Jazzy (Ubuntu 24.04, Python 3.12).
# Build from the repository root (BuildKit reads docker/Dockerfile.dockerignore):
#   docker build -f docker/Dockerfile -t ap:cpu .
#   docker build -f docker/Dockerfile -t ap:cuda \
#     --build-arg TORCH_INDEX_URL=https://download.pytorch.org/whl/cu128 .
# How to run the nodes across containers and hosts: docs/docker.md.
FROM ros:jazzy

ARG TORCH_VERSION=2.13.0
# CPU wheels by default; a CUDA index (cu126, cu128, ...) for the GPU image.
ARG TORCH_INDEX_URL=https://download.pytorch.org/whl/cpu

# rclpy, the message packages and Fast DDS come from the ROS distribution, not from pip.
RUN apt-get update \
    && DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends \
        python3-venv python3-pip \
        ros-jazzy-rclpy ros-jazzy-common-interfaces ros-jazzy-rmw-fastrtps-cpp \
    && rm -rf /var/lib/apt/lists/*

# The venv sees the distribution's Python packages (and the PYTHONPATH that
# /opt/ros/jazzy/setup.bash sets); torch and the project's other dependencies go into it.
RUN python3 -m venv --system-site-packages /opt/venv
ENV PATH=/opt/venv/bin:$PATH
RUN pip install --no-cache-dir "torch==${TORCH_VERSION}" --index-url "${TORCH_INDEX_URL}"

WORKDIR /opt/ap
COPY pyproject.toml README.md ./
COPY src ./src
COPY launch_scripts ./launch_scripts
RUN pip install --no-cache-dir -e .

# Fast DDS with the project's profile: 16 MB shared memory between processes of one host
# (containers started with --ipc=host), UDPv4 to other hosts. Discovery reaches the subnet;
# override ROS_DOMAIN_ID, ROS_AUTOMATIC_DISCOVERY_RANGE and ROS_STATIC_PEERS with `-e`.
ENV RMW_IMPLEMENTATION=rmw_fastrtps_cpp \
    FASTRTPS_DEFAULT_PROFILES_FILE=/opt/ap/src/ap_msgs_py/profiles/fastdds_shm.xml \
    ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET \
    ROS_DOMAIN_ID=0

# ros:jazzy's entrypoint sources /opt/ros/jazzy/setup.bash, then runs the command.
ENTRYPOINT ["/ros_entrypoint.sh"]
CMD ["python", "-m", "launch_scripts.explore", "--help"]

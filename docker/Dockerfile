# syntax=docker/dockerfile:1
# The soft-finger stack on the official ROS 2 Jazzy image (Ubuntu 24.04, Python 3.12), built the
# way a ROS user builds a workspace: ROS dependencies from Ubuntu's and ROS's apt packages through
# rosdep (the package.xml files), Python-only ones from PyPI at the versions of constraints.txt,
# then `colcon build`. Build from the repository root:
#
#   docker build -f docker/Dockerfile -t soft-finger:jazzy .
#   docker run --rm soft-finger:jazzy ros2 run finger_bringup finger run --steps 100
#
# Layers go from the least to the most often changed: the CPU build of torch, the apt packages
# (rebuilt when a package.xml changes), the PyPI packages (when constraints.txt or
# docker/requirements.txt changes), and last the sources and `colcon build`.
FROM ros:jazzy

SHELL ["/bin/bash", "-o", "pipefail", "-c"]

# The pinned torch (= constraints.txt's torch pin; the tests check it), CPU build
ARG TORCH_VERSION=2.13.0
ARG TORCH_INDEX=https://download.pytorch.org/whl/cpu
# rosdep keys that rosdep would install with pip, unpinned: the PyPI step below pins them instead
ARG ROSDEP_SKIP_KEYS="python3-triangle-pip python3-gymnasium-pip python3-stable-baselines3-pip mcap-ros2-support python3-rosbags-pip"

ENV DEBIAN_FRONTEND=noninteractive \
    PIP_DISABLE_PIP_VERSION_CHECK=1 \
    VIRTUAL_ENV=/opt/venv \
    PATH=/opt/venv/bin:$PATH \
    FINGER_WS=/ws

# A virtual environment over the system's packages: pip installs into it, never over Ubuntu's
# packages (which it cannot uninstall), and python3 on PATH sees both. Then torch, CPU build,
# without its dependencies: the PyPI step resolves those at their pinned versions.
# DL3008 (pin apt versions) is ignored: python3-venv comes with the base image's Ubuntu release,
# and a pinned version stops building as soon as Ubuntu publishes an update.
# hadolint ignore=DL3008
RUN apt-get update \
    && apt-get install -y --no-install-recommends python3-venv \
    && rm -rf /var/lib/apt/lists/* \
    && /usr/bin/python3 -m venv --system-site-packages "${VIRTUAL_ENV}" \
    && touch "${VIRTUAL_ENV}/COLCON_IGNORE" \
    && "${VIRTUAL_ENV}/bin/python3" -m pip install --no-cache-dir --no-deps --index-url "${TORCH_INDEX}" \
        "torch==${TORCH_VERSION}"

WORKDIR /ws

# ROS dependencies (exec_depend) from apt through rosdep. Only the manifests are copied, so this
# layer is rebuilt only when one of them changes.
COPY src/finger_common/package.xml src/finger_common/
COPY src/finger_sim/package.xml src/finger_sim/
COPY src/fmc_controller/package.xml src/fmc_controller/
COPY src/lstm_controller/package.xml src/lstm_controller/
COPY src/rl_controller/package.xml src/rl_controller/
COPY src/finger_bringup/package.xml src/finger_bringup/
COPY src/trainer/package.xml src/trainer/
# (rosdep runs apt-get itself, unpinned, as on any ROS machine; without recommended packages here)
RUN printf 'APT::Install-Recommends "false";\nAPT::Install-Suggests "false";\n' > /etc/apt/apt.conf.d/90-no-recommends \
    && apt-get update \
    && rosdep update --rosdistro "${ROS_DISTRO}" \
    && rosdep install -y --from-paths src --ignore-src --rosdistro "${ROS_DISTRO}" \
        --dependency-types exec --skip-keys "${ROSDEP_SKIP_KEYS}" \
    && rm -rf /var/lib/apt/lists/*

# The Python-only dependencies from PyPI, pinned by constraints.txt less the packages that apt
# installed (numpy, scipy, matplotlib, PyYAML, pillow), which are pinned instead to the versions
# apt installed: nothing may shadow Ubuntu's numpy, which its scipy and matplotlib are built for.
COPY constraints.txt docker/requirements.txt /tmp/pip/
RUN { grep -viE '^(numpy|scipy|matplotlib|pyyaml|pillow)==' /tmp/pip/constraints.txt; \
      python3 -c 'import numpy, scipy, matplotlib, yaml, PIL; print(f"numpy=={numpy.__version__}\nscipy=={scipy.__version__}\nmatplotlib=={matplotlib.__version__}\nPyYAML=={yaml.__version__}\npillow=={PIL.__version__}")'; \
    } > /tmp/pip/constraints-image.txt \
    && python3 -m pip install --no-cache-dir -c /tmp/pip/constraints-image.txt -r /tmp/pip/requirements.txt \
    && rm -rf /tmp/pip

# The workspace: colcon with this environment's python3 (so the installed executables run in it),
# then the numba kernels compiled once into install/ (as scripts/bootstrap.sh does), so that a
# container's first step does not take a minute.
COPY src/ src/
RUN . "/opt/ros/${ROS_DISTRO}/setup.bash" \
    && python3 -m colcon build --base-paths src --event-handlers console_cohesion+ \
    && rm -rf build log \
    && . install/setup.bash \
    && python3 -c 'import finger_sim; finger_sim.FingerSim(finger_sim.linear_finger(mesh_nodes=100)).step(1.0); finger_sim.FingerSim().step(1.0)'

COPY --chmod=0755 docker/entrypoint.sh /entrypoint.sh
ENTRYPOINT ["/entrypoint.sh"]
CMD ["bash"]

#!/usr/bin/env bash
# Run a command with the real ROS 2 Jazzy CLI (ros2 run, ros2 launch, ros2 pkg) beside this checkout's
# .venv, for a manual check only: never a dependency of the project, its tests or CI.
#
#   ROS2_SOURCES=/path/to/trees scripts/real_ros2_tools.sh ros2 launch finger_bringup finger.launch.py max_steps:=20
#
# ROS2_SOURCES holds the jazzy branches of ros2/launch, ros2/launch_ros, ros2/ros2cli and
# ros2/rosidl_runtime_py as folders launch/, launch_ros/, ros2cli/, rosidl_runtime_py/. The first
# call makes a scratch venv ($ROS2_VENV, default /tmp/ros2venv) that sees .venv's packages (a .pth
# line), pip-installs their pure-Python packages there without dependencies (and argcomplete,
# importlib-metadata, psutil, catkin-pkg, osrf-pycommon, lark), and an import-only stub of
# composition_interfaces (launch_ros imports it; composable nodes are not used).
set -euo pipefail
W=$(cd "$(dirname "$0")/.." && pwd)
T=${ROS2_SOURCES:?set ROS2_SOURCES to the folder of the four jazzy source trees}
V=${ROS2_VENV:-/tmp/ros2venv}
site=lib/python3.11/site-packages
if [ ! -x "$V/bin/ros2" ]; then
  python3.11 -m venv "$V"
  echo "import site; site.addsitedir('$W/.venv/$site')" > "$V/$site/finger_venv.pth"
  pip=("$V/bin/python" -m pip -q --disable-pip-version-check install)
  "${pip[@]}" argcomplete importlib-metadata psutil catkin-pkg osrf-pycommon lark
  "${pip[@]}" --no-deps "$T/launch/launch" "$T/launch_ros/launch_ros" "$T/launch_ros/ros2launch" \
    "$T/ros2cli/ros2cli" "$T/ros2cli/ros2run" "$T/ros2cli/ros2pkg" "$T/rosidl_runtime_py"
  mkdir -p "$V/stub/composition_interfaces/srv"
  echo '"""import-only stub for launch_ros"""' > "$V/stub/composition_interfaces/__init__.py"
  printf 'class _Service:\n    class Request:\n        pass\n\n    class Response:\n        pass\n\n\n%s\n' \
    'LoadNode = UnloadNode = ListNodes = _Service' > "$V/stub/composition_interfaces/srv/__init__.py"
fi
# rclpy's libraries: what .venv's ros_wheels_bootstrapper would add for .venv's own python
libs=$(ls -d "$W/.venv/$site"/ros_*.libs 2>/dev/null | tr '\n' ':' || true)
export PYTHONPATH="$V/stub${PYTHONPATH:+:$PYTHONPATH}" PATH="$V/bin:$PATH"
export AMENT_PREFIX_PATH="${AMENT_PREFIX_PATH:-$W/.venv}" LD_LIBRARY_PATH="$W/.venv/lib:$libs${LD_LIBRARY_PATH:-}"
export ROS_AUTOMATIC_DISCOVERY_RANGE=${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}
exec "$@"

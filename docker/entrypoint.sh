#!/usr/bin/env bash
# The image's entrypoint: ROS 2 Jazzy and the workspace's install/ sourced, then the command
# (default: bash).
#
#   FINGER_NAMESPACE=/finger_1   a `ros2 run PKG EXE ...` command gets `--ros-args -r __ns:=/finger_1`
#                                appended: one image, one command, N fingers (see compose.yaml)
#
# Signals: `ros2 run` starts the node as its child and does not pass SIGTERM on to it, and a
# container's PID 1 ignores signals it has no handler for. So, unless a terminal is attached,
# the command runs in its own process group and SIGINT/SIGTERM (`docker stop`, `docker compose
# down`) go to that whole group: the node itself sees them, and the recorder closes its bag.
set -e

# shellcheck source=/dev/null
source "${ROS_SETUP:-/opt/ros/${ROS_DISTRO:-jazzy}/setup.bash}"
# shellcheck source=/dev/null
source "${FINGER_WS:-/ws}/install/setup.bash"

if [ $# -eq 0 ]; then
  set -- bash
fi
if [ -n "${FINGER_NAMESPACE:-}" ] && [ "$1" = ros2 ] && [ "${2:-}" = run ]; then
  set -- "$@" --ros-args -r "__ns:=${FINGER_NAMESPACE}"
fi

if [ -t 0 ]; then
  exec "$@"  # interactive: the terminal sends Ctrl-C to the whole foreground group itself
fi

setsid "$@" &
child=$!
relay() {
  kill -s "$1" -- "-${child}" 2>/dev/null || kill -s "$1" "${child}" 2>/dev/null || true
}
trap 'relay INT' INT
trap 'relay TERM' TERM
status=0
while :; do
  # returns early (status > 128) when a trapped signal arrives while the child runs: wait again.
  # (Waiting first, not testing the child first: a child that has already exited still has
  # its status collected, where a `kill -0` test would have skipped the wait and returned 0.)
  wait "${child}" && status=0 || status=$?
  kill -0 "${child}" 2>/dev/null || break
done
# `ros2 run` may end before its node has finished shutting down (closing a bag): wait for the
# rest of the group too, since the container's other processes are killed when PID 1 exits
while kill -0 -- "-${child}" 2>/dev/null; do
  sleep 0.1
done
exit "${status}"

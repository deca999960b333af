#!/usr/bin/env bash
# Create .venv and install the whole workspace into it: ROS 2 Jazzy wheels, pinned dependencies,
# and the project's packages (editable). Safe to run again; a second run only checks.
set -euo pipefail
cd "$(dirname "$0")/.."

python=${PYTHON:-python3}
if ! "$python" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))' 2>/dev/null; then
  echo "bootstrap: need Python 3.11 (the ROS 2 Jazzy wheels are built for it); set PYTHON=/path/to/python3.11" >&2
  exit 1
fi
[ -x .venv/bin/python ] || "$python" -m venv .venv
pip=(.venv/bin/python -m pip --disable-pip-version-check -q)
echo "bootstrap: installing pinned dependencies into .venv (the first run takes minutes: README, \"Two commands\")"
"${pip[@]}" install -c constraints.txt -r requirements.txt
packages=()
for pkg in src/*/; do
  [ -f "$pkg/setup.py" ] && packages+=(-e "$pkg")
done
# an earlier copy install leaves numba's caches (site-packages/<package>/__pycache__, which pip does not
# record): that folder would shadow the editable package as an empty namespace package
site=$(.venv/bin/python -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')
for pkg in src/*/; do
  stale="$site/$(basename "$pkg")"
  if [ -d "$stale" ] && [ ! -f "$stale/__init__.py" ]; then rm -rf "$stale"; fi
done
# Editable: the Python modules are the source tree's, so an edit is live at once. The data_files
# (lib/<package>/<executable> shims, the ament index markers, share/<package>/) are copies in .venv:
# a new console script, launch file or shipped artefact needs the bootstrap again (README "Packages").
"${pip[@]}" install -c constraints.txt --no-deps --no-build-isolation "${packages[@]}"
# `source .venv/bin/activate` then is all `ros2 run` / `ros2 launch` need to find these packages
if ! grep -q 'finger: AMENT_PREFIX_PATH' .venv/bin/activate; then
  cat >> .venv/bin/activate <<'EOF'
# finger: AMENT_PREFIX_PATH, so that ROS 2 tools (ros2 run, ros2 launch) find this environment's packages
case ":${AMENT_PREFIX_PATH:-}:" in
  *":$VIRTUAL_ENV:"*) ;;
  *) export AMENT_PREFIX_PATH="$VIRTUAL_ENV${AMENT_PREFIX_PATH:+:$AMENT_PREFIX_PATH}" ;;
esac
EOF
fi
# compile the numba kernels once now rather than in the user's first run
.venv/bin/python -c 'import finger_sim; finger_sim.FingerSim(finger_sim.linear_finger(mesh_nodes=100)).step(1.0); finger_sim.FingerSim().step(1.0)'
echo "bootstrap: ready (.venv)"

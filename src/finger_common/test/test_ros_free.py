"""The cores stay free of ROS: every module but the nodes and the shared ROS layer imports with
rclpy and the message packages unavailable (a student's numpy-only install, a training worker)."""
import subprocess
import sys
from pathlib import Path

SRC = Path(__file__).resolve().parents[2]
ROS_ROOTS = ("rclpy", "rcl_interfaces", "builtin_interfaces", "std_msgs", "sensor_msgs", "diagnostic_msgs",
             "trajectory_msgs", "rosgraph_msgs", "geometry_msgs", "visualization_msgs", "rosidl_runtime_py")
ROS_LAYER = ("finger_common.ros", "finger_common.ros_interface", "finger_common.controller_node", "trainer.topic_backend")
"""What may import ROS besides the nodes (``*_node`` and ``node`` modules): the shared ROS layer, the
controllers' one node, and the training's topic backend."""

PROBE = """
import importlib, pkgutil, sys
ROOTS, LAYER, PACKAGES = {roots!r}, {layer!r}, {packages!r}

class NoRos:
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ROOTS:
            raise ImportError("ROS is not available here: " + name)

sys.meta_path.insert(0, NoRos())
for directory, package in PACKAGES:
    for module in pkgutil.walk_packages([directory], package + "."):
        name, last = module.name, module.name.rsplit(".", 1)[-1]
        if last == "node" or last.endswith("_node") or name.startswith(LAYER):
            continue
        try:
            importlib.import_module(name)
        except ImportError as e:
            print(name, e)
"""


def test_every_core_module_imports_without_ros():
    packages = sorted((str(p.parent), p.parent.name) for p in SRC.glob("*/*/__init__.py") if p.parent.name == p.parents[1].name)
    assert len(packages) >= 6  # every package of the stack, not an empty walk
    done = subprocess.run([sys.executable, "-c", PROBE.format(roots=ROS_ROOTS, layer=ROS_LAYER, packages=packages)],
                          capture_output=True, text=True, timeout=240, cwd=SRC.parent)
    assert done.returncode == 0, done.stderr
    assert done.stdout == "", "modules that need ROS outside the nodes and finger_common.ros:\n" + done.stdout

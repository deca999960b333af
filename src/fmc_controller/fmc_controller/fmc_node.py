"""fmc_controller: a finite memory controller from a weights file, as a node."""
from __future__ import annotations

import sys
from pathlib import Path

from rcl_interfaces.msg import ParameterDescriptor

from finger_common.controller_node import run
from finger_common.paths import installed_share
from finger_common.ros.plant_check import check

from .weights import implausible, load_weights


def default_weights() -> Path:
    return installed_share("fmc_controller", "weights", "default.yaml", __file__) / "default.yaml"


def build(node):
    node.declare_parameter("weights_file", str(default_weights()), ParameterDescriptor(
        description="FMC weights file (YAML or JSON, schema fmc_weights/1)"))
    path = node.get_parameter("weights_file").value
    controller, data = load_weights(path)  # WeightsFileError is a ValueError: one line, exit 2
    check(node, path, data["dt"], controller.p_max)
    how = data["provenance"].get("algorithm", "?")
    size = (f"{len(controller.increments)} increments" if controller.activation == "argmax"
            else f"scale {controller.scale:g} Pa")
    node.get_logger().info(f"FMC from {path}: k = {controller.memory_units}, {controller.activation}, "
                           f"{size}, made by {how}")
    for warning in implausible(controller):
        node.get_logger().warning(f"{path}: {warning}")
    return controller


def main(args=None) -> int:
    return run("fmc_controller", build, args)


if __name__ == "__main__":
    sys.exit(main())

"""rl_controller: one of the paper's plain RL controllers (an rl_policy/1 folder) as a node.

Parameters: ``policy`` (the folder, or its policy.json; default the shipped DDPG baseline).
A bad folder stops the node at start-up with one line naming it (exit status 2).
"""
from __future__ import annotations

import sys
from pathlib import Path

from rcl_interfaces.msg import ParameterDescriptor

from finger_common.controller_node import run
from finger_common.paths import installed_share
from finger_common.ros.plant_check import check


def default_policy(algorithm: str = "ddpg") -> Path:
    return installed_share("rl_controller", f"policies/{algorithm}", "policy.json", __file__)


def build(node):
    node.declare_parameter("policy", str(default_policy()), ParameterDescriptor(
        description="rl_policy/1 folder (policy.json + policy.zip) or its policy.json"))
    path = node.get_parameter("policy").value
    if not isinstance(path, str) or not path.strip():
        raise ValueError(f"parameter 'policy' must be a policy folder, got {path!r}")
    import torch

    from .policy import load_policy

    torch.set_num_threads(1)
    controller = load_policy(Path(path).expanduser())  # PolicyFileError is a ValueError: one line, exit 2
    check(node, path, controller.dt, controller.p_max)
    node.get_logger().info(f"RL policy from {path}: {controller.action['kind']} action, "
                           f"made by {controller.provenance.get('algorithm', '?')}")
    return controller


def main(args=None) -> int:
    return run("rl_controller", build, args)


if __name__ == "__main__":
    sys.exit(main())

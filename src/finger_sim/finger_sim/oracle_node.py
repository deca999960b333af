"""oracle_controller: the feasibility oracle as a controller node (the floor row of every table).

It runs its own copy of the plant, read from the simulator's params file (parameter ``plant``;
'' is the default plant), and each step sends the pressure that puts that copy's next θ on the
next reference value. The copy is the simulator only if the file is the one the simulator was
started with: when the measured θ departs from the predicted one by more than 1e-6 rad, the node
says so (and its answers are no longer the floor).
"""
from __future__ import annotations

import sys

from rcl_interfaces.msg import ParameterDescriptor

from finger_common.controller_node import run

from .config import PLANTS, FingerConfig, plant_config
from .errors import FingerSimError
from .sim import FingerSim
from .oracle import Oracle

MISMATCH_WARNING = 1e-6
"""[rad] measured minus predicted θ above which the node warns that its plant is not the simulator's."""


class NodeOracle(Oracle):
    """The oracle, warning (throttled) when the finger it controls is not the one it models."""

    def __init__(self, model, logger):
        super().__init__(model)
        self.logger = logger

    def act(self, memory, theta, reference_preview):
        pressure, memory = super().act(memory, theta, reference_preview)
        if memory.saturated == "hold":
            self.logger.warning(f"reference {list(reference_preview)} is not a finite number: holding "
                                f"{pressure:g} Pa", throttle_duration_sec=5.0)
        if abs(memory.mismatch) > MISMATCH_WARNING:
            self.logger.warning(f"measured θ differs from the oracle's model by {memory.mismatch:.3g} rad: "
                                "its 'plant' is not the simulator's, so it is not the floor",
                                throttle_duration_sec=5.0)
        return pressure, memory


def build(node):
    node.declare_parameter("plant", "", ParameterDescriptor(
        description="the simulator's params file (its plant settings are the oracle's model), or a plant's name "
                    "(physical, linear); '' for the default"))
    path = node.get_parameter("plant").value
    try:
        config = (plant_config(path) if path in PLANTS else FingerConfig.from_params_file(path) if path
                  else FingerConfig())
        model = FingerSim(config).model
    except FingerSimError as exc:
        raise ValueError(f"parameter 'plant': {exc}") from None
    node.get_logger().info(f"oracle on {model.mesh.n_nodes} nodes, dt {config.solver.dt} s, "
                           f"p_max {config.limits.p_max:g} Pa (plant: {path or 'default'})")
    return NodeOracle(model, node.get_logger())


def main(args=None) -> int:
    return run("oracle_controller", build, args)


if __name__ == "__main__":
    sys.exit(main())

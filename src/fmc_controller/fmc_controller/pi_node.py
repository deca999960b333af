"""pi_controller: the incremental PI (an FMC with two taps; PID with kd > 0, three taps) as a node."""
from __future__ import annotations

import sys

from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor

from finger_common.controller_node import run
from finger_common.ros.plant_check import simulator_plant

from .fmc import pi_controller, pid_controller

GAINS = {
    "kp": (10000.0, "proportional gain [Pa/rad]", (0.0, 1e8)),
    "ki": (3.2e6, "integral gain [Pa/(rad s)]", (0.0, 1e9)),
    "kd": (0.0, "derivative gain [Pa s/rad]; 0: PI", (0.0, 1e7)),
    "dt": (0.05, "control period [s] when run alone; beside the launcher's simulator, its solver.dt", (1e-5, 1.0)),
    "p_max": (10000.0, "pressure limit [Pa] when run alone; beside the launcher's simulator, its limits.p_max", (1.0, 1e7)),
}

UNTUNED = ("; these are the node's own defaults, not the tuned gains `finger run` and the launch file pass "
           "(--ros-args --params-file <share>/finger_bringup/config/pi_controller.yaml)")


def build(node):
    for name, (default, description, (lo, hi)) in GAINS.items():
        node.declare_parameter(name, default, ParameterDescriptor(
            description=description, floating_point_range=[FloatingPointRange(from_value=lo, to_value=hi, step=0.0)]))
    v = {name: node.get_parameter(name).value for name in GAINS}
    sim_dt, sim_p_max = simulator_plant(node)  # gains are per radian and second: they follow the plant
    v["dt"], v["p_max"] = sim_dt or v["dt"], sim_p_max or v["p_max"]
    untuned = all(v[k] == GAINS[k][0] for k in ("kp", "ki", "kd"))  # started alone, without a params file
    node.get_logger().info(f"PI{'D' if v['kd'] else ''} kp={v['kp']:g} Pa/rad, ki={v['ki']:g} Pa/(rad s), "
                           f"kd={v['kd']:g} Pa s/rad, dt={v['dt']:g} s, p_max={v['p_max']:g} Pa"
                           + (UNTUNED if untuned else ""))
    if v["kd"]:
        return pid_controller(v["kp"], v["ki"], v["kd"], v["dt"], v["p_max"])
    return pi_controller(v["kp"], v["ki"], v["dt"], v["p_max"])


def main(args=None) -> int:
    return run("pi_controller", build, args)


if __name__ == "__main__":
    sys.exit(main())

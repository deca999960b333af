"""lstm_controller: the LSTM inverse-model controller as a node (finger_common.controller_node).

Parameters: ``model`` (a model folder or its model.json; default the installed default model),
``mode`` (``open_loop`` | ``closed_loop``), ``p_max`` [Pa]. Needs a reference preview of at least
one step (reference_publisher's ``preview_steps`` >= 1). A bad model file or setting stops the
node at start-up with one line naming it (exit status 2).
"""
from __future__ import annotations

import sys
from pathlib import Path

from rcl_interfaces.msg import FloatingPointRange, ParameterDescriptor

from finger_common.controller_node import run
from finger_common.paths import installed_share
from finger_common.ros.plant_check import check, simulator_plant

from .model import MODES

PACKAGE = "lstm_controller"


def default_model_path() -> Path:
    """The installed default model (share/lstm_controller/models/default), else the source tree's."""
    return installed_share(PACKAGE, "models/default", "model.json", __file__)


def build(node):
    node.declare_parameter("model", str(default_model_path()), ParameterDescriptor(
        description="model folder (model.json + model.pt) or its model.json; default: the shipped default model"))
    node.declare_parameter("mode", "closed_loop", ParameterDescriptor(
        description="open_loop: feed (theta_r(t), theta_r(t+dt)); closed_loop: feed (theta(t) measured, theta_r(t+dt))"))
    node.declare_parameter("p_max", 10000.0, ParameterDescriptor(
        description="pressure limit [Pa] the output is clipped to when run alone; beside the launcher's simulator, its limits.p_max",
        floating_point_range=[FloatingPointRange(from_value=1.0, to_value=1e7, step=0.0)]))
    path = node.get_parameter("model").value
    mode = node.get_parameter("mode").value
    p_max = float(node.get_parameter("p_max").value)
    if mode not in MODES:
        raise ValueError(f"parameter 'mode' must be 'open_loop' or 'closed_loop', got {mode!r}")
    if not isinstance(path, str) or not path.strip():
        raise ValueError(f"parameter 'model' must be a model folder or model.json path, got {path!r}")

    import torch  # after the cheap checks: importing torch takes a moment

    from .io import load_model
    from .model import LstmController

    torch.set_num_threads(1)  # one small LSTM step per control period: threads only add overhead
    model = load_model(Path(path).expanduser())  # ModelFileError is a ValueError: one line, exit 2
    check(node, model.metadata["path"], model.metadata["dt"], model.metadata["p_max"])
    p_max = simulator_plant(node)[1] or p_max
    controller = LstmController(model, mode, p_max)
    prov = model.metadata.get("provenance", {})
    node.get_logger().info(f"{controller.describe()}, model {model.metadata['path']} "
                           f"(trained {prov.get('date', '?')}, {prov.get('samples', '?')} samples, "
                           f"dt {model.metadata['dt']:g} s)")
    return controller


def main(args=None) -> int:
    return run("lstm_controller", build, args)


if __name__ == "__main__":
    sys.exit(main())

"""FEM simulation of a pneumatic soft finger, free of ROS.

    from finger_sim import FingerConfig, FingerSim
    sim = FingerSim(FingerConfig())
    result = sim.step(20e3)          # one control period at 20 kPa
    result.observation.tip_angle     # rad
    StepSensitivity(sim.model, state_before, result).jvp(d_command=1.0)   # d(next state)/dp
"""
import importlib

_HOME = {
    "config": ("FingerConfig", "LimitsConfig", "MaterialConfig", "SolverConfig", "linear_finger"),
    "errors": ("ConfigError", "ElementInversionError", "FingerSimError", "InvalidCommandError",
               "NewtonDivergenceError", "StepFailedError"),
    "geometry": ("FingerGeometry", "Mesh", "build_mesh"),
    "model": ("FingerModel", "FingerState", "Observation", "StepResult"),
    "sensitivity": ("SensitivityError", "StepSensitivity", "tracking_cost_and_gradient"),
    "sim": ("FingerSim", "make_model"),
}
_MODULE_OF = {name: module for module, names in _HOME.items() for name in names}
__all__ = sorted(_MODULE_OF)


def __getattr__(name):
    """The package's names, each imported from its module on first use (PEP 562): a node that needs
    only ``finger_sim.reference`` or ``finger_sim.config`` does not load the model, numba and scipy."""
    module = _MODULE_OF.get(name)
    if module is None:
        raise AttributeError(f"module 'finger_sim' has no attribute {name!r}")
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))

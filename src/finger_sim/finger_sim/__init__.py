"""FEM simulation of a pneumatic soft finger, free of ROS.

    from finger_sim import FingerConfig, FingerSim
    sim = FingerSim(FingerConfig())
    result = sim.step(20e3)          # one control period at 20 kPa
    result.observation.tip_angle     # rad
    StepSensitivity(sim.model, state_before, result).jvp(d_command=1.0)   # d(next state)/dp
"""
from .config import FingerConfig, LimitsConfig, MaterialConfig, SolverConfig, linear_finger
from .errors import (ConfigError, ElementInversionError, FingerSimError, InvalidCommandError,
                     NewtonDivergenceError, StepFailedError)
from .geometry import FingerGeometry, Mesh, build_mesh
from .model import FingerModel, FingerState, Observation, StepResult
from .sensitivity import SensitivityError, StepSensitivity, tracking_cost_and_gradient
from .sim import FingerSim, make_model

__all__ = [
    "ConfigError", "ElementInversionError", "FingerConfig", "FingerGeometry", "FingerModel", "FingerSim",
    "FingerSimError", "FingerState", "InvalidCommandError", "LimitsConfig", "MaterialConfig", "Mesh",
    "NewtonDivergenceError", "Observation", "SensitivityError", "SolverConfig", "StepFailedError", "StepResult",
    "StepSensitivity", "build_mesh", "make_model", "linear_finger", "tracking_cost_and_gradient",
]

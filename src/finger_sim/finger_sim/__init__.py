"""FEM simulation of a pneumatic soft finger, free of ROS.

    from finger_sim import FingerConfig, FingerSim
    sim = FingerSim(FingerConfig())
    result = sim.step(20e3)          # one control period at 20 kPa
    result.observation.tip_angle     # rad
"""
from .config import FingerConfig, LimitsConfig, MaterialConfig, SolverConfig
from .errors import (ConfigError, ElementInversionError, FingerSimError, InvalidCommandError,
                     NewtonDivergenceError, StepFailedError)
from .geometry import FingerGeometry, Mesh, build_mesh
from .model import FingerModel, FingerSim, FingerState, Observation, StepResult

__all__ = [
    "ConfigError", "ElementInversionError", "FingerConfig", "FingerGeometry", "FingerModel", "FingerSim",
    "FingerSimError", "FingerState", "InvalidCommandError", "LimitsConfig", "MaterialConfig", "Mesh",
    "NewtonDivergenceError", "Observation", "SolverConfig", "StepFailedError", "StepResult", "build_mesh",
]

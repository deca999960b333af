"""Finite memory controllers (the paper's FMC) and the PI as their two-tap special case. No ROS."""
from .fmc import ACTIVATIONS, DiscreteFiniteMemoryController, FiniteMemoryController, FmcState, pi_controller, pid_controller
from .weights import WeightsFileError, load_weights, save_weights

__all__ = ["ACTIVATIONS", "DiscreteFiniteMemoryController", "FiniteMemoryController", "FmcState", "WeightsFileError", "load_weights", "pi_controller",
           "pid_controller", "save_weights"]

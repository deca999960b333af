"""Finite memory controllers (the paper's FMC) and the PI as their two-tap special case. No ROS."""
from .fmc import ACTIVATIONS, FiniteMemoryController, FmcState, pi_controller

__all__ = ["ACTIVATIONS", "FiniteMemoryController", "FmcState", "pi_controller"]

"""LSTM inverse-model controllers for the soft finger (the paper's section 3).

    from lstm_controller import load_controller
    c = load_controller("src/lstm_controller/models/default", mode="closed_loop")
    state = c.initial_state()
    pressure, state = c.act(state, theta_measured, [theta_r_now, theta_r_next])
"""
from .io import ModelFileError, load_controller, load_model, save_model
from .model import MODES, InverseModel, LstmController, LstmState

__all__ = ["MODES", "InverseModel", "LstmController", "LstmState", "ModelFileError", "load_controller",
           "load_model", "save_model"]

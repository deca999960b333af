"""The model a configuration asks for (the factory above the full and the reduced model), and
the object a node or an environment holds: a model and its current state."""
from __future__ import annotations

from pathlib import Path

from .config import FingerConfig
from .model import FingerModel, FingerState, Observation, StepResult
from .rom import ReducedFinger, load_rom, shipped_rom


def reduced_or_full(full: FingerModel) -> FingerModel | ReducedFinger:
    """The model ``full.config.rom_file`` asks for: the reduced model in that file, the shipped
    reduced model of this full model for 'auto' (the full model itself when none fits), or the
    full model for ''."""
    rom_file = full.config.rom_file
    if not rom_file:
        return full
    path = shipped_rom(full) if rom_file == "auto" else rom_file
    return load_rom(path, full) if path else full


def make_model(config: FingerConfig | None = None) -> FingerModel | ReducedFinger:
    """The model of a configuration (default: the default plant, its shipped reduced model)."""
    return reduced_or_full(FingerModel(config))


class FingerSim:
    """A model and its current state: the object a node or an environment holds."""

    def __init__(self, config: FingerConfig | None = None, model: FingerModel | None = None):
        if model is None:
            model = make_model(config)
        self.model = model
        self.state = self.model.initial_state()
        self.last: StepResult | None = None

    def reset(self) -> Observation:
        self.state = self.model.initial_state()
        self.last = None
        return self.observe()

    def observe(self) -> Observation:
        return self.model.observe(self.state)

    def step(self, command: float) -> StepResult:
        result = self.model.step(self.state, command)
        self.state = result.state
        self.last = result
        return result

    def save(self, path) -> None:
        self.state.save(path)

    def restore(self, path_or_state) -> None:
        state = path_or_state if isinstance(path_or_state, FingerState) else FingerState.load(Path(path_or_state))
        self.model.check_state(state)
        self.state = state.copy()

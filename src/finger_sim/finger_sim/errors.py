"""Exceptions of the simulator. Each failure of a step carries the state before that step."""
from __future__ import annotations


class FingerSimError(Exception):
    """Base of every error the simulator raises on purpose."""


class ConfigError(FingerSimError, ValueError):
    """A setting is unknown, of the wrong type or out of its range; the message names it."""


class InvalidCommandError(FingerSimError, ValueError):
    """A pressure command that cannot be applied (NaN, infinite, not a number). The state is untouched."""


class StepFailedError(FingerSimError):
    """A step could not be completed. ``state`` is the (unchanged) state before the failing step."""

    def __init__(self, message: str, state, pressure: float, detail: dict | None = None):
        super().__init__(message)
        self.state = state
        self.pressure = pressure
        self.detail = detail or {}


class ElementInversionError(StepFailedError):
    """An element turned inside out (J <= 0): the mesh or the material law is past its validity."""


class NewtonDivergenceError(StepFailedError):
    """Newton did not reach its tolerance within the iteration limit, or produced non-finite values."""

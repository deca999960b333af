"""The controller contract: what a controller core offers the node that serves it (no ROS)."""
from __future__ import annotations

from typing import Any, Protocol, Sequence, runtime_checkable


@runtime_checkable
class Controller(Protocol):
    """A controller core: its memory (errors, integrator, hidden state, a model's state) is a value.

    ``act`` gets the measured tip angle [rad] and the reference preview (point 0 at the state's
    stamp, then one point per control period) and returns the pressure command [Pa] with the next
    memory; it must not change the memory it was given, so an answer can be repeated.
    """

    def initial_state(self) -> Any:
        """The memory of a controller that has seen nothing (what ``~/reset`` restores)."""

    def act(self, state: Any, measurement: float, reference_preview: Sequence[float]) -> tuple[float, Any]:
        """(pressure [Pa], next memory) for one sample."""

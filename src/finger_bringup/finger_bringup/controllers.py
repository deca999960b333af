"""The controller registry: every controller `finger run --controller` and the launch file offer.

An entry names the node that serves a controller, its params file in ``config/`` and which
parameter ``--controller-file`` sets. The built-in entries are below; another package adds one
without editing this project by declaring an entry point in the group ``finger.controllers``
whose object is a :class:`ControllerEntry` (the recipe is in docs/controllers.md).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from importlib.metadata import entry_points
from typing import Mapping

ENTRY_POINT_GROUP = "finger.controllers"


class RegistryError(ValueError):
    """A controller entry that cannot be used; the message names it."""


@dataclass(frozen=True)
class ControllerEntry:
    """One controller choice: ``name`` is what ``--controller`` takes."""

    name: str
    package: str
    executable: str
    node: str
    params: str | None = None
    """params file in finger_bringup's config/ (None: the node's own defaults)."""
    inline: Mapping[str, object] = field(default_factory=dict)
    """parameters set on top of the file (e.g. the LSTM's mode)."""
    file_parameter: str | None = None
    """the parameter ``--controller-file`` sets; None: the file is a params YAML added to the node's."""
    file_kind: str = "a params YAML"
    summary: str = ""


BUILT_IN = (
    ControllerEntry("pi", "fmc_controller", "pi_controller", "pi_controller", "pi_controller.yaml",
                    file_kind="a params YAML (kp, ki)", summary="the tuned incremental PI"),
    ControllerEntry("fmc", "fmc_controller", "fmc_controller", "fmc_controller", "fmc_controller.yaml",
                    file_parameter="weights_file", file_kind="FMC weights (fmc_weights/1 YAML)",
                    summary="a finite memory controller (default: the FMC-DDPG)"),
    ControllerEntry("lstm_open", "lstm_controller", "lstm_controller", "lstm_controller", "lstm_controller.yaml",
                    {"mode": "open_loop"}, "model", "LSTM model folder (lstm_inverse_model/1)",
                    "the LSTM inverse model fed the reference"),
    ControllerEntry("lstm_closed", "lstm_controller", "lstm_controller", "lstm_controller", "lstm_controller.yaml",
                    {"mode": "closed_loop"}, "model", "LSTM model folder (lstm_inverse_model/1)",
                    "the LSTM inverse model fed the measured angle"),
    ControllerEntry("rl", "rl_controller", "rl_controller", "rl_controller", "rl_controller.yaml",
                    file_parameter="policy", file_kind="RL policy folder (rl_policy/1)",
                    summary="a plain RL policy (default: DDPG)"),
    ControllerEntry("oracle", "finger_sim", "oracle_controller", "oracle_controller", "oracle_controller.yaml",
                    file_parameter="plant", file_kind="the simulator's params YAML",
                    summary="the feasibility oracle (the floor)"),
)


def registry() -> dict[str, ControllerEntry]:
    """The built-in entries, then those installed packages declare (a name taken twice is an error)."""
    entries = {e.name: e for e in BUILT_IN}
    for point in entry_points(group=ENTRY_POINT_GROUP):
        try:
            entry = point.load()
        except Exception as exc:  # a broken plug-in must not take `finger run` down with a traceback
            raise RegistryError(f"controller entry point {point.name!r} ({point.value}) cannot be loaded: "
                                f"{type(exc).__name__}: {exc}") from None
        if not isinstance(entry, ControllerEntry):
            raise RegistryError(f"controller entry point {point.name!r} ({point.value}) is a "
                                f"{type(entry).__name__}, not a finger_bringup.controllers.ControllerEntry")
        if entry.name in entries and entries[entry.name] != entry:
            raise RegistryError(f"controller {entry.name!r} of entry point {point.value} is already registered "
                                f"(package {entries[entry.name].package})")
        entries[entry.name] = entry
    return entries


def lookup(name: str, entries: Mapping[str, ControllerEntry] | None = None) -> ControllerEntry:
    entries = registry() if entries is None else entries
    if name not in entries:
        raise RegistryError(f"unknown controller {name!r}; choose one of {', '.join(sorted(entries))}")
    return entries[name]


def markdown_table(entries: Mapping[str, ControllerEntry] | None = None) -> str:
    """The table docs/controllers.md shows (a test keeps the two equal)."""
    entries = registry() if entries is None else entries
    rows = ["| `--controller` | node (package/executable) | `--controller-file` | what it is |",
            "|---|---|---|---|"]
    for e in entries.values():
        rows.append(f"| `{e.name}` | `{e.package}/{e.executable}` | {e.file_kind} | {e.summary} |")
    return "\n".join(rows)


if __name__ == "__main__":
    print(markdown_table())

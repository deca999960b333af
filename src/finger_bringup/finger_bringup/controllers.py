"""The controller registry: every controller `finger run --controller` and the launch file offer.

An entry names the node that serves a controller, its params file in ``config/`` and which
parameter ``--controller-file`` sets. The built-in entries are below; another package adds one
without editing this project by declaring an entry point in the group ``finger.controllers``
whose object is a `finger_common.registry.ControllerEntry` (the recipe is in docs/controllers.md).
"""
from __future__ import annotations

from typing import Mapping

# the contract lives in the ground package (a plug-in imports it from there); kept here for old imports
from finger_common.registry import ENTRY_POINT_GROUP, ControllerEntry, RegistryError, with_installed

__all__ = ["BUILT_IN", "ENTRY_POINT_GROUP", "ControllerEntry", "RegistryError", "registry", "lookup", "markdown_table"]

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
    return with_installed(BUILT_IN)


def lookup(name: str, entries: Mapping[str, ControllerEntry] | None = None) -> ControllerEntry:
    entries = registry() if entries is None else entries
    if name not in entries:
        raise RegistryError(f"unknown controller {name!r}; choose one of {', '.join(sorted(entries))}")
    return entries[name]


def markdown_table(entries: Mapping[str, ControllerEntry] | None = None) -> str:
    """The table docs/controllers.md shows: the shipped entries unless told others (a test keeps the two equal)."""
    entries = {e.name: e for e in BUILT_IN} if entries is None else entries
    rows = ["| `--controller` | node (package/executable) | `--controller-file` | what it is |",
            "|---|---|---|---|"]
    for e in entries.values():
        rows.append(f"| `{e.name}` | `{e.package}/{e.executable}` | {e.file_kind} | {e.summary} |")
    return "\n".join(rows)


if __name__ == "__main__":
    print(markdown_table())

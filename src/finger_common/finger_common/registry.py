"""The controller registry's contract: what a package declares to offer `finger run --controller NAME`.

A package adds a controller by an entry point in the group ``finger.controllers`` whose object is a
`ControllerEntry` (docs/controllers.md). It lives in the ground package so that a plug-in imports
only finger_common, never the top (finger_bringup holds the shipped entries and the table).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from importlib.metadata import entry_points
from typing import Iterable, Mapping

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


def with_installed(shipped: Iterable[ControllerEntry]) -> dict[str, ControllerEntry]:
    """``shipped``, then the entries installed packages declare (a name taken twice is an error)."""
    entries = {e.name: e for e in shipped}
    for point in entry_points(group=ENTRY_POINT_GROUP):
        try:
            entry = point.load()
        except Exception as exc:  # a broken plug-in must not take `finger run` down with a traceback
            raise RegistryError(f"controller entry point {point.name!r} ({point.value}) cannot be loaded: "
                                f"{type(exc).__name__}: {exc}") from None
        if not isinstance(entry, ControllerEntry):
            raise RegistryError(f"controller entry point {point.name!r} ({point.value}) is a "
                                f"{type(entry).__name__}, not a finger_common.registry.ControllerEntry")
        if entry.name in entries and entries[entry.name] != entry:
            raise RegistryError(f"controller {entry.name!r} of entry point {point.value} is already registered "
                                f"(package {entries[entry.name].package})")
        entries[entry.name] = entry
    return entries

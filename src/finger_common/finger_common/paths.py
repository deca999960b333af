"""Where the installed configs are, and the environment the processes we start need."""
from __future__ import annotations

import os
import sys
from pathlib import Path


def installed_share(package: str, relative: str, marker: str, module_file: str, source: Path | None = None) -> Path:
    """share/<package>/<relative> holding ``marker``, from the install that runs: the prefix the
    calling module (``module_file``, its ``__file__``) is installed in, then each AMENT_PREFIX_PATH
    prefix whose ament index has ``package`` (a colcon workspace, /opt/ros: in their order, as
    ``ros2 launch`` finds it), then this interpreter's prefix; else ``source`` (default: the source
    tree's, beside the module's package). The venv is last so a sourced workspace reads its own files."""
    here = Path(module_file).resolve()
    prefixes = []
    if len(here.parents) > 4 and here.parents[2].name == "site-packages":  # <prefix>/lib/pythonX.Y/site-packages
        prefixes.append(here.parents[4])
    prefixes += [Path(p) for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep)
                 if p and (Path(p) / "share" / "ament_index" / "resource_index" / "packages" / package).is_file()]
    prefixes.append(Path(sys.prefix))
    for prefix in dict.fromkeys(prefixes):
        candidate = prefix / "share" / package / relative
        if (candidate / marker).is_file():
            return candidate
    return source if source is not None else here.parents[1] / relative


def config_dir() -> Path:
    """The installed share/finger_bringup/config, or the source tree's when run from it."""
    return installed_share("finger_bringup", "config", "run_pi.yaml", __file__,
                           Path(__file__).resolve().parents[2] / "finger_bringup" / "config")


def child_env() -> dict[str, str]:
    """Children find this interpreter's environment first (the lib/ shims start with `env python3`)."""
    bin_dir = str(Path(sys.executable).parent)
    return {"PATH": bin_dir + os.pathsep + os.environ.get("PATH", ""),
            "AMENT_PREFIX_PATH": os.pathsep.join(p for p in [sys.prefix, os.environ.get("AMENT_PREFIX_PATH")] if p)}

"""Where the installed configs are, and the environment the processes we start need."""
from __future__ import annotations

import os
import sys
from pathlib import Path


def config_dir() -> Path:
    """The installed share/finger_bringup/config, or the source tree's when run from it."""
    for base in [Path(sys.prefix) / "share" / "finger_bringup"] + [
            Path(p) / "share" / "finger_bringup" for p in os.environ.get("AMENT_PREFIX_PATH", "").split(":") if p]:
        if (base / "config" / "run_pi.yaml").is_file():
            return base / "config"
    return Path(__file__).resolve().parents[2] / "finger_bringup" / "config"


def child_env() -> dict[str, str]:
    """Children find this interpreter's environment first (the lib/ shims start with `env python3`)."""
    bin_dir = str(Path(sys.executable).parent)
    return {"PATH": bin_dir + os.pathsep + os.environ.get("PATH", ""),
            "AMENT_PREFIX_PATH": os.pathsep.join(p for p in [sys.prefix, os.environ.get("AMENT_PREFIX_PATH")] if p)}

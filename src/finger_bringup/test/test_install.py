"""The installation: `ros2 run` finds every executable, and the launch file names real configs."""
import ast
import os
import sys
from pathlib import Path

import pytest

from finger_bringup.cli import config_dir
from finger_common.launcher import find_executable

EXECUTABLES = [("finger_sim", "finger_sim"), ("finger_sim", "reference_publisher"), ("finger_sim", "oracle_controller"),
               ("fmc_controller", "pi_controller"), ("finger_bringup", "finger")]
LAUNCH = Path(__file__).resolve().parents[1] / "launch" / "finger.launch.py"


@pytest.mark.parametrize("package, executable", EXECUTABLES)
def test_ros2_run_finds_the_executable_in_lib(package, executable):
    """`ros2 run PKG EXE` looks in <prefix>/lib/PKG/EXE; pip ignores setup.cfg, the shims provide it."""
    shim = Path(sys.prefix) / "lib" / package / executable
    assert shim.is_file() and os.access(shim, os.X_OK), f"{shim} missing: run scripts/bootstrap.sh"
    assert find_executable(package, executable) == shim
    assert (Path(sys.prefix) / "share" / "ament_index" / "resource_index" / "packages" / package).is_file()


def test_launch_file_is_valid_python_naming_installed_configs():
    tree = ast.parse(LAUNCH.read_text())
    names = {n.value for n in ast.walk(tree) if isinstance(n, ast.Constant) and isinstance(n.value, str)}
    for config in ("finger_sim.yaml", "reference_publisher.yaml", "pi_controller.yaml"):
        assert config in names and (config_dir() / config).is_file()
    assert any(isinstance(n, ast.FunctionDef) and n.name == "generate_launch_description" for n in tree.body)

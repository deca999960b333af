"""Share files come from the install that runs: a sourced colcon workspace reads its own config."""
import os
import shutil
import subprocess
import sys
from pathlib import Path

import finger_common

ROOT = Path(__file__).resolve().parents[3]
PRINT_CONFIG = "from finger_common.paths import config_dir; print(config_dir())"


def colcon_prefix(install: Path, package: str) -> Path:
    """``install/<package>``, as `colcon build` lays it out: the ament index marker and share/<package>."""
    prefix = install / package
    marker = prefix / "share" / "ament_index" / "resource_index" / "packages" / package
    marker.parent.mkdir(parents=True)
    marker.write_text("")
    return prefix


def test_a_colcon_workspace_reads_its_own_config_not_the_venvs(tmp_path):
    bringup = colcon_prefix(tmp_path / "install", "finger_bringup")
    config = bringup / "share" / "finger_bringup" / "config"
    shutil.copytree(ROOT / "src" / "finger_bringup" / "config", config)
    common = colcon_prefix(tmp_path / "install", "finger_common")
    site = common / "lib" / f"python{sys.version_info.major}.{sys.version_info.minor}" / "site-packages"
    shutil.copytree(Path(finger_common.__file__).parent, site / "finger_common")
    ament = os.pathsep.join([str(bringup), str(common), sys.prefix])
    for pythonpath in (str(site), ""):  # finger_common from the workspace, or from the venv with the workspace sourced
        env = dict(os.environ, AMENT_PREFIX_PATH=ament, PYTHONPATH=pythonpath)
        done = subprocess.run([sys.executable, "-c", PRINT_CONFIG], capture_output=True, text=True, timeout=60, env=env)
        assert done.stdout.strip() == str(config), (pythonpath, done.stdout, done.stderr[-2000:])


def test_a_prefix_whose_index_lacks_the_package_is_passed_over(tmp_path):
    """A prefix with a stray share/finger_bringup but no ament index entry is no install of it."""
    stray = tmp_path / "stray" / "share" / "finger_bringup" / "config"
    shutil.copytree(ROOT / "src" / "finger_bringup" / "config", stray)
    env = dict(os.environ, AMENT_PREFIX_PATH=str(tmp_path / "stray"))
    done = subprocess.run([sys.executable, "-c", PRINT_CONFIG], capture_output=True, text=True, timeout=60, env=env)
    assert done.returncode == 0 and Path(done.stdout.strip()) != stray, done.stderr[-2000:]

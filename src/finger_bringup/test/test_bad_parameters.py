"""A bad parameter on any node is one line and exit code 2, never a traceback (rclpy's refusals too)."""
import os
import subprocess

import pytest

from finger_common.launcher import find_executable
from finger_common.paths import child_env

CASES = [
    ("fmc_controller", "pi_controller", "kp:=-1.0", "pi_controller: bad parameter: Invalid parameter value (-1.0)"),
    ("fmc_controller", "pi_controller", "kp:=5", "(write it with a decimal point, e.g. 5.0)"),
    ("fmc_controller", "pi_controller", "kp:=high", "to 'high' of type 'STRING', expecting type 'DOUBLE': kp"),
    ("finger_sim", "reference_publisher", "preview_steps:=0", "Parameter preview_steps out of range. Min: 1"),
    ("finger_sim", "finger_sim", "use_sim_time:=maybe", "finger_sim: bad parameter: Trying to set parameter 'use_sim_time'"),
    ("finger_bringup", "recorder", "match_timeout:=soon", "recorder: bad parameter: Trying to set parameter 'match_timeout'"),
    ("fmc_controller", "pi_controller", "simulator_dt:=-1.0", "parameter 'simulator_dt' must be a finite number >= 0"),
]


@pytest.mark.parametrize("package, executable, parameter, message", CASES, ids=[c[2] for c in CASES])
def test_a_bad_parameter_is_one_line_and_exit_2(tmp_path, package, executable, parameter, message):
    cmd = [str(find_executable(package, executable)), "--ros-args", "-p", parameter, "-p", f"bag:={tmp_path / 'b'}"]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=120, env={**os.environ, **child_env()},
                          stdin=subprocess.DEVNULL)
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    assert done.returncode == 2 and len(lines) == 1 and message in lines[0], done.stderr[-2000:]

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
    ("finger_sim", "reference_publisher", "trajectory:={kind: sine, amplitude: 9.0}",
     "reference_publisher: bad --ros-args: Couldn't parse parameter override rule"),
    ("finger_sim", "reference_publisher", 'trajectory:="{kind: sine, amplitude: 9.0}"',
     "parameter 'trajectory': theta_r(0.55 s) = 6.436815907738208 rad is beyond a finger's angles"),
]


@pytest.mark.parametrize("package, executable, parameter, message", CASES, ids=[c[2] for c in CASES])
def test_a_bad_parameter_is_one_line_and_exit_2(tmp_path, package, executable, parameter, message):
    cmd = [str(find_executable(package, executable)), "--ros-args", "-p", parameter, "-p", f"bag:={tmp_path / 'b'}"]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=120, env={**os.environ, **child_env()},
                          stdin=subprocess.DEVNULL)
    lines = [line for line in done.stderr.splitlines() if line.strip() and "[rcl]: Failed to parse global" not in line]
    assert done.returncode == 2 and len(lines) == 1 and message in lines[0], done.stderr[-2000:]


# Fast DDS applies a data_writer profile named "service" to every service's response writer
# (rmw_fastrtps_cpp's rmw_service.cpp), and rmw_fastrtps waits that writer's max_blocking_time for
# the client's response reader to match before it answers (ros2/rmw_fastrtps#390, #704). The
# default, 100 ms, is shorter than DDS's late matching here (up to about 3 s:
# benchmarks/bench_discovery.py), so a client that asks at once may never hear the answer. The
# node under test waits for it instead, so one request gets one answer: no resend.
SERVICE_WAITS_FOR_ITS_CLIENT = """<?xml version="1.0" encoding="UTF-8" ?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <data_writer profile_name="service">
    <qos><reliability><max_blocking_time><sec>20</sec></max_blocking_time></reliability></qos>
  </data_writer>
</profiles>
"""


@pytest.mark.parametrize("package, executable, name, value", [
    ("fmc_controller", "pi_controller", "kp", 123.0), ("finger_sim", "reference_publisher", "trajectory", "stress")])
def test_a_parameter_set_at_run_time_is_refused_with_the_reason_not_ignored(tmp_path, package, executable, name,
                                                                            value):
    import time

    import rclpy
    from rclpy.parameter import Parameter
    from rclpy.parameter_client import AsyncParameterClient

    profiles = tmp_path / "service_waits.xml"
    profiles.write_text(SERVICE_WAITS_FOR_ITS_CLIENT)
    ns = f"/runtime_{executable}"
    proc = subprocess.Popen([str(find_executable(package, executable)), "--ros-args", "-r", f"__ns:={ns}"],
                            env={**os.environ, **child_env(), "FASTRTPS_DEFAULT_PROFILES_FILE": str(profiles)},
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, text=True)
    rclpy.init()
    node = rclpy.create_node("setter")
    try:
        client = AsyncParameterClient(node, f"{ns}/{executable}")
        assert client.wait_for_services(timeout_sec=30.0), "the node's parameter services never came up"
        future = client.set_parameters([Parameter(name, value=value)])
        end = time.monotonic() + 30
        while not future.done() and time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.1)
        assert future.done(), f"{executable} never answered set_parameters (one request, 30 s)"
        [result] = future.result().results
        assert not result.successful and f"{name}: read at start-up; restart {executable} to change it" in result.reason
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        proc.terminate()
        proc.communicate(timeout=20)

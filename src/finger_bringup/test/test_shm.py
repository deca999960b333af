"""Fast DDS's shared memory: a SIGKILLed node's segment is removed when its run stops."""
import fcntl
import os
import time

import pytest

from finger_common import shm


def test_a_segment_whose_lock_nobody_holds_is_a_zombie(tmp_path):
    live, dead = "fastrtps_00000000000000a1", "fastrtps_00000000000000b2"
    for name in (live, dead):
        (tmp_path / name).write_bytes(b"\0" * 64)
        (tmp_path / f"{name}_el").write_bytes(b"")
    (tmp_path / "fastrtps_port7411").write_bytes(b"")  # a port, not a segment
    held = os.open(tmp_path / f"{live}_el", os.O_RDONLY)
    fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)  # as its live owner does
    try:
        assert shm.zombie_segments(tmp_path) == [tmp_path / dead]
    finally:
        os.close(held)
    assert shm.zombie_segments(tmp_path) == [tmp_path / live, tmp_path / dead]
    assert shm.usage(tmp_path)[0] == 5
    assert shm.zombie_segments(tmp_path / "absent") == [] and shm.usage(tmp_path / "absent") == (0, 0)


def segments_of(pid) -> list[str]:
    """The Fast DDS segments that process `pid` holds: those whose ``_el`` lock file it has open. (A
    segment new since the test began may be another test's, run beside this one by pytest-xdist.)"""
    names = []
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            target = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        name = os.path.basename(target)
        if os.path.dirname(target) == str(shm.SHM_DIR) and name.endswith("_el") and "port" not in name:
            names.append(name[:-3])
    return sorted(set(names))


@pytest.mark.skipif(not shm.SHM_DIR.is_dir() or shm.fastdds_tool() is None, reason="no /dev/shm or fastdds tool")
def test_the_segment_of_a_sigkilled_node_is_gone_when_its_run_stops():
    pytest.importorskip("rclpy")
    from finger_common.launcher import Launcher
    from finger_common.paths import child_env, config_dir
    from finger_common.run_spec import parse_run_spec

    spec = parse_run_spec(dict(run=dict(name="shm", namespace="/shm"), nodes=[dict(
        name="reference_publisher", package="finger_sim", executable="reference_publisher",
        parameters=["reference_publisher.yaml"])]), config_dir())
    with Launcher(spec, env=child_env()).start() as launcher:
        pid = launcher.processes["reference_publisher"].pid
        end = time.monotonic() + 60
        while time.monotonic() < end and not segments_of(pid):
            time.sleep(0.1)
        mine = segments_of(pid)
        assert mine, "the node mapped no segment"
        os.killpg(launcher.processes["reference_publisher"].pid, 9)
        launcher.processes["reference_publisher"].wait(timeout=10)
    assert "zombie segments cleaned" in launcher.shm_cleaned, launcher.shm_cleaned
    left = set(os.listdir(shm.SHM_DIR))
    assert not [n for n in mine if n in left or f"{n}_el" in left]

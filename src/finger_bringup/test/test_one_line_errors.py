"""What once was a traceback or a silent success is one clear line: a bag of a custom message type
replayed, a recorder pattern that is no regex, a run description naming `ls`, bag metadata of
another storage or span, the repair command named as the user types it, `--namespace finger`."""
import errno
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from finger_common import bag
from finger_common.bag import BagError, BagWriter
from finger_common.launcher import LaunchError, find_executable
from finger_common.paths import child_env

REFERENCE_BAG = Path(__file__).resolve().parents[3] / "bags" / "pi_reference"


def finger(*args, timeout=120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "finger_bringup.cli", *map(str, args)], capture_output=True,
                          text=True, timeout=timeout, env={**os.environ, **child_env()}, stdin=subprocess.DEVNULL)


def error_lines(done) -> list[str]:
    return [line for line in done.stderr.splitlines() if line.strip() and "[rcl]: Failed to parse global" not in line]


def test_playing_a_bag_of_a_custom_message_type_is_one_line(tmp_path):
    with BagWriter(tmp_path / "custom") as writer:
        writer.add_topic("/lab/gripper", "lab_msgs/msg/Gripper", definition="float64 opening\n", type_hash="")
        writer.write("/lab/gripper", b"\x00\x01\x00\x00" + bytes(8), 1_000)
    done = finger("play", tmp_path / "custom")
    assert done.returncode == 2 and error_lines(done) == [
        f"finger play: {tmp_path / 'custom'}: cannot replay /lab/gripper: message type lab_msgs/msg/Gripper is not "
        "installed here (no Python module lab_msgs.msg with Gripper; custom message packages are not built in the "
        "pip installation); choose the others with --topics"], done.stderr


def test_a_recorder_pattern_that_is_no_regular_expression_is_one_line_and_leaves_no_bag(tmp_path):
    cmd = [str(find_executable("finger_bringup", "recorder")), "--ros-args", "-p", "patterns:=['(']",
           "-p", f"bag:={tmp_path / 'b'}"]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=120, env={**os.environ, **child_env()},
                          stdin=subprocess.DEVNULL)
    assert done.returncode == 2 and error_lines(done) == [
        "recorder: parameter 'patterns': '(' is not a regular expression (missing ), unterminated subpattern at "
        "position 0)"], done.stderr
    assert not (tmp_path / "b").exists()


def test_a_run_description_naming_ls_is_refused_before_anything_starts(tmp_path):
    with pytest.raises(LaunchError) as err:
        find_executable("fmc_controller", "ls")
    assert "\n" not in str(err.value) and str(err.value).endswith(
        f"and {shutil.which('ls')} on PATH is no node of fmc_controller (neither in a prefix's bin folder nor a "
        "Python program)")
    spec = tmp_path / "run.yaml"
    spec.write_text(yaml.safe_dump({"run": {"name": "ls_run", "ends_with": "lister"},
                                    "nodes": [{"name": "lister", "package": "fmc_controller", "executable": "ls"}]}))
    done = finger("run", "--spec", spec, "--no-record", "--timeout", "30")
    lines = error_lines(done)
    assert done.returncode == 1 and len(lines) == 1 and "Traceback" not in done.stderr, done.stderr
    assert lines[0].startswith("finger run: executable 'ls' of package 'fmc_controller' not found")


@pytest.mark.parametrize("edit, says", [
    (lambda info: info.update(storage_identifier="sqlite3"), "metadata.yaml says storage_identifier 'sqlite3'"),
    (lambda info: info.update(duration={"nanoseconds": 0}), "metadata.yaml says duration 0 ns, but the files' "
                                                             "messages span 2134315183 ns"),
])
def test_bag_info_flags_metadata_that_cannot_describe_the_files(tmp_path, edit, says):
    copy = tmp_path / "b"
    shutil.copytree(REFERENCE_BAG, copy)
    meta = yaml.safe_load((copy / "metadata.yaml").read_text())
    edit(meta["rosbag2_bagfile_information"])
    (copy / "metadata.yaml").write_text(yaml.safe_dump(meta))
    done = finger("bag", "info", copy)
    assert done.returncode == 1 and says in done.stdout and "finger bag repair" in done.stdout, done.stdout
    assert finger("bag", "info", REFERENCE_BAG).returncode == 0


def _recording(path: Path) -> BagWriter:
    writer = BagWriter(path, chunk_size=256)
    writer.add_topic("/x", "std_msgs/msg/String")
    writer.write("/x", b"\x00\x01\x00\x00\x03\x00\x00\x00hi\x00\x00", 1)
    return writer


def test_a_full_disk_tells_the_user_the_repair_command(tmp_path, monkeypatch):
    writer = _recording(tmp_path / "full")

    def full(fd, data):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    monkeypatch.setattr(bag, "_os_write", full)
    with pytest.raises(BagError) as err:
        for i in range(100):
            writer.write("/x", b"\x00\x01\x00\x00\x03\x00\x00\x00hi\x00\x00" * 40, 2 + i)
        writer.flush()
    assert str(err.value).endswith(f"run `finger bag repair {tmp_path / 'full'}`")
    assert "finger_common" not in str(err.value)


def test_a_bag_file_replaced_under_the_recorder_tells_the_user_the_repair_command(tmp_path):
    writer = _recording(tmp_path / "replaced")
    shutil.rmtree(tmp_path / "replaced")
    (tmp_path / "replaced").mkdir()
    (tmp_path / "replaced" / "replaced_0.mcap").write_text("someone else's file")
    with pytest.raises(BagError) as err:
        writer.flush()
    assert "\n" not in str(err.value) and str(err.value).endswith(f"run `finger bag repair {tmp_path / 'replaced'}`")
    assert (tmp_path / "replaced" / "replaced_0.mcap").read_text() == "someone else's file"  # not overwritten


def test_namespace_finger_is_read_as_slash_finger():
    done = finger("evaluate", REFERENCE_BAG, "--namespace", "finger")
    assert done.returncode == 0 and "| pi_reference |" in done.stdout, done.stderr
    from finger_bringup.runs import describe_run
    from finger_common.run_spec import absolute_namespace

    assert describe_run(namespace=absolute_namespace("finger")).namespace == "/finger"


class _NanCore:
    """A controller core whose answer is no pressure (as weights that overflow once gave)."""

    def initial_state(self, pressure: float = 0.0):
        return pressure

    def act(self, state, measurement, reference_preview):
        return float("nan"), state


def test_a_controller_answering_no_pressure_stops_its_node_at_the_first_answer():
    """It once refused its own NaN at every step, and the run crawled at 1 step/s to its timeout."""
    import rclpy
    from rclpy.serialization import serialize_message

    from finger_common import ros_interface as ri
    from finger_common.controller_node import ControllerNode, NonFiniteAnswer

    rclpy.init()
    try:
        node = ControllerNode("nan_controller", lambda _node: _NanCore())
        try:
            node._take("reference", serialize_message(ri.reference_msg(0, 0.05, [0.1, 0.1])))
            with pytest.raises(NonFiniteAnswer) as err:  # out of the callback: run_node exits 2 with this line
                node._take("state", serialize_message(ri.state_msg(0, 0.0, 0.0, 0.0)))
            assert isinstance(err.value, ValueError) and "\n" not in str(err.value)
            assert str(err.value).startswith("the controller answered nan Pa for theta 0 rad, reference 0.1 rad")
        finally:
            node.destroy_node()
    finally:
        rclpy.try_shutdown()

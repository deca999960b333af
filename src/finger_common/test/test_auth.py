"""The run key: files of mode 600 only, tags that survive the wire's padding, and every other
message (none, cut, forged, another topic's) told apart in one verdict, never an exception."""
from __future__ import annotations

import os

import pytest

from finger_common import auth

rclpy_serialization = pytest.importorskip("rclpy.serialization")

from finger_common import cdr  # noqa: E402
from finger_common import ros_interface as ri  # noqa: E402

KEY = bytes(range(32))
TOPIC = "/finger/state"


def signed_state(key=KEY, topic=TOPIC, run="0123abcd") -> bytes:
    m = ri.state_msg(50_000_000, 0.3, 0.1, 5e3)
    m.header.frame_id = auth.run_frame(run, signed=True)
    return auth.sign(key, topic, rclpy_serialization.serialize_message(m))


def test_a_signed_state_verifies_reads_as_before_and_names_its_run():
    data = signed_state()
    assert auth.verify(KEY, TOPIC, data) == auth.OK
    assert cdr.read_state(data) == (50_000_000, 0.3)
    assert auth.run_of(auth.read_frame(data)) == "0123abcd"


def test_the_tag_survives_the_padding_dds_adds():
    """Fast DDS pads a payload to 4 bytes and counts the padding in the encapsulation's options."""
    data = signed_state()
    padded = data[:2] + b"\x00\x03" + data[4:] + b"\0\0\0"
    assert auth.verify(KEY, TOPIC, padded) == auth.OK


@pytest.mark.parametrize("change, verdict", [
    (lambda d: d, auth.OK),
    (lambda d: d[:-1] + bytes([d[-1] ^ 1]), auth.FORGED),  # one bit of the effort (the pressure)
    (lambda d: d[:8] + bytes([d[8] ^ 1]) + d[9:], auth.FORGED),  # one bit of the stamp
    (lambda d: d[:10], auth.MALFORMED),
    (lambda d: b"", auth.MALFORMED),
])
def test_each_change_to_a_signed_message_is_told(change, verdict):
    assert auth.verify(KEY, TOPIC, change(signed_state())) == verdict


def test_another_key_or_topic_is_forged_and_no_tag_is_unsigned():
    data = signed_state()
    assert auth.verify(bytes(32), TOPIC, data) == auth.FORGED
    assert auth.verify(KEY, "/finger/reference", data) == auth.FORGED
    m = ri.state_msg(0, 0.0, 0.0, 0.0)
    assert auth.verify(KEY, TOPIC, rclpy_serialization.serialize_message(m)) == auth.UNSIGNED


@pytest.mark.parametrize("frame", ["hmac1:zz", "hmac1:" + "g" * 64, "run:x hmac1:" + "0" * 63, "xhmac1:" + "0" * 64,
                                   "hmac1:" + "0" * 64 + " trailing"])
def test_a_tag_that_does_not_parse_is_malformed_never_an_exception(frame):
    m = ri.state_msg(0, 0.0, 0.0, 0.0)
    m.header.frame_id = frame
    assert auth.verify(KEY, TOPIC, rclpy_serialization.serialize_message(m)) == auth.MALFORMED


def test_a_new_key_file_is_mode_600_and_loads(tmp_path):
    old = os.umask(0)
    try:
        path = auth.new_key_file(tmp_path)
    finally:
        os.umask(old)
    assert path.stat().st_mode & 0o777 == 0o600
    assert len(auth.load_key(path)) == auth.KEY_BYTES
    assert auth.load_key(path) != auth.load_key(auth.new_key_file(tmp_path, "other.key"))


def test_a_key_file_that_cannot_be_used_is_one_line_naming_it(tmp_path):
    path = auth.new_key_file(tmp_path)
    with pytest.raises(auth.KeyFileError, match=r"^run_key_file .*nope.key: no such key file$"):
        auth.load_key(tmp_path / "nope.key")
    os.chmod(path, 0o644)
    with pytest.raises(auth.KeyFileError, match=r"mode 644 lets others read it; a run key must be mode 600 \(chmod 600"):
        auth.load_key(path)
    os.chmod(path, 0o600)
    path.write_text("not a key\n")
    with pytest.raises(auth.KeyFileError, match="not a run key"):
        auth.load_key(path)
    with pytest.raises(auth.KeyFileError, match="not a regular file"):
        auth.load_key(tmp_path)
    if os.geteuid() != 0:  # root reads a file of mode 000
        locked = auth.new_key_file(tmp_path, "locked.key")
        os.chmod(locked, 0o000)
        with pytest.raises(auth.KeyFileError, match="cannot read the key file"):
            auth.load_key(locked)

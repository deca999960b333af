"""A run's own messages, told from a stranger's: a per-run key and an HMAC-SHA256 tag (no ROS here).

rclpy on Jazzy names no writer per message and the PyPI Fast DDS has no DDS-Security, so anyone on
the domain can publish on a run's topics. Each run therefore has a key (32 random bytes in a file
of mode 600 that the launcher writes and names in the nodes' parameters: it never goes over DDS).
A node signs what it publishes: the tag is the HMAC-SHA256 of the topic's name and the message's
serialized bytes (its stamp included; the tag's own place as its placeholder, and neither the
encapsulation's options nor trailing zero bytes, which DDS adds as padding), carried at the end
of ``header.frame_id``, which the control messages do not use (a state's frame also names the
simulator's run, ``run:<id>``, the explicit signal of a restart). Readers of a keyed run accept a
message only if its tag is valid; a node without a key runs open and checks nothing.

    frame_id = [<base> ' '] 'hmac1:' <64 hex digits>
"""
from __future__ import annotations

import hashlib
import hmac
import os
import secrets
import stat
import struct
from pathlib import Path

TAG_PREFIX = "hmac1:"
TAG_HEX = 64
TAG_TEXT = len(TAG_PREFIX) + TAG_HEX
PLACEHOLDER = TAG_PREFIX + "0" * TAG_HEX
RUN_PREFIX = "run:"
KEY_BYTES = 32
KEY_PARAMETER = "run_key_file"
"""The parameter naming a node's key file ('' or unset: the node runs open)."""

OK, UNSIGNED, MALFORMED, FORGED = "ok", "unsigned", "malformed", "forged"
"""Verdicts of `verify`: a valid tag; no tag; a tag (or frame) that does not parse; a tag that is wrong."""
SIGNED_TOPICS = ("state", "reference", "pressure_cmd", "/diagnostics", "clock_tag")
"""The topics (relative to the namespace) a keyed run signs; /clock, tip and mesh are not (the
markers keep their frame; /clock has no header, and `clock_tag` confirms its ticks)."""
CLOCK_TAG = "clock_tag"
"""std_msgs/Header: the simulator's signed copy of each /clock tick (stamp = the tick)."""

_U32 = struct.Struct("<I")


class KeyFileError(ValueError):
    """A key file that cannot be used; the message is one line naming the file."""


def new_key_file(folder: os.PathLike | str, name: str = "run.key") -> Path:
    """A new key in ``folder/name``, created with mode 600 (never wider, whatever the umask)."""
    path = Path(folder) / name
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    try:
        os.write(fd, secrets.token_hex(KEY_BYTES).encode() + b"\n")
    finally:
        os.close(fd)
    return path


def load_key(path: os.PathLike | str) -> bytes:
    """The key in ``path``; KeyFileError if it is missing, unreadable, not a regular file, readable
    or writable by others than its owner, or not 64 hex digits."""
    path = Path(path)
    try:
        info = path.stat()
    except FileNotFoundError:
        raise KeyFileError(f"{KEY_PARAMETER} {path}: no such key file") from None
    except OSError as exc:
        raise KeyFileError(f"{KEY_PARAMETER} {path}: cannot read the key file ({exc.strerror or exc})") from None
    if not stat.S_ISREG(info.st_mode):
        raise KeyFileError(f"{KEY_PARAMETER} {path}: not a regular file")
    if info.st_mode & 0o077:
        raise KeyFileError(f"{KEY_PARAMETER} {path}: mode {stat.S_IMODE(info.st_mode):03o} lets others read it; "
                           f"a run key must be mode 600 (chmod 600 {path})")
    try:
        with open(path, "rb") as f:
            text = f.read(4 * KEY_BYTES).strip()
    except OSError as exc:
        raise KeyFileError(f"{KEY_PARAMETER} {path}: cannot read the key file ({exc.strerror or exc})") from None
    try:
        key = bytes.fromhex(text.decode("ascii"))
    except (UnicodeDecodeError, ValueError):
        key = b""
    if len(key) != KEY_BYTES:
        raise KeyFileError(f"{KEY_PARAMETER} {path}: not a run key ({2 * KEY_BYTES} hex digits expected)")
    return key


def frame_id(base: str = "", signed: bool = False) -> str:
    """The frame a node writes before `sign`: ``base`` and, if signed, the tag's placeholder."""
    if not signed:
        return base
    return f"{base} {PLACEHOLDER}" if base else PLACEHOLDER


def run_frame(run: str, signed: bool = False) -> str:
    """A state's frame: the simulator's run id (a restart's signal) and, if signed, the tag's place."""
    return frame_id(RUN_PREFIX + run, signed)


def _frame_span(data: bytes) -> tuple[int, int]:
    """(start, end) of header.frame_id's text in CDR bytes (the NUL excluded); ValueError if cut."""
    if len(data) < 16:
        raise ValueError("shorter than a header")
    (n,) = _U32.unpack_from(data, 12)
    if n == 0 or 16 + n > len(data):
        raise ValueError("frame_id is cut")
    return 16, 16 + n - 1


def read_frame(data: bytes) -> str:
    """header.frame_id of a serialized stamped message ('' if it cannot be read)."""
    try:
        start, end = _frame_span(data)
    except (ValueError, struct.error):
        return ""
    return data[start:end].decode("utf-8", "replace")


def run_of(frame: str) -> str:
    """The simulator's run id a state's frame names ('' if none)."""
    first = frame.split(" ", 1)[0]
    return first[len(RUN_PREFIX):] if first.startswith(RUN_PREFIX) else ""


_PREPARED: dict[tuple[bytes, str], "hmac.HMAC"] = {}


def _digest(key: bytes, topic: str, data: bytes) -> bytes:
    prepared = _PREPARED.get((key, topic))
    if prepared is None:  # the key's pads and the topic hashed once: a copy costs a third of a new HMAC
        if len(_PREPARED) > 64:
            _PREPARED.clear()
        prepared = _PREPARED[(key, topic)] = hmac.new(key, topic.encode() + b"\0", hashlib.sha256)
    mac = prepared.copy()
    # what the wire keeps of the bytes: DDS pads a payload to 4 bytes and says so in the
    # encapsulation's options (bytes 2-3), so both are left out
    mac.update(data[:2])
    mac.update(data[4:].rstrip(b"\0"))
    return mac.hexdigest().encode()


def sign(key: bytes, topic: str, data: bytes) -> bytes:
    """``data`` (CDR, written with `frame_id`'s placeholder at the end of its frame) with its tag
    in place. ``topic`` is the fully resolved name it is published on."""
    start, end = _frame_span(data)
    if data[end - TAG_TEXT:end] != PLACEHOLDER.encode():
        raise ValueError("the message's frame_id does not end with the tag's placeholder")
    return data[:end - TAG_HEX] + _digest(key, topic, data) + data[end:]


def verify(key: bytes, topic: str, data: bytes) -> str:
    """`OK`, `UNSIGNED`, `MALFORMED` or `FORGED` for a serialized message received on ``topic``."""
    try:
        start, end = _frame_span(data)
    except (ValueError, struct.error):
        return MALFORMED
    frame = data[start:end]
    at = frame.rfind(TAG_PREFIX.encode())
    if at < 0:
        return UNSIGNED
    tag = frame[at + len(TAG_PREFIX):]
    if at != len(frame) - TAG_TEXT or (at and frame[at - 1:at] != b" ") or not _is_hex(tag):
        return MALFORMED
    zeroed = data[:end - TAG_HEX] + b"0" * TAG_HEX + data[end:]
    return OK if hmac.compare_digest(_digest(key, topic, zeroed), tag) else FORGED


def _is_hex(text: bytes) -> bool:
    return len(text) == TAG_HEX and all(c in b"0123456789abcdef" for c in text)


WHY = {UNSIGNED: "no tag (not this run's)", MALFORMED: "a tag that does not parse",
       FORGED: "a tag that is not this run's key's"}
"""What each refused verdict means, for the counts nodes report."""

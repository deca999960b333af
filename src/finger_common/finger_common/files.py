"""Every file a user names (weights, models, policies, configs, run descriptions, bag metadata) is
read through here: only a regular file under a size limit, so that ``/dev/zero``, a FIFO or a
folder given by mistake is refused in one line instead of hanging the node or filling its memory."""
from __future__ import annotations

import os
import stat
from pathlib import Path

#: the largest text file (YAML, JSON) read whole: every one the stack writes is well under it
TEXT_LIMIT = 16 << 20
#: the largest binary (model.pt, policy.zip) loaded
BINARY_LIMIT = 512 << 20


class InputFileError(ValueError):
    """A file that is not a regular file of an acceptable size; the message names it."""


def _size(value: int) -> str:
    return f"{value / (1 << 20):.0f} MiB" if value >= 1 << 20 else f"{value} bytes"


def check_regular(path: os.PathLike | str, limit: int = TEXT_LIMIT, what: str = "file") -> Path:
    """``path`` if it is a regular file of at most ``limit`` bytes, else InputFileError. Only
    ``stat`` is called, which never blocks (an ``open`` of a FIFO does)."""
    path = Path(path)
    try:
        info = path.stat()
    except FileNotFoundError:
        raise InputFileError(f"{path}: no such {what}") from None
    except OSError as exc:
        raise InputFileError(f"{path}: cannot read the {what} ({exc.strerror or exc})") from None
    if stat.S_ISDIR(info.st_mode):
        raise InputFileError(f"{path}: cannot read it: is a folder, expected a {what}")
    if not stat.S_ISREG(info.st_mode):
        kind = ("a character device" if stat.S_ISCHR(info.st_mode) else "a block device" if stat.S_ISBLK(info.st_mode)
                else "a FIFO" if stat.S_ISFIFO(info.st_mode) else "a socket" if stat.S_ISSOCK(info.st_mode)
                else "not a regular file")
        raise InputFileError(f"{path}: is {kind}, not a regular file: refused as a {what}")
    if info.st_size > limit:
        raise InputFileError(f"{path}: {info.st_size} bytes, over the {_size(limit)} a {what} may have: refused")
    return path


def read_bytes(path: os.PathLike | str, limit: int = TEXT_LIMIT, what: str = "file") -> bytes:
    """The content of a regular file of at most ``limit`` bytes (read no further than that, should
    it grow meanwhile); InputFileError otherwise."""
    path = check_regular(path, limit, what)
    try:
        with open(path, "rb") as f:
            data = f.read(limit + 1)
    except OSError as exc:
        raise InputFileError(f"{path}: cannot read the {what} ({exc.strerror or exc})") from None
    if len(data) > limit:
        raise InputFileError(f"{path}: over the {_size(limit)} a {what} may have: refused")
    return data


def read_text(path: os.PathLike | str, limit: int = TEXT_LIMIT, what: str = "file") -> str:
    """:func:`read_bytes` decoded as UTF-8; InputFileError naming the byte where it is not."""
    data = read_bytes(path, limit, what)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise InputFileError(f"{path}: not UTF-8 text (byte {exc.start}): not a {what}") from None

"""Writing to disk so that a crash or a full disk leaves either the old file or the new one."""
from __future__ import annotations

import errno as _errno
import os
import sys
from pathlib import Path


def _os_write(fd: int, data: memoryview) -> int:
    """The one place that writes to disk (tests replace it to simulate a full disk)."""
    return os.write(fd, data)


def _write_all(fd: int, data: bytes | bytearray | memoryview) -> int:
    # looked up on the package, so that replacing finger_common.bag._os_write takes effect
    os_write = sys.modules[__package__]._os_write
    view = memoryview(data).cast('B')
    written = 0
    while written < len(view):
        n = os_write(fd, view[written:])
        if n <= 0:
            raise OSError(_errno.EIO, 'write returned 0')
        written += n
    return written


def _os_reason(exc: OSError) -> str:
    if exc.errno is not None:
        return f'{os.strerror(exc.errno)} (errno {_errno.errorcode.get(exc.errno, exc.errno)})'
    return str(exc)


def _write_file_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(f'.{path.name}.tmp')
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
    try:
        try:
            _write_all(fd, text.encode('utf-8'))
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except BaseException:
        try:
            tmp.unlink()
        except OSError:
            pass
        raise
    _fsync_dir(path.parent)


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


class _Sink:
    """The output stream mcap's Writer writes to: unbuffered, every byte goes through
    :func:`_os_write`, so a failure is seen at once and the file holds exactly what was
    accepted."""

    def __init__(self, fd: int) -> None:
        self.fd = fd
        self.position = 0

    def write(self, data: bytes | bytearray | memoryview) -> int:
        n = len(memoryview(data).cast('B'))
        if n:
            try:
                _write_all(self.fd, data)
            finally:
                self.position = os.lseek(self.fd, 0, os.SEEK_CUR)
        return n

    def tell(self) -> int:
        return self.position

    def flush(self) -> None:
        pass

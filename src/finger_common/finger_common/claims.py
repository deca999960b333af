"""One run per namespace on this machine, without waiting for discovery.

A simulator claims its state topic in its DDS domain (``/finger/state`` in domain 0: the
namespace's run) by holding an exclusive ``flock`` on a small
file; the kernel drops the lock when the process ends, however it ends (SIGKILL included), so
a claim can never be left stale. A second simulator there, ``finger run`` and ``finger play``
ask the claim first: the answer is immediate and certain, where the graph's answer waits for
DDS discovery (over 2 s on a loaded machine, longer than a short run). Runs on other hosts or
in other containers are not seen here; the graph checks (``ros_interface.live_writers`` and
the simulator's twin check) still cover them.
"""
from __future__ import annotations

import errno
import fcntl
import json
import os
import socket
import tempfile
import time
from pathlib import Path
from urllib.parse import quote


class TopicTaken(Exception):
    """Another live process on this machine holds the claim."""


def claims_dir() -> Path:
    """Per user: ``$XDG_RUNTIME_DIR/finger-claims``, else the temporary folder's ``finger-claims-<uid>``."""
    runtime = os.environ.get("XDG_RUNTIME_DIR")
    return Path(runtime) / "finger-claims" if runtime else Path(tempfile.gettempdir()) / f"finger-claims-{os.getuid()}"


def claim_file(domain: int, topic: str) -> Path:
    return claims_dir() / f"domain{int(domain)}{quote(topic, safe='')}.lock"


def _describe(path: Path, topic: str) -> str:
    try:
        who = json.loads(path.read_text() or "{}")
    except (OSError, ValueError):
        who = {}
    if not who:  # locked a moment ago, not yet written
        return f"{topic} is already published by a simulator starting on this machine now"
    age = time.time() - float(who.get("started", time.time()))
    return (f"{topic} is already published by {who.get('node', 'a simulator')} on this machine "
            f"(pid {who.get('pid', '?')}, started {age:.1f} s ago)")


class Claim:
    """Held from construction until ``release()`` or the process's end."""

    def __init__(self, domain: int, topic: str, node: str):
        self.path = claim_file(domain, topic)
        self.path.parent.mkdir(mode=0o700, parents=True, exist_ok=True)
        self.fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o600)
        if not self._lock():
            os.close(self.fd)
            self.fd = None
            raise TopicTaken(_describe(self.path, topic))
        record = json.dumps(dict(node=node, pid=os.getpid(), host=socket.gethostname(), started=time.time()))
        os.ftruncate(self.fd, 0)
        os.pwrite(self.fd, record.encode(), 0)

    def _lock(self, patience: float = 0.2) -> bool:
        # a few tries: ``holder()`` holds a shared lock for a few microseconds while it asks
        end = time.monotonic() + patience
        while True:
            try:
                fcntl.flock(self.fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
                return True
            except OSError as exc:
                if exc.errno not in (errno.EWOULDBLOCK, errno.EAGAIN):
                    raise
            if time.monotonic() >= end:
                return False
            time.sleep(0.01)

    def release(self) -> None:
        # the file stays: unlinking a lock file lets a third process lock a new file of the same
        # name while a second one waits on the old
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None


def holder(domain: int, topic: str) -> str | None:
    """Who holds ``topic``'s claim, in words, or None when no live process does."""
    path = claim_file(domain, topic)
    try:
        fd = os.open(path, os.O_RDONLY)
    except FileNotFoundError:
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except OSError as exc:
        if exc.errno not in (errno.EWOULDBLOCK, errno.EAGAIN):
            raise
        return _describe(path, topic)
    finally:
        os.close(fd)
    return None

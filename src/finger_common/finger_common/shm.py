"""Shared memory that Fast DDS leaves behind when a node dies by a signal.

Each Fast DDS participant maps a segment in /dev/shm (``fastrtps_<16 hex>``, about 100 kB here,
plus its ``_el`` lock file, which the live owner holds with flock). A node killed with SIGKILL
cannot remove them, and nothing else does: a soak that kills nodes for hours fills /dev/shm.
Fast DDS's own tool, ``fastdds shm clean``, removes the segments whose lock no live process holds;
the launcher runs it after a run in which a node died by a signal.
"""
from __future__ import annotations

import fcntl
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

SHM_DIR = Path("/dev/shm")
_SEGMENT_LOCK = re.compile(r"^fastrtps_[0-9a-z]{16}_el$")


def _unlocked(path: Path) -> bool:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return False
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        return False  # a live participant holds it
    else:
        fcntl.flock(fd, fcntl.LOCK_UN)
        return True
    finally:
        os.close(fd)


def zombie_segments(shm_dir: Path = SHM_DIR) -> list[Path]:
    """The Fast DDS segments no live process holds (their owners died without removing them)."""
    try:
        names = os.listdir(shm_dir)
    except FileNotFoundError:
        return []
    return [shm_dir / n[:-3] for n in sorted(names) if _SEGMENT_LOCK.match(n) and _unlocked(shm_dir / n)]


def usage(shm_dir: Path = SHM_DIR) -> tuple[int, int]:
    """(files, bytes) of Fast DDS's in ``shm_dir`` (segments, ports, locks, semaphores)."""
    files = size = 0
    try:
        entries = list(os.scandir(shm_dir))
    except FileNotFoundError:
        return 0, 0
    for e in entries:
        if "fastrtps" in e.name:
            try:
                size += e.stat().st_blocks * 512  # what the segment occupies, not its sparse length
            except OSError:
                continue
            files += 1
    return files, size


def fastdds_tool() -> str | None:
    """Fast DDS's command-line tool: beside this interpreter (a venv), else on PATH (a ROS install)."""
    beside = Path(sys.executable).parent / "fastdds"
    return str(beside) if beside.exists() else shutil.which("fastdds")


def clean(timeout: float = 20.0) -> str | None:
    """Run ``fastdds shm clean``; its report in one line, or None where the tool is missing or failed."""
    tool = fastdds_tool()
    if tool is None:
        return None
    try:
        out = subprocess.run([tool, "shm", "clean"], capture_output=True, text=True, timeout=timeout)
    except (OSError, subprocess.TimeoutExpired):
        return None
    if out.returncode != 0:
        return None
    return ", ".join(line.strip() for line in out.stdout.splitlines()[1:] if line.strip())

"""What each test session holds alone: its own DDS domain, on the loopback only.

Every process that runs tests (the plain ``pytest``, or each pytest-xdist worker) takes domains
no other test session on this machine holds, by an exclusive ``flock`` it keeps until it ends, so
that parallel workers, and other checkouts' suites on the same machine, never hear each other's
nodes; a simulator's claim (finger_common.claims) is per domain, so claims do not collide either.
"""
import fcntl
import os
import tempfile
from pathlib import Path

FIRST_DOMAIN, BLOCK, BLOCKS = 100, 3, 40  # 100..219 (Fast DDS's ports allow 0..232); below, people's own runs
_held = []


def own_domains() -> int:
    """The first of a free block of 3 domains in 100..219 (one for the session's nodes, two for
    `finger reproduce`'s side-by-side runs), starting at a block that depends on the pid."""
    folder = Path(tempfile.gettempdir()) / f"finger-test-domains-{os.getuid()}"
    folder.mkdir(mode=0o700, exist_ok=True)
    start = os.getpid() % BLOCKS
    for k in range(BLOCKS):
        first = FIRST_DOMAIN + BLOCK * ((start + k) % BLOCKS)
        fd = os.open(folder / f"{first}.lock", os.O_RDWR | os.O_CREAT, 0o600)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            continue
        _held.append(fd)  # the kernel releases it when this process ends, however it ends
        return first
    return FIRST_DOMAIN + BLOCK * start  # all held: share a block, as before


_first = own_domains()
os.environ["ROS_DOMAIN_ID"] = str(_first)
os.environ["FINGER_EVALUATION_DOMAINS"] = f"{_first + 1},{_first + 2}"  # finger_bringup.reproduce
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"


LONGEST_FIRST = ("src/finger_bringup/test/test_reproduce.py",)
"""Files whose tests take minutes (finger reproduce's: 530 s of an 1131 s whole suite): collected
first, so that one worker runs them while the other runs the rest; last, they were the suite's tail."""


def pytest_collection_modifyitems(config, items):
    items.sort(key=lambda item: not item.nodeid.startswith(LONGEST_FIRST))  # stable: the rest keep their order

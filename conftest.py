"""What each test session holds alone: its own DDS domain, on the loopback only.

Every process that runs tests (the plain ``pytest``, or each pytest-xdist worker) takes a domain
no other test session on this machine holds, by an exclusive ``flock`` it keeps until it ends, so
that parallel workers, and other checkouts' suites on the same machine, never hear each other's
nodes; a simulator's claim (finger_common.claims) is per domain, so claims do not collide either.
"""
import fcntl
import os
import tempfile
from pathlib import Path

FIRST_DOMAIN, DOMAINS = 10, 200   # 10..209: Fast DDS's ports allow 0..232; 0..9 are left to people's own runs
_held = []


def own_domain() -> int:
    """The first free domain of 10..209, starting at one that depends on the pid."""
    folder = Path(tempfile.gettempdir()) / f"finger-test-domains-{os.getuid()}"
    folder.mkdir(mode=0o700, exist_ok=True)
    start = os.getpid() % DOMAINS
    for k in range(DOMAINS):
        domain = FIRST_DOMAIN + (start + k) % DOMAINS
        fd = os.open(folder / f"{domain}.lock", os.O_RDWR | os.O_CREAT, 0o600)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(fd)
            continue
        _held.append(fd)  # the kernel releases it when this process ends, however it ends
        return domain
    return FIRST_DOMAIN + start  # all held: share one, as before


os.environ["ROS_DOMAIN_ID"] = str(own_domain())
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"

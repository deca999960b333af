"""Nothing outlives the process that started it: the parent-death signal, for the launcher and for launch.

`finger run`'s launcher sets it in each child before exec (`preexec`); ``ros2 launch`` has no such
hook, so the launch file starts each node through this module as its ``prefix``:

    python -m finger_common.parent_death PARENT_PID SIGNAL -- NODE_COMMAND...

which sets the signal and then execs the node (same pid, so launch's own signals reach the node).
Without it, a node started before a launch failed would keep running, orphaned, and hold the
namespace. Linux only; elsewhere the node just runs.
"""
from __future__ import annotations

import ctypes
import os
import signal
import sys

_PR_SET_PDEATHSIG = 1
try:
    _prctl = ctypes.CDLL(None, use_errno=True).prctl if sys.platform.startswith("linux") else None
except (OSError, AttributeError):
    _prctl = None


def preexec(parent_pid: int, death_signal: int = signal.SIGKILL):
    """In the child, before exec: SIGINT back to its default (a launcher started from a background
    shell inherits it ignored, and the nodes' clean stop is on SIGINT), and `death_signal` when the
    parent dies (Linux). SIGKILL for a node: on SIGTERM a simulator's clean stop and Fast DDS's
    teardown take over a second (docs/ros-graph.md, "The launcher"), and a node has nothing to
    save that the recorder does not hold. A recorder gets SIGTERM: it closes its bag on it.

    The death signal follows the *thread* that forked: start a graph from a thread that outlives it.
    """
    death_signal = int(death_signal)

    def setup() -> None:
        signal.signal(signal.SIGINT, signal.SIG_DFL)
        if _prctl is None:
            return
        _prctl(_PR_SET_PDEATHSIG, death_signal, 0, 0, 0)
        if os.getppid() != parent_pid:          # the parent died before prctl took effect
            os.kill(os.getpid(), death_signal)

    return setup


def prefix(death_signal: int = signal.SIGKILL) -> list[str]:
    """The command words that start a node under this process with `death_signal` on its death."""
    return [sys.executable, "-m", __name__, str(os.getpid()), signal.Signals(death_signal).name, "--"]


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) < 4 or argv[2] != "--" or not argv[0].isdigit() or argv[1] not in signal.Signals.__members__:
        print("usage: python -m finger_common.parent_death PARENT_PID SIGNAL -- COMMAND...", file=sys.stderr)
        return 2
    preexec(int(argv[0]), signal.Signals[argv[1]])()
    try:
        os.execvp(argv[3], argv[3:])
    except OSError as e:
        print(f"parent_death: cannot start {argv[3]}: {e}", file=sys.stderr)
        return 127


if __name__ == "__main__":
    sys.exit(main())

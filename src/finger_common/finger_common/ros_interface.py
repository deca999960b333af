"""The graph's contract in code, in one import for the nodes: topic names and QoS (topics),
message <-> plain-number conversion (messages), and starting, spinning and stopping a node (spinning).
"""
from __future__ import annotations

from .ros.messages import *  # noqa: F401,F403
from .ros.messages import __all__ as _messages
from .ros.spinning import *  # noqa: F401,F403
from .ros.spinning import __all__ as _spin
from .ros.topics import *  # noqa: F401,F403
from .ros.topics import __all__ as _topics

__all__ = [*_topics, *_messages, *_spin]

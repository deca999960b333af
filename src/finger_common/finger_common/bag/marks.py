"""What a recorder says about a bag's messages: which are the run's own, and who wrote each topic.

Keyed (finger_common.auth), the recorder keeps a stranger's message of a signed topic on that
topic's side channel, ``/unauthenticated<topic>``: a topic like any other, so rosbag2, the
``rosbags`` reader and Foxglove still open the bag, and the evidence is all there, while the run's
own topic holds only its own messages. ``custom_data`` says which mode the run had and what was
moved (`AUTHENTICATION`), and every node seen publishing each topic (`WRITERS`).
"""
from __future__ import annotations

import json
from dataclasses import dataclass, field

AUTHENTICATION = "finger_authentication"
WRITERS = "finger_writers"
SIDE_PREFIX = "/unauthenticated"


@dataclass(frozen=True)
class Marks:
    mode: str = "unknown"
    """'authenticated', 'open', or 'unknown' (a bag recorded before marks, or by another recorder)."""
    unauthenticated: dict = field(default_factory=dict)
    """side channel -> messages kept there."""
    writers: dict = field(default_factory=dict)
    """topic -> the nodes seen publishing it."""

    @property
    def authenticated(self) -> bool:
        return self.mode == "authenticated"


def is_side_channel(topic: str) -> bool:
    return topic.startswith(SIDE_PREFIX + "/")


def marks_of(custom_data) -> Marks:
    """The marks in a bag's ``custom_data`` (a missing or unreadable entry reads as unknown)."""
    if not isinstance(custom_data, dict):
        return Marks()
    try:
        auth = json.loads(custom_data.get(AUTHENTICATION, "{}"))
        writers = json.loads(custom_data.get(WRITERS, "{}"))
    except (TypeError, ValueError):
        return Marks()
    if not isinstance(auth, dict) or not isinstance(writers, dict):
        return Marks()
    return Marks(str(auth.get("mode", "unknown")), dict(auth.get("unauthenticated") or {}), writers)

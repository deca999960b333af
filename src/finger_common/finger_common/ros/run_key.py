"""A node's side of its run's key (finger_common.auth): sign what it publishes, check what it reads.

A node given ``run_key_file`` signs and checks; without it the node runs open, as a node started by
hand does, and says so once at start-up. A key file that cannot be used stops the node with one
line (a ValueError: exit code 2).
"""
from __future__ import annotations

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.serialization import serialize_message

from .. import auth


class RunKey:
    """The key (or None: open) and the counts of what it refused, by topic and verdict."""

    def __init__(self, node, key: bytes | None):
        self.node, self.key = node, key
        self.refused: dict[str, int] = {}
        self.last_refusal = ""

    @classmethod
    def of(cls, node) -> RunKey:
        """Declare ``run_key_file`` and load the key it names (`announce` says which, once the node is up)."""
        node.declare_parameter(auth.KEY_PARAMETER, "", ParameterDescriptor(
            description="the run's key file (mode 600; finger run and the launch file write it): sign what "
                        "this node publishes and accept only what is signed with it ('': open, nothing checked)",
            read_only=True))
        path = node.get_parameter(auth.KEY_PARAMETER).value
        return cls(node, auth.load_key(path) if path else None)  # KeyFileError is a ValueError: one line, exit 2

    def announce(self) -> None:
        """Say once, when the node is up (a node that stops on a bad setting says only that), whether it is keyed."""
        if self.key is None:
            self.node.get_logger().info("open: no run_key_file, so nothing this node reads is checked and nothing "
                                        "it publishes is signed")
        else:
            self.node.get_logger().info("authenticated: what this node publishes is signed with the run's key, and "
                                        "only messages signed with it are accepted")

    @property
    def keyed(self) -> bool:
        return self.key is not None

    def publish(self, pub, msg, base: str = "") -> None:
        """``msg`` (with a header, or a Header itself) on ``pub``, its frame ``base`` and, when keyed, the tag."""
        header = getattr(msg, "header", msg)
        if self.key is None:
            header.frame_id = base
            pub.publish(msg)
            return
        header.frame_id = auth.frame_id(base, signed=True)
        pub.publish(auth.sign(self.key, pub.topic_name, serialize_message(msg)))

    def accepts(self, topic: str, data: bytes) -> bool:
        """Whether a message received on ``topic`` (its resolved name) is the run's; an open node
        accepts everything. A refused one is counted (`refused`, `last_refusal`)."""
        if self.key is None:
            return True
        verdict = auth.verify(self.key, topic, data)
        if verdict == auth.OK:
            return True
        self.refused[verdict] = self.refused.get(verdict, 0) + 1
        self.last_refusal = f"ignored a message on {topic}: {auth.WHY[verdict]}"
        return False

    def counts(self) -> dict[str, int]:
        """The refusals as diagnostics values: ``unauthenticated_<verdict>: n``."""
        return {f"unauthenticated_{k}": v for k, v in self.refused.items()}

"""recorder: the graph's topics, as the bytes came off the wire, into a rosbag2 MCAP bag.

Subscriptions are raw (no deserialisation), so the bag holds exactly what was published, and
strict readers accept it. Every topic of the design is recorded by default; ``topics`` and
``patterns`` change that. The bag is closed properly on Ctrl-C and SIGTERM; after a SIGKILL,
``finger bag repair DIR`` recovers it up to its last complete chunk.

The state topic is subscribed last, once every other listed topic has matched a publisher and
the reference and /clock, which a waiting simulator keeps republishing, have delivered a message,
the reference one stamped with a tick heard on /clock (or after ``match_timeout``): the simulator
starts the loop when ``state`` has its subscribers, so the bag misses none of the run's
references and commands.
"""
from __future__ import annotations

import importlib
import json
import re
import sys
import time
from pathlib import Path

import rclpy
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy

from finger_common import auth, cdr, lockstep
from finger_common import ros_interface as ri
from finger_common.bag import BagError, BagWriter, qos_dict
from finger_common.bag.marks import AUTHENTICATION, SIDE_PREFIX, WRITERS
from finger_common.memory import fix_mmap_threshold
from finger_common.ros.run_key import RunKey

#: the design's topics (relative to the namespace) and their types
DESIGN_TOPICS = {
    ri.CLOCK: "rosgraph_msgs/msg/Clock",
    ri.STATE: "sensor_msgs/msg/JointState",
    ri.TIP: "geometry_msgs/msg/PointStamped",
    ri.REFERENCE: "trajectory_msgs/msg/JointTrajectory",
    ri.PRESSURE_CMD: "sensor_msgs/msg/FluidPressure",
    ri.MESH: "visualization_msgs/msg/Marker",
    ri.DIAGNOSTICS: "diagnostic_msgs/msg/DiagnosticArray",
}


def message_class(type_name: str):
    """The Python class of ``pkg/msg/Name``; ValueError (one line) where this installation has none
    (a custom message type: only common_interfaces come with the pip wheels)."""
    parts = type_name.split("/")
    if len(parts) != 3 or parts[1] != "msg" or not all(parts):
        raise ValueError(f"message type {type_name!r} is not of the form package/msg/Name")
    pkg, _, name = parts
    try:
        return getattr(importlib.import_module(f"{pkg}.msg"), name)
    except (ImportError, AttributeError):
        raise ValueError(f"message type {type_name} is not installed here (no Python module {pkg}.msg with "
                         f"{name}; custom message packages are not built in the pip installation)") from None


def compile_patterns(patterns) -> list:
    """The recorder's ``patterns`` as regular expressions; ValueError naming the one that is none."""
    compiled = []
    for x in patterns:
        if not x:
            continue
        try:
            compiled.append(re.compile(x))
        except re.error as exc:
            raise ValueError(f"parameter 'patterns': {x!r} is not a regular expression ({exc})") from None
    return compiled


def _qos_of(info) -> dict:
    q = info.qos_profile
    return qos_dict(history=q.history.name.lower(), depth=q.depth, reliability=q.reliability.name.lower(),
                    durability=q.durability.name.lower())


class Recorder(Node):
    def __init__(self):
        super().__init__("recorder")
        d = lambda text: ParameterDescriptor(description=text)  # noqa: E731
        self.declare_parameter("bag", "bags/run", d("bag directory to create (must not exist or be empty)"))
        self.declare_parameter("topics", list(DESIGN_TOPICS), d("topic names to record, relative to the namespace"))
        self.declare_parameter("patterns", [""], d("regular expressions: also record every discovered topic that matches"))
        self.declare_parameter("compression", "", d("'' (none), 'zstd' or 'lz4', per chunk"))
        self.declare_parameter("chunk_size", 1 << 20, d("bytes per MCAP chunk"))
        self.declare_parameter("run_config", "{}", d("JSON text stored in the bag: what produced this run"))
        self.declare_parameter("match_timeout", 10.0, d("wall s to wait for the other topics before recording state"))
        self.declare_parameter("idle_timeout", 60.0, d("wall s after which a recorder that heard nothing says so "
                                                       "and exits with code 1 (0: wait for ever)"))
        self.declare_parameter("flush_period", 1.0, d("wall s between flushes of the chunk in progress to disk: the most "
                                                      "a SIGKILL can lose (0: only whole chunks, by chunk_size)"))
        p = lambda n: self.get_parameter(n).value  # noqa: E731
        self.key = RunKey.of(self)  # keyed: each message of a signed topic is marked the run's or a stranger's
        try:
            run_config = json.loads(p("run_config"))
        except json.JSONDecodeError as exc:
            raise ValueError(f"parameter 'run_config' is not JSON: {exc}") from None
        self.patterns = compile_patterns(p("patterns"))  # before the bag exists: a bad one leaves none
        self.bag_path = Path(p("bag"))
        self.writer = BagWriter(self.bag_path, compression=p("compression") or None, chunk_size=p("chunk_size"),
                                custom_data={k: json.dumps(v) if not isinstance(v, str) else v
                                             for k, v in run_config.items()},
                                metadata={"finger_run": {"config": json.dumps(run_config, sort_keys=True)}})
        self.wanted = {self._resolve(t): DESIGN_TOPICS.get(t) for t in p("topics")}
        self.state_topic = self._resolve(ri.STATE)
        self.republished = {self._resolve(ri.REFERENCE), ri.CLOCK}
        self.signed = {self.resolve_topic_name(self._resolve(t)) for t in auth.SIGNED_TOPICS}
        self.strangers: dict[str, int] = {}  # stored topic -> messages kept on its side channel
        self.stored_types: dict[str, tuple[str, list]] = {}
        self.writers: dict[str, set[str]] = {}  # stored topic -> every node seen publishing it
        self.create_timer(0.5, self._note_writers)
        self.heard: set[str] = set()
        self.stamps_heard: dict[str, set[int | None]] = {name: set() for name in self.republished}  # until state
        self.subs = {}
        self.unrecordable: set[str] = set()  # topics of a type this installation lacks, said once
        self.loop_group = ri.LoopGroup()  # one reused wait set (ri.loop_spin): a flood costs the recorder less
        self.created = time.monotonic()
        self.create_timer(0.05, self._discover)
        ri.refuse_runtime_changes(self)  # the bag, its compression and topics are fixed when it opens
        self.written_since_flush = False
        self.idle_failure = ""
        if p("idle_timeout") > 0:
            self.create_timer(1.0, self._check_idle)
        if p("flush_period") > 0:
            self.create_timer(float(p("flush_period")), self._flush)
        self.key.announce()
        self.get_logger().info(f"recording {len(self.wanted)} topics (+ patterns) to {self.bag_path}")

    def _resolve(self, name: str) -> str:
        return name if name.startswith("/") else f"{self.get_namespace().rstrip('/')}/{name}"

    def _discover(self):
        known = dict(self.get_topic_names_and_types())
        for name, types in known.items():
            if (name not in self.wanted and name not in self.unrecordable and name not in self.subs
                    and any(p.search(name) for p in self.patterns)):
                self.wanted[name] = types[0]
        # a reader that sees its publisher may not be seen by it yet (DDS matches both ends apart):
        # the topics a waiting simulator keeps republishing (reference, /clock) count once a message came
        others_ready = all(sub.get_publisher_count() > 0 and (name not in self.republished or name in self.heard)
                           for name, sub in self.subs.items() if name != self.state_topic) and self._tick_heard()
        for name, type_name in list(self.wanted.items()):  # _subscribe may drop one
            if name in self.subs:
                continue
            type_name = type_name or (known.get(name) or [None])[0]
            if type_name is None:
                continue
            if name == self.state_topic and len(self.subs) < len(self.wanted) - 1 and not self._waited():
                continue
            if name == self.state_topic and not (others_ready or self._waited()):
                continue
            self._subscribe(name, type_name)

    def _tick_heard(self) -> bool:
        """Whether the reference of a tick heard on /clock came. The reference publisher sends the
        references of t and t + dt at each tick, those of a repeated tick only RESEND_S apart: a
        recorder that matched between the two had heard a reference, and the loop's first one (t)
        came only to the controller: the bag missed the run's first sample (docs/bags.md, "The bag
        holds the run's first sample")."""
        reference, clock = self._resolve(ri.REFERENCE), ri.CLOCK
        if reference not in self.wanted or clock not in self.wanted:
            return True
        if None in self.stamps_heard[reference] | self.stamps_heard[clock]:
            return True  # not little-endian CDR: no stamp to compare, heard is all it can say
        return bool(self.stamps_heard[reference] & self.stamps_heard[clock])

    def _waited(self) -> bool:
        return time.monotonic() - self.created > self.get_parameter("match_timeout").value

    def _subscribe(self, name, type_name):
        try:
            kind = message_class(type_name)
        except ValueError as exc:  # a custom type a pattern matched: the rest is still recorded
            self.wanted.pop(name, None)
            self.unrecordable.add(name)
            self.get_logger().warning(f"not recording {name}: {exc}")
            return
        stored = self.resolve_topic_name(name)  # the name after remapping: the topic the bag really holds
        infos = self.get_publishers_info_by_topic(stored)
        offered = [_qos_of(i) for i in infos] or [qos_dict(depth=ri.CONTROL_QOS.depth)]
        self.writer.add_topic(stored, type_name, qos_profiles=offered)
        self.stored_types[stored] = (type_name, offered)
        qos = QoSProfile(depth=ri.CONTROL_QOS.depth, reliability=ReliabilityPolicy.RELIABLE)
        if infos and any(i.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT for i in infos):
            qos.reliability = ReliabilityPolicy.BEST_EFFORT
        self.subs[name] = self.create_subscription(
            kind, name, lambda data, info, n=name, s=stored: self._on_message(n, s, data, info),
            qos, raw=True, callback_group=self.loop_group)

    def _check_idle(self):
        """A recorder that hears nothing (a graph that is not there, another namespace) must not
        leave an empty bag behind in silence."""
        limit = self.get_parameter("idle_timeout").value
        if not self.heard and time.monotonic() - self.created > limit:
            self.idle_failure = (f"heard nothing on {', '.join(sorted(self.wanted))} within {limit:g} s: is the "
                                 f"graph running in {self.get_namespace()}? The bag {self.bag_path} is empty")

    def _flush(self):
        """The chunk in progress to disk (fsync), if anything came since the last flush."""
        if self.written_since_flush:
            restored = self.writer.restored
            self.writer.flush()
            self.written_since_flush = False
            if self.writer.restored > restored:
                self.get_logger().warning(f"the bag {self.bag_path} was deleted while recording: put back, with "
                                          f"everything recorded so far; recording goes on")

    def _note_writers(self):
        """Every node seen publishing a recorded topic, kept in the bag: an open run's evaluation
        refuses a loop topic with a second writer (it may have steered or faked the run)."""
        for stored in self.stored_types:
            for info in self.get_publishers_info_by_topic(stored):
                self.writers.setdefault(stored, set()).add(ri.endpoint_node(info))

    def _stranger(self, stored: str, data: bytes) -> bool:
        """Keyed: whether a message of a signed topic is not the run's (then it goes, still kept, to
        its side channel ``/unauthenticated<topic>``, which every bag reader opens as a topic)."""
        if not self.key.keyed or stored not in self.signed or self.key.accepts(stored, data):
            return False
        side = SIDE_PREFIX + stored
        if side not in self.strangers:
            type_name, offered = self.stored_types[stored]
            self.writer.add_topic(side, type_name, qos_profiles=offered)
            self.strangers[side] = 0
        self.strangers[side] += 1
        return True

    def _on_message(self, name, stored, data: bytes, info):
        data = bytes(data)
        stranger = self._stranger(stored, data)
        self.written_since_flush = True
        if not stranger:
            self.heard.add(name)
        if name in self.stamps_heard and self.state_topic not in self.subs and not stranger:
            stamps = self.stamps_heard[name]
            if len(stamps) > 1000:  # a flood before the loop starts: keep the newest
                stamps.clear()
            if name != ri.CLOCK and not _valid_reference(data):
                return self._write(SIDE_PREFIX + stored if stranger else stored, data, info)
            stamps.add(cdr.read_stamp(data))
        self._write(SIDE_PREFIX + stored if stranger else stored, data, info)

    def _write(self, topic, data: bytes, info):
        received = info.get("received_timestamp") if isinstance(info, dict) else getattr(info, "received_timestamp", 0)
        source = info.get("source_timestamp") if isinstance(info, dict) else getattr(info, "source_timestamp", 0)
        self.writer.write(topic, data, log_time_ns=received or time.time_ns(), publish_time_ns=source or None)

    def close(self):
        self.writer.set_custom_data(AUTHENTICATION, json.dumps(
            {"mode": "authenticated" if self.key.keyed else "open", "signed_topics": sorted(self.signed),
             "side_channel": SIDE_PREFIX, "unauthenticated": self.strangers}, sort_keys=True))
        self.writer.set_custom_data(WRITERS, json.dumps({t: sorted(w) for t, w in self.writers.items()},
                                                        sort_keys=True))
        self.writer.close()
        counts = ", ".join(f"{t}: {n}" for t, n in sorted(self.writer.counts.items()))
        print(f"bag closed: {self.bag_path} ({counts})", file=sys.stderr)  # rclpy may be shut down by now


def _valid_reference(data: bytes) -> bool:
    """Whether a reference is one a controller would take (a NaN copy of a real one proves nothing)."""
    try:
        read = cdr.read_reference(data)
    except ValueError:
        return False
    if read is None:
        return True  # not little-endian CDR: nothing to check here
    stamp, preview = read
    return lockstep.reference_problem(stamp, preview) == ""


def main(args=None) -> int:
    fix_mmap_threshold()  # long-lived: keep its memory flat
    stop = ri.init_ros(args)  # SIGINT and SIGTERM close the bag alike, however often they come
    node = None
    code = 0
    try:
        node = Recorder()
        ri.spin(node, stop, done=lambda: bool(node.idle_failure), events=False)
        if node.idle_failure:
            print(f"recorder: {node.idle_failure}", file=sys.stderr)
            code = 1
    except (BagError, ValueError) as exc:
        print(f"recorder: {exc}", file=sys.stderr)
        code = 2
    except ParameterException as exc:
        print(f"recorder: {ri.parameter_problem(exc)}", file=sys.stderr)
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            try:
                node.close()
            except BagError as exc:
                print(f"recorder: {exc}", file=sys.stderr)
                code = 1
            node.destroy_node()
        rclpy.try_shutdown()
        stop.finished()
    return code


if __name__ == "__main__":
    sys.exit(main())

"""ROS 2 node around the finger simulator: state out, pressure commands in, lockstep or realtime.

Lockstep (default): the state stamped t_k is published, and the finger steps only when a
``pressure_cmd`` stamped t_k arrives, or when ``lockstep_timeout`` wall seconds pass; then
``timeout_policy`` applies: ``hold`` steps with the last applied pressure, ``stop`` ends the node
with an error. While it waits, the node republishes the same state every ``republish_period``
(controllers answer a stamp once), so late or restarted controllers find the loop. The rules
are finger_common.lockstep's `SimulatorSide` (tested there without ROS); this node moves messages.
"""
from __future__ import annotations

import collections
import math
import os
import secrets
import socket
import sys
import time

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.exceptions import ParameterException

from finger_common import auth, cdr, lockstep
from finger_common.claims import Claim, TopicTaken
from finger_common import ros_interface as ri
from finger_common.memory import fix_mmap_threshold
from finger_common.ros.run_key import RunKey
from geometry_msgs.msg import Point, PointStamped
from rclpy.serialization import deserialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import FluidPressure
from std_msgs.msg import ColorRGBA, Header
from std_srvs.srv import Trigger
from visualization_msgs.msg import Marker

from .config import CHOICES, RANGES, FingerConfig, setting_table
from .errors import FingerSimError, StepFailedError
from .sim import FingerSim

NODE_SETTINGS = {
    # name: (default, description, range or choices)
    "mode": ("lockstep", "'lockstep': step on each matching command; 'realtime': step on a wall timer", ("lockstep", "realtime")),
    "lockstep_timeout": (1.0, "wall seconds to wait for the command of a step before the timeout policy", (1e-3, 3600.0)),
    "startup_timeout": (60.0, "wall seconds to wait for the first command at all", (0.1, 86400.0)),
    "timeout_policy": ("hold", "'hold': step with the last applied pressure; 'stop': exit with an error", ("hold", "stop")),
    "max_steps": (0, "end the node cleanly after this many steps (0: run until stopped)", (0, 10**9)),
    "republish_period": (0.2, "wall seconds between republications of a state still waiting for its command", (0.01, 60.0)),
    "start_after_subscribers": (0, "publish the first state only once `state` has this many subscribers", (0, 1000)),
    "mesh_every": (10, "publish the deformed mesh every N steps (0: never)", (0, 10**6)),
    "diagnostics_every": (20, "publish diagnostics every N steps", (1, 10**6)),
    "frame_id": ("finger_base", "frame of the tip position and the mesh (x along the finger, y across)", None),
}
LATENCY_WINDOW = 2000
"""Steps whose command latency the diagnostics' median and p99 are computed over."""
LIVE = {"lockstep_timeout", "timeout_policy", "republish_period", "mesh_every", "diagnostics_every", "max_steps"}


class SettingError(Exception):
    """A parameter the node cannot run with; the message names it."""


def _descriptor(name, default, description, bounds):
    d = ParameterDescriptor(name=name, description=description)
    if isinstance(bounds, tuple) and bounds and not isinstance(bounds[0], str):
        lo, hi = bounds
        if isinstance(default, int) and not isinstance(default, bool):
            d.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=0)]
        else:
            d.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)]
    elif isinstance(bounds, tuple):
        d.additional_constraints = "one of: " + ", ".join(bounds)
    return d


class FingerSimNode(Node):
    def __init__(self):
        super().__init__("finger_sim")
        self.claim = None
        self._declare()
        self.key = RunKey.of(self)  # keyed: states, diagnostics and ticks signed; only signed commands taken
        # this machine's second simulator here stops at once; the graph's twin check (_check_graph)
        # sees those on other hosts, once discovery does
        self.claim = Claim(self.context.get_domain_id(), self.resolve_topic_name(ri.STATE),
                           self.get_fully_qualified_name())
        try:
            self.sim = FingerSim(self._finger_config())
        except FingerSimError as exc:  # a mesh the mesher cannot build, a reduced model of another model
            raise SettingError(str(exc)) from None
        cfg = self.sim.model.config
        self.dt_ns = int(round(cfg.solver.dt * 1e9))
        self.created = time.monotonic()
        # who this run is, in every diagnostics message: of two simulators in one namespace the
        # younger stops (see _check_graph); wall clock, as the other may be on another host
        self.run_id = f"{socket.gethostname()} pid {os.getpid()}"
        # in every state's frame (run:<token>): a controller follows a new token as a new simulator,
        # whatever the length of the run it answered before (issue 29)
        self.run_token = secrets.token_hex(8)
        self.started_at = time.time()
        self.side = lockstep.SimulatorSide(self.p, self.dt_ns, self.created, realtime=self.p("mode") == "realtime")
        self.counts = self.side.counts
        self.exit_code = 0
        self.newest_cmd = None  # realtime mode: latest accepted command
        self.step_wall = 0.0
        # wall s from a state's publication to its command, over the last LATENCY_WINDOW steps: a
        # bounded window keeps memory flat and the sort cheap for hours of running (the soak)
        self.latencies = collections.deque(maxlen=LATENCY_WINDOW)
        self.first_command_at = None

        q = ri.CONTROL_WRITER_QOS  # a stranger's content-filtered reader cannot crash these writers (ri)
        self.pub_clock = self.create_publisher(Clock, ri.CLOCK, q)
        self.pub_state = self.create_publisher(ri.JointState, ri.STATE, q)
        self.pub_tip = self.create_publisher(PointStamped, ri.TIP, q)
        self.pub_mesh = self.create_publisher(Marker, ri.MESH, ri.LATEST_QOS)
        self.pub_diag = self.create_publisher(ri.DiagnosticArray, ri.DIAGNOSTICS, ri.LATEST_QOS)
        # keyed: each /clock tick again, signed, for the reference publisher (a Clock has no header)
        self.pub_tick = self.create_publisher(Header, auth.CLOCK_TAG, q) if self.key.keyed else None
        # raw: a command's size is checked and its stamp and value read from its bytes (cdr): a flood
        # of refused commands costs a few microseconds each
        self.cmd_sub = self.create_subscription(FluidPressure, ri.PRESSURE_CMD, self._on_commands, ri.CONTROL_QOS, raw=True,
                                                callback_group=ri.LoopGroup())  # one reused wait set (ri.loop_spin)
        self.create_service(Trigger, ri.RESET, self._on_reset)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        if self.p("mode") == "realtime":
            self.create_timer(cfg.solver.dt, self._realtime_tick)
        else:
            self.create_timer(0.005, self._lockstep_watch)
        self.command_writers: list[str] = []
        self.standing_warning = ""
        """What every diagnostics report says while it lasts: more than one writer of the commands."""
        self.diag_sub = self.create_subscription(ri.DiagnosticArray, ri.DIAGNOSTICS, self._on_diagnostics,
                                                 ri.LATEST_QOS, raw=True)
        self.create_timer(0.5, self._check_graph)
        self.last_refusal, self.reported_refusals, self.reported_strangers = "", 0, 0
        self.create_timer(1.0, self._report_refusals)
        self.key.announce()
        self.get_logger().info(
            f"finger ready: {self.sim.model.description}, {cfg.material.law}, dt {cfg.solver.dt} s, "
            f"p_max {cfg.limits.p_max:g} Pa, mode {self.p('mode')}")

    # ---- parameters --------------------------------------------------------------------
    def p(self, name):
        return self.get_parameter(name).value

    def _declare(self):
        try:
            for name, (default, description, bounds) in NODE_SETTINGS.items():
                self.declare_parameter(name, default, _descriptor(name, default, description, bounds))
            for name, default, description in setting_table():
                bounds = CHOICES.get(name) or RANGES.get(name)
                value = list(default) if isinstance(default, tuple) else default
                self.declare_parameter(name, value, _descriptor(name, default, description, bounds))
        except ParameterException as exc:  # out of range or wrong type in a params file
            raise SettingError(str(exc)) from None
        for name, (default, _, bounds) in NODE_SETTINGS.items():
            if isinstance(bounds, tuple) and bounds and isinstance(bounds[0], str) and self.p(name) not in bounds:
                raise SettingError(f"parameter '{name}' = {self.p(name)!r} must be one of {', '.join(bounds)}")

    def _finger_config(self) -> FingerConfig:
        data: dict = {}
        for name, default, _ in setting_table():
            node = data
            *parents, leaf = name.split(".")
            for part in parents:
                node = node.setdefault(part, {})
            value = self.p(name)
            node[leaf] = list(value) if isinstance(default, tuple) else value
        try:
            return FingerConfig.from_dict(data)
        except FingerSimError as exc:
            raise SettingError(f"parameter {exc}") from None

    def _on_set_parameters(self, params):
        for prm in params:
            if prm.name not in LIVE:
                return SetParametersResult(successful=False,
                                           reason=f"'{prm.name}' shapes the model: restart the node to change it")
            bounds = NODE_SETTINGS[prm.name][2]
            if isinstance(bounds[0], str) and prm.value not in bounds:
                return SetParametersResult(successful=False, reason=f"'{prm.name}' must be one of {', '.join(bounds)}")
        return SetParametersResult(successful=True)

    # ---- loop: the rules are lockstep.SimulatorSide's -------------------------------------
    @property
    def t_ns(self) -> int:
        return self.side.stamp

    @property
    def k(self) -> int:
        return self.side.k

    @property
    def done(self) -> bool:
        return self.side.done

    def _publish_state(self, fresh: bool):
        now = time.monotonic()
        obs = self.sim.observe()
        # the state first: the controller answers it while this node publishes the rest (the
        # reference publisher is a step ahead of /clock, so the reference is already there)
        self.key.publish(self.pub_state, ri.state_msg(self.t_ns, obs.tip_angle, obs.tip_angular_velocity, obs.pressure),
                         auth.RUN_PREFIX + self.run_token)
        self._publish_clock()
        tip = PointStamped()
        tip.header.stamp = ri.time_msg(self.t_ns)
        tip.header.frame_id = self.p("frame_id")
        tip.point = Point(x=float(obs.tip_position[0]), y=float(obs.tip_position[1]), z=0.0)
        self.pub_tip.publish(tip)
        every = self.p("mesh_every")
        if fresh and every and self.k % every == 0:
            self.pub_mesh.publish(self._mesh_marker())
        self.side.published(now, fresh)

    def _publish_clock(self):
        self.pub_clock.publish(Clock(clock=ri.time_msg(self.t_ns)))
        if self.pub_tick is not None:
            self.key.publish(self.pub_tick, Header(stamp=ri.time_msg(self.t_ns)))

    def _on_commands(self, data: bytes):
        """This command, then every other one already queued (ri.take_queued): a flood of stale or
        refused commands must not evict the real one and stall the loop."""
        self._on_command(data)
        for queued in ri.take_queued(self.cmd_sub):
            if self.done:
                return
            self._on_command(queued)

    def _read_command(self, data: bytes) -> tuple[int, float] | None:
        """(stamp, pressure), or None for a command no controller sends (counted and reported)."""
        if not self.key.accepts(self.cmd_sub.topic_name, data):
            return None  # counted by the key, reported with the refusals
        if len(data) <= lockstep.MESSAGE_BYTES_LIMIT:
            try:
                return ri.read_serialized(data, cdr.read_pressure, FluidPressure,
                                          lambda msg: (ri.stamp_ns(msg.header.stamp), msg.fluid_pressure))
            except ValueError as exc:
                problem = str(exc)
        else:
            problem = f"{len(data)} bytes (at most {lockstep.MESSAGE_BYTES_LIMIT})"
        self.counts["refused"] += 1
        self.last_refusal = f"refused pressure command: {problem}; state unchanged"
        return None

    def _on_command(self, data: bytes):
        read = self._read_command(data)
        if read is None:
            return
        action = self.side.on_command(*read, time.monotonic())
        if action.kind == lockstep.REFUSE:  # counted; reported once a second (_report_refusals): a flood costs little
            self.last_refusal = action.message
        elif action.kind == lockstep.LATEST:
            self.newest_cmd = action.pressure
        elif action.kind == lockstep.STEP:
            if math.isfinite(action.latency):
                self.latencies.append(action.latency)
            if self.first_command_at is None:
                self.first_command_at = time.monotonic()
            self._advance(action.pressure)

    def _advance(self, pressure: float):
        t0 = time.perf_counter()
        try:
            r = self.sim.step(pressure)
        except StepFailedError as exc:
            message, values = self.side.step_failed(str(exc))
            self._diagnose(ri.ERROR, message, extra=values)
            self.get_logger().error(message)
            self._publish_state(fresh=True)
            return
        self.step_wall += time.perf_counter() - t0
        self.side.stepped(r.pressure_applied, bool(r.clamped))
        if r.clamped:
            self._diagnose(ri.WARN, f"command {r.pressure_requested:g} Pa clamped to {r.pressure_applied:g} Pa "
                                    f"({r.clamped} limit)")
        if self.k % self.p("diagnostics_every") == 0:
            self._diagnose(ri.OK, "running", r)
        max_steps = self.p("max_steps")
        if max_steps and self.k >= max_steps:
            self._publish_state(fresh=True)
            self._diagnose(ri.OK, f"done after {self.k} steps", r)
            self.side.done = True
            return
        self._publish_state(fresh=True)

    def _lockstep_watch(self):
        action = self.side.watch(time.monotonic(), self.pub_state.get_subscription_count)
        if action.kind == lockstep.CLOCK:
            self._publish_clock()
        elif action.kind in (lockstep.PUBLISH, lockstep.REPUBLISH):
            self._publish_state(fresh=action.kind == lockstep.PUBLISH)
        elif action.kind == lockstep.FAIL:
            self._fail(action.message)
        elif action.kind == lockstep.HOLD:
            self._diagnose(ri.WARN, action.message)
            self.get_logger().warning(action.message)
            self._advance(action.pressure)

    def _realtime_tick(self):
        if self.done:
            return
        self._advance(self.side.last_pressure if self.newest_cmd is None else self.newest_cmd)

    def _fail(self, message):
        if self.key.keyed and self.key.refused and not self.side.started:
            message += (f"; refused {sum(self.key.refused.values())} pressure commands without this run's tag and "
                        f"took none with it: is a node of this run started open (without run_key_file)? Start "
                        f"every node with the run's key, or the whole run open (finger run --open)")
        self._diagnose(ri.ERROR, message)
        self.get_logger().error(message)
        self.exit_code = 1
        self.side.done = True

    def flush(self, timeout: float = 1.0):
        """Wait until the subscribers hold the last messages (they are lost if the process ends first),
        at most ``timeout`` s for all publishers together. A reader acknowledges only on the writer's
        next heartbeat, so the publishers are polled side by side: waited for one after another,
        each of two or three unacknowledged ones took the whole second."""
        from rclpy.duration import Duration

        now = Duration(seconds=0)
        waiting = [p for p in (self.pub_state, self.pub_clock, self.pub_diag, self.pub_tip, self.pub_tick)
                   if p is not None]
        end = time.monotonic() + timeout
        while waiting and time.monotonic() < end:
            waiting = [p for p in waiting if not p.wait_for_all_acked(now)]
            if waiting:
                time.sleep(0.01)

    def _on_reset(self, _request, response):
        self.sim.reset()
        self.side.reset()
        self._publish_state(fresh=True)
        response.success = True
        response.message = f"finger at rest, t = {self.t_ns * 1e-9:.3f} s"
        return response

    # ---- outputs -----------------------------------------------------------------------
    def _check_graph(self):
        """Say so when another simulator of this name publishes this loop's state (a second run in
        the namespace: the younger stops, on the older's diagnostics), and (once per change) when
        more than one node publishes the commands: a second controller, or a bag replayed into
        this namespace, is steering the finger too. A stranger's state publisher is not a twin:
        the controllers refuse what it sends."""
        me = self.get_fully_qualified_name()
        state = self.resolve_topic_name(ri.STATE)
        twins = [i for i in self.get_publishers_info_by_topic(state) if ri.endpoint_node(i) == me]
        if len(twins) > 1 and not self.done:
            self._diagnose(ri.WARN, f"another {me} publishes {state}: one run per namespace, the younger stops")
        infos = self.get_publishers_info_by_topic(self.resolve_topic_name(ri.PRESSURE_CMD))
        writers = sorted(ri.endpoint_node(i) for i in infos)
        if writers != self.command_writers:  # again when discovery has learnt their names
            self.command_writers = writers
            self.standing_warning = ""
            if len(writers) > 1:
                self.standing_warning = (f"{len(writers)} nodes publish {ri.PRESSURE_CMD} ({', '.join(writers)}): "
                                         f"one writer per run")
                self.get_logger().warning(self.standing_warning)
                self._diagnose(ri.WARN, self.standing_warning)

    def _report_refusals(self):
        """Refused commands on /diagnostics and the log at most once a second, with their count."""
        refused = self.counts["refused"]
        if refused != self.reported_refusals:
            self.reported_refusals = refused
            self.get_logger().warning(f"{self.last_refusal} ({refused} refused so far)")
            self._diagnose(ri.WARN, self.last_refusal)
        strangers = sum(self.key.refused.values())
        if strangers != self.reported_strangers:
            self.reported_strangers = strangers
            self.get_logger().warning(f"{self.key.last_refusal} ({strangers} ignored so far)")
            self._diagnose(ri.WARN, self.key.last_refusal)

    def _on_diagnostics(self, data: bytes):
        """Stop if an older simulator of this name runs: its diagnostics carry its run and start.
        Keyed, only the run's own (signed) diagnostics count: a stranger's cannot stop the run."""
        if self.done or not self.key.accepts(self.diag_sub.topic_name, data):
            return
        try:
            msg = deserialize_message(data, ri.DiagnosticArray)
        except RuntimeError:
            return
        me = self.get_fully_qualified_name()
        for status in msg.status:
            if status.name != me:  # every node's diagnostics come here: skip the others' unread
                continue
            values = {kv.key: kv.value for kv in status.values}
            if values.get("run_id", self.run_id) == self.run_id:
                continue
            try:
                theirs = float(values.get("run_started_at", "nan"))
            except ValueError:
                continue
            if (theirs, values["run_id"]) < (self.started_at, self.run_id):
                self._fail(f"{self.resolve_topic_name(ri.STATE)} is already published by another {me} "
                           f"({values['run_id']}, started {self.started_at - theirs:.1f} s before this one): "
                           f"one run per namespace")
                return

    def _diagnose(self, level, message, result=None, extra=None):
        values = dict(step=self.k, sim_time=f"{self.t_ns * 1e-9:.3f}", **self.counts, **self.key.counts(),
                      run_id=self.run_id, run_started_at=f"{self.started_at:.6f}", run_token=self.run_token)
        wall = time.monotonic() - self.created
        values["real_time_factor"] = f"{self.t_ns * 1e-9 / wall:.2f}" if wall > 0 else "0"
        values["step_cpu_ms"] = f"{1e3 * self.step_wall / max(self.k, 1):.3f}"
        if self.latencies:
            lat = sorted(self.latencies)
            values["latency_median_ms"] = f"{1e3 * lat[len(lat) // 2]:.3f}"
            values["latency_p99_ms"] = f"{1e3 * lat[min(len(lat) - 1, int(0.99 * len(lat)))]:.3f}"
            loop = time.monotonic() - self.first_command_at
            values["loop_steps_per_s"] = f"{len(lat) / loop:.1f}" if loop > 0 else "0"
        if result is not None:
            o = result.observation
            values.update(newton_iterations=result.newton_iterations, substeps=result.substeps,
                          rejected_substeps=result.refinements, step_error_rad=f"{result.error:.3g}",
                          min_J=f"{result.min_J:.4f}",
                          pressure=f"{result.pressure_applied:.1f}", contact_force_N=f"{o.contact_force:.4g}",
                          contact_pressure_Pa=f"{o.contact_pressure:.4g}", min_gap_m=f"{o.min_gap:.4g}")
        values.update(extra or {})
        if self.standing_warning:  # every report says so while it lasts (a monitor may join late)
            values["command_writers"] = ", ".join(self.command_writers)
            if level == ri.OK:
                level, message = ri.WARN, f"{message}; {self.standing_warning}"
        self.key.publish(self.pub_diag, ri.diagnostics_msg(self.t_ns, self.get_fully_qualified_name(), level, message,
                                                           values))

    def _mesh_marker(self) -> Marker:
        m = Marker()
        m.header.stamp = ri.time_msg(self.t_ns)
        m.header.frame_id = self.p("frame_id")
        m.ns, m.id, m.type, m.action = "finger", 0, Marker.TRIANGLE_LIST, Marker.ADD
        m.pose.orientation.w = 1.0
        m.scale.x = m.scale.y = m.scale.z = 1.0
        m.color = ColorRGBA(r=0.9, g=0.45, b=0.2, a=1.0)
        x = self.sim.state.x
        m.points = [Point(x=float(x[i, 0]), y=float(x[i, 1]), z=0.0) for i in self.sim.model.mesh.triangles.ravel()]
        return m


def main(args=None) -> int:
    fix_mmap_threshold()  # a step's large numpy temporaries would otherwise fragment the heap
    stop = ri.init_ros(args)
    node = None
    code = 0
    try:
        node = FingerSimNode()
        ri.spin(node, stop, done=lambda: node.done)
        if stop and not node.done:  # say where it stopped: a bag's coverage counts on it
            node._diagnose(ri.OK, f"stopped by signal after {node.k} steps")
        code = node.exit_code
        node.flush()
    except SettingError as exc:
        print(f"finger_sim: bad parameter: {exc}", file=sys.stderr)
        code = 2
    except auth.KeyFileError as exc:
        print(f"finger_sim: {exc}", file=sys.stderr)
        code = 2
    except TopicTaken as exc:
        print(f"finger_sim: {exc}: one run per namespace", file=sys.stderr)
        code = 1
    except ParameterException as exc:  # rclpy's own refusal (use_sim_time:=maybe)
        print(f"finger_sim: {ri.parameter_problem(exc)}", file=sys.stderr)
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            node.destroy_node()
            if node.claim is not None:
                node.claim.release()
        rclpy.try_shutdown()
        stop.finished()
    return code


if __name__ == "__main__":
    sys.exit(main())

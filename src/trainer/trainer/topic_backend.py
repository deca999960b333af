"""The tracking task over topics: `FingerTrackingEnv` driving running ``finger_sim`` nodes.

`TopicBackend` is the backend of envs.py for a simulator node in lockstep in its own process and
namespace (``<ns>/state`` and ``<ns>/tip`` in, ``<ns>/pressure_cmd`` out stamped with the stamp of
the state it answers, ``<ns>/reset`` to start an episode), so that training sees exactly what a
controller node sees. ``dt``, ``p_max`` and the rate limit are read from the node's own
parameters (``<ns>/finger_sim/get_parameters``), never assumed: the simulator is the truth.

`make_topic_vec_env` puts N such environments (N simulator processes, one per namespace) behind
Stable-Baselines3's `VecEnv`: a step sends every simulator its command before it waits for any,
so the N processes step in parallel. `Simulators` starts N nodes with finger_bringup's launcher
for tests and benchmarks.

One rclpy context, node and executor per process serve every backend: its executor is spun in the
caller's thread while it waits (``receive``, ``reset``), which is faster here than a spinning
thread (no GIL hand-over per message) and leaves no thread behind. Backends are therefore used
from one thread. Every wait has a timeout and ends in a one-line error naming the namespace.
"""
from __future__ import annotations

import math
import os
import time
from typing import Callable, Iterable, Sequence

import numpy as np
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import parameter_value_to_python
from rclpy.signals import SignalHandlerOptions

from finger_common import ros_interface as ri
from finger_common.lockstep import REFUSED, limit_pressure, step_failure
from geometry_msgs.msg import PointStamped
from rcl_interfaces.srv import GetParameters
from sensor_msgs.msg import FluidPressure, JointState
from std_srvs.srv import Trigger
from stable_baselines3.common.vec_env import DummyVecEnv

from finger_sim import InvalidCommandError, StepFailedError

from .envs import FingerTrackingEnv, Sample

__all__ = ["TopicBackend", "TopicVecEnv", "make_topic_vec_env", "Simulators", "LockstepError",
           "SIMULATOR_PARAMETERS"]

READ_PARAMETERS = ("mode", "solver.dt", "limits.p_max", "limits.max_rate", "lockstep_timeout", "timeout_policy")
RESEND_AFTER = 0.5
"""Wall seconds without an answer before a command is sent again (a first command can be lost while
discovery completes; the simulator ignores a command for a stamp it has left)."""


class LockstepError(RuntimeError):
    """The simulator stepped with a pressure this backend did not send (another controller drives it,
    or it timed out waiting for the trainer and held the last command)."""


class _RosLink:
    """The process's rclpy context, node and executor, shared by all backends (reference counted).

    A private context keeps the caller's own ``rclpy.init`` untouched, and it installs no signal
    handlers, so Ctrl-C stays a KeyboardInterrupt in a training loop.
    """

    _shared: "_RosLink | None" = None

    def __init__(self):
        self.context = rclpy.Context()
        rclpy.init(args=[], context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node(f"topic_env_{os.getpid()}", context=self.context,
                                      start_parameter_services=False)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.backends: dict[str, TopicBackend] = {}  # simulator node's full name -> its backend
        self.users = 0
        # deep history: a failed step's report must not be pushed out by other simulators' reports
        self.node.create_subscription(ri.DiagnosticArray, ri.DIAGNOSTICS, self._on_diagnostics, ri.CONTROL_QOS)

    @classmethod
    def acquire(cls) -> "_RosLink":
        if cls._shared is None:
            cls._shared = cls()
        cls._shared.users += 1
        return cls._shared

    def release(self) -> None:
        self.users -= 1
        if self.users <= 0 and _RosLink._shared is self:
            _RosLink._shared = None
            self.executor.shutdown(timeout_sec=1.0)
            self.node.destroy_node()
            rclpy.try_shutdown(context=self.context)

    def spin_until(self, done: Callable[[], bool], timeout: float, tick: Callable[[], None] | None = None) -> bool:
        """Process incoming messages until ``done()`` or ``timeout`` wall seconds; ``tick`` runs between."""
        end = time.monotonic() + timeout
        while not done():
            left = end - time.monotonic()
            if left <= 0.0:
                return False
            self.executor.spin_once(timeout_sec=min(left, 0.05))
            if tick is not None:
                tick()
        return True

    def _on_diagnostics(self, msg):
        stamp = ri.stamp_ns(msg.header.stamp)
        for status in msg.status:
            backend = self.backends.get(status.name)
            if backend is not None:
                backend._on_diagnostic(stamp, status)


class TopicBackend:
    """The backend of `FingerTrackingEnv` for a running ``finger_sim`` node in lockstep in ``namespace``.

    It connects at construction (waiting at most ``timeout`` wall seconds for the node's parameter
    service, its reset service and its first state) and reads ``dt``, ``p_max`` and the rate limit
    from the node's parameters. ``reset()`` calls the node's ``reset`` service (the rest state
    comes at the next stamp; simulated time never goes back). ``send``/``receive`` make one
    lockstep step: the command carries the stamp of the state it answers, and the answer is the
    state (with its tip) one ``dt`` later; republished waiting states are keyed by stamp, so never
    counted twice. A step the node refuses raises `StepFailedError` with its message; an answer
    with a pressure other than the one sent raises `LockstepError`; no answer within ``timeout``
    raises `TimeoutError`, and a node that left the graph meanwhile `ConnectionError`. The node
    should run with a ``lockstep_timeout`` longer than the agent ever thinks between two steps
    (see `SIMULATOR_PARAMETERS`). ``connect=False`` defers the waiting to `connect` (see `many`);
    ``dt`` and ``p_max`` exist once connected.
    """

    def __init__(self, namespace: str = "/finger", *, node_name: str = "finger_sim", timeout: float = 10.0,
                 connect: bool = True):
        if not timeout > 0:
            raise ValueError(f"timeout must be > 0 s, got {timeout!r}")
        self.namespace = "/" + namespace.strip("/") if namespace.strip("/") else ""
        self.node_fqn = f"{self.namespace}/{node_name}"
        self.timeout = float(timeout)
        self.diagnostics: dict[str, str] = {}
        """The values of the simulator's latest diagnostics (step_cpu_ms, latency_median_ms, ...)."""
        self._states: dict[int, tuple[float, float]] = {}  # stamp -> (tip angle, applied pressure)
        self._tips: dict[int, tuple[float, float]] = {}  # stamp -> tip position
        self._failures: dict[int, str] = {}  # stamp -> the simulator's report of a step it refused
        self._newest = -1  # newest stamp seen
        self._stamp: int | None = None  # stamp of the state the finger is in (the next command answers it)
        self._applied = 0.0  # pressure applied in that state
        self._sent: float | None = None  # command awaiting its answer
        self._sent_at = 0.0
        self._connected = False
        self._link = _RosLink.acquire()
        self._closed = False
        try:
            self._open()
            if connect:
                self.connect()
        except BaseException:
            self.close()
            raise

    def __repr__(self):
        return f"TopicBackend({self.namespace or '/'!r})"

    # ---- connection --------------------------------------------------------------------
    def _open(self):
        """Create the endpoints; discovery starts now (`connect` waits for it)."""
        node, ns = self._link.node, self.namespace
        if self.node_fqn in self._link.backends:
            raise ValueError(f"a TopicBackend already drives {self.node_fqn} in this process")
        self._link.backends[self.node_fqn] = self
        self._endpoints = [
            node.create_subscription(JointState, f"{ns}/{ri.STATE}", self._on_state, ri.CONTROL_QOS),
            node.create_subscription(PointStamped, f"{ns}/{ri.TIP}", self._on_tip, ri.CONTROL_QOS),
        ]
        self._pub = node.create_publisher(FluidPressure, f"{ns}/{ri.PRESSURE_CMD}", ri.CONTROL_WRITER_QOS)
        self._reset_client = node.create_client(Trigger, f"{ns}/{ri.RESET}")
        self._params_client = node.create_client(GetParameters, f"{self.node_fqn}/get_parameters")

    def connect(self) -> None:
        """Wait for the simulator (its services, its first state) and read its settings."""
        if self._connected:
            return
        link, t = self._link, self.timeout
        if not link.spin_until(self._params_client.service_is_ready, t):
            raise TimeoutError(f"no finger_sim answering in {self.namespace or '/'} within {t:g} s "
                               f"(no service {self.node_fqn}/get_parameters): is it running?")
        values = self._call(self._params_client, GetParameters.Request(names=list(READ_PARAMETERS)),
                            "its parameters").values
        settings = dict(zip(READ_PARAMETERS, (parameter_value_to_python(v) for v in values)))
        if settings["mode"] != "lockstep":
            raise ValueError(f"finger_sim in {self.namespace} runs in mode {settings['mode']!r}: "
                             "the topic backend needs mode 'lockstep'")
        self.dt, self.p_max, self.max_rate = (float(settings[k]) for k in ("solver.dt", "limits.p_max",
                                                                            "limits.max_rate"))
        self.dt_ns = int(round(self.dt * 1e9))  # as the node stamps its states
        self.settings = settings
        if not link.spin_until(self._reset_client.service_is_ready, t):
            raise TimeoutError(f"finger_sim in {self.namespace} offers no {ri.RESET} service within {t:g} s")
        if not link.spin_until(lambda: self._newest >= 0 and self._pub.get_subscription_count() > 0, t):
            missing = "state" if self._newest < 0 else f"subscriber on {ri.PRESSURE_CMD}"
            raise TimeoutError(f"finger_sim in {self.namespace} shows no {missing} within {t:g} s "
                               "(is it waiting for start_after_subscribers, or already done?)")
        self._connected = True

    @classmethod
    def many(cls, namespaces: Iterable[str], **kwargs) -> list["TopicBackend"]:
        """One backend per namespace, discovering all at once (not N discoveries one after another)."""
        backends: list[TopicBackend] = []
        try:
            for ns in namespaces:
                backends.append(cls(ns, connect=False, **kwargs))
            for b in backends:
                b.connect()
        except BaseException:
            for b in backends:
                b.close()
            raise
        return backends

    def _call(self, client, request, what: str):
        future = client.call_async(request)
        if not self._link.spin_until(future.done, self.timeout):
            client.remove_pending_request(future)
            raise TimeoutError(f"finger_sim in {self.namespace} did not send {what} within {self.timeout:g} s")
        return future.result()

    # ---- the backend interface ---------------------------------------------------------
    def reset(self) -> Sample:
        self._require_connected()
        if self._sent is not None:  # a command in flight could step the finger after its reset
            try:
                self.receive()
            except StepFailedError:
                pass
        before = self._newest
        response = self._call(self._reset_client, Trigger.Request(), "the answer to reset")
        if not response.success:
            raise RuntimeError(f"finger_sim in {self.namespace} refused to reset: {response.message}")
        # the rest state was published before the answer, with the next stamp: the first newer one
        def rest_stamp():
            newer = [s for s in self._states if s > before and s in self._tips]
            return min(newer) if newer else None

        if not self._link.spin_until(lambda: rest_stamp() is not None, self.timeout):
            raise TimeoutError(f"finger_sim in {self.namespace} sent no rest state within {self.timeout:g} s "
                               "after its reset")
        self._sent = None
        return self._arrive(rest_stamp())

    def send(self, pressure: float) -> None:
        self._require_connected()
        if self._sent is not None:
            raise RuntimeError(f"{self!r}: send() twice without receive()")
        p = float(pressure)
        if self._limit(p)[1] == REFUSED:  # as the simulator core: refused, state unchanged
            raise InvalidCommandError(f"pressure command is {p}: refused, state unchanged")
        p = max(p, 0.0)  # the node refuses a negative command; the core clamps it to 0 (same step)
        self._failures.pop(self._stamp, None)
        self._sent, self._sent_at = p, time.monotonic()
        self._pub.publish(ri.pressure_msg(self._stamp, p))

    def receive(self) -> Sample:
        if self._sent is None:
            raise RuntimeError(f"{self!r}: receive() without send()")
        asked, answer = self._stamp, self._stamp + self.dt_ns
        if not self._link.spin_until(lambda: self._answered(asked, answer), self.timeout, self._resend):
            self._sent = None
            raise TimeoutError(f"no answer from finger_sim in {self.namespace} within {self.timeout:g} s to the "
                               f"command for t = {asked * 1e-9:.3f} s: is it running?")
        sent, self._sent = self._sent, None
        failure = self._failures.pop(asked, None)
        if failure is not None and not (answer in self._states and answer in self._tips):
            raise StepFailedError(f"finger_sim in {self.namespace}: {failure}", None, sent)
        expected = self._limit(sent)[0]
        got = self._states[answer][1]
        if got != expected:
            self._arrive(max(s for s in self._states if s in self._tips))  # the next command answers the newest
            raise LockstepError(
                f"finger_sim in {self.namespace} stepped from t = {asked * 1e-9:.3f} s with "
                f"{got:g} Pa, not the {expected:g} Pa sent: another controller drives it, "
                f"or it gave up waiting (lockstep_timeout {self.settings['lockstep_timeout']:g} s, "
                f"policy {self.settings['timeout_policy']})")
        return self._arrive(answer)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        link = self._link
        if link.backends.get(self.node_fqn) is self:
            del link.backends[self.node_fqn]
        node = link.node
        for sub in getattr(self, "_endpoints", ()):
            node.destroy_subscription(sub)
        for name, destroy in (("_pub", node.destroy_publisher), ("_reset_client", node.destroy_client),
                              ("_params_client", node.destroy_client)):
            if hasattr(self, name):
                destroy(getattr(self, name))
        link.release()

    # ---- pieces ------------------------------------------------------------------------
    def _require_connected(self):
        if self._closed:
            raise RuntimeError(f"{self!r} is closed")
        if not self._connected:
            self.connect()

    def _answered(self, asked: int, answer: int) -> bool:
        return (answer in self._states and answer in self._tips) or asked in self._failures

    def _resend(self):
        if self._sent is not None and time.monotonic() - self._sent_at > RESEND_AFTER:
            if self._pub.get_subscription_count() == 0:  # a node that ended left the graph
                self._sent = None
                raise ConnectionError(f"finger_sim in {self.namespace} is gone (nobody subscribes "
                                      f"{self.namespace}/{ri.PRESSURE_CMD}): did it exit?")
            self._sent_at = time.monotonic()
            self._pub.publish(ri.pressure_msg(self._stamp, self._sent))

    def _limit(self, command: float) -> tuple[float, str]:
        """(pressure the node applies for ``command``, verdict): the function FingerModel.limit is."""
        return limit_pressure(command, self._applied, self.p_max, self.max_rate, self.dt)

    def _arrive(self, stamp: int) -> Sample:
        """The finger is now in the state stamped ``stamp``: forget everything older."""
        angle, self._applied = self._states[stamp]
        tip = self._tips[stamp]
        self._stamp = stamp
        for store in (self._states, self._tips, self._failures):
            for old in [s for s in store if s < stamp]:
                del store[old]
        return Sample(angle, tip)

    def _on_state(self, msg: JointState):
        try:
            stamp, angle = ri.read_state(msg)
        except ValueError:
            return
        if self._stamp is not None and stamp < self._stamp:
            return  # a late copy of a state already left
        self._states[stamp] = (angle, float(msg.effort[0]) if msg.effort else math.nan)
        self._newest = max(self._newest, stamp)

    def _on_tip(self, msg: PointStamped):
        stamp = ri.stamp_ns(msg.header.stamp)
        if self._stamp is None or stamp >= self._stamp:
            self._tips[stamp] = (float(msg.point.x), float(msg.point.y))

    def _on_diagnostic(self, stamp: int, status):
        self.diagnostics = {kv.key: kv.value for kv in status.values}
        failure = step_failure(self.diagnostics)
        if failure is not None:
            self._failures[stamp] = failure


# ---- vectorised ------------------------------------------------------------------------
class TopicVecEnv(DummyVecEnv):
    """SB3's `DummyVecEnv` with the step split in two: every simulator gets its command before any
    answer is awaited, so N simulator processes step at the same time. Auto-reset as SB3 does:
    on done, ``info["terminal_observation"]`` holds the last observation and the env is reset.
    The environments must be bare `FingerTrackingEnv`s (wrap the VecEnv, e.g. in VecMonitor)."""

    def __init__(self, envs: Sequence[FingerTrackingEnv]):
        super().__init__([lambda env=env: env for env in envs])

    def step_wait(self):
        for env, action in zip(self.envs, self.actions):
            env.send_action(action)
        for i, env in enumerate(self.envs):
            obs, reward, terminated, truncated, info = env.finish_step(env.backend.receive)
            self.buf_rews[i], self.buf_infos[i] = reward, info
            self.buf_dones[i] = terminated or truncated
            self.buf_infos[i]["TimeLimit.truncated"] = truncated and not terminated
            if self.buf_dones[i]:
                self.buf_infos[i]["terminal_observation"] = obs
                obs, self.reset_infos[i] = env.reset()
            self._save_obs(i, obs)
        return self._obs_from_buf(), np.copy(self.buf_rews), np.copy(self.buf_dones), [dict(x) for x in self.buf_infos]


def make_topic_vec_env(namespaces: Sequence[str], *, timeout: float = 10.0, node_name: str = "finger_sim",
                       **env_kwargs) -> TopicVecEnv:
    """A `TopicVecEnv` over the running simulators in ``namespaces``; ``env_kwargs`` go to every
    `FingerTrackingEnv` (observation, action, episode_steps, ...)."""
    backends = TopicBackend.many(namespaces, timeout=timeout, node_name=node_name)
    try:
        return TopicVecEnv([FingerTrackingEnv(backend=b, **env_kwargs) for b in backends])
    except BaseException:
        for b in backends:
            b.close()
        raise


# ---- simulator processes for tests and benchmarks --------------------------------------
SIMULATOR_PARAMETERS = {
    "mode": "lockstep",
    "mesh_every": 0,  # nobody draws the mesh while training: it costs a list of points per message
    "diagnostics_every": 1000,  # each report sorts the latency history
    "lockstep_timeout": 3600.0,  # the agent may think long between steps (gradient updates)...
    "startup_timeout": 3600.0,
    "timeout_policy": "stop",  # ...and the node never steps on its own
}
"""What `Simulators` starts finger_sim nodes with (any setting may be overridden)."""


class Simulators:
    """N ``finger_sim`` processes, one per namespace, started and stopped with finger_bringup's launcher.

        with Simulators(["/finger_0", "/finger_1"], {**LINEAR, "mesh_nodes": 150}) as sims:  # finger_sim.config.LINEAR
            env = make_topic_vec_env(sims.namespaces, episode_steps=40)
    """

    def __init__(self, namespaces: Sequence[str], parameters: dict | None = None, output=None):
        from finger_common.paths import child_env
        from finger_common.launcher import Launcher
        from finger_common.run_spec import parse_run_spec

        self.namespaces = list(namespaces)
        params = {**SIMULATOR_PARAMETERS, **(parameters or {})}
        self.launchers = []
        for i, ns in enumerate(self.namespaces):
            spec = parse_run_spec(dict(run=dict(name=f"sim{i}", namespace=ns),
                                       nodes=[dict(name="finger_sim", package="finger_sim", executable="finger_sim",
                                                   parameters=[params])]), ".", source=f"simulator in {ns}")
            self.launchers.append(Launcher(spec, env=child_env(), output=output))

    def start(self) -> "Simulators":
        try:
            for launcher in self.launchers:
                launcher.start()
        except BaseException:
            self.stop()
            raise
        return self

    def check(self) -> None:
        """Raise if a simulator has exited, with its last output."""
        for ns, launcher in zip(self.namespaces, self.launchers):
            code = launcher.returncodes.get("finger_sim")
            if code is not None:
                raise RuntimeError(f"finger_sim in {ns} exited with code {code}: "
                                   + " | ".join(launcher.tail("finger_sim")[-3:]))

    def stop(self) -> None:
        for launcher in self.launchers:
            launcher.stop()

    def __enter__(self) -> "Simulators":
        return self.start()

    def __exit__(self, *exc) -> bool:
        self.stop()
        return False

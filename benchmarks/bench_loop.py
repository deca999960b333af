"""Closed loop in lockstep over DDS: simulator, reference publisher and PI as separate processes.

    .venv/bin/python benchmarks/bench_loop.py [--steps 2000] [--plant linear] [--keyed]

Prints control steps per wall-clock second and the round-trip latency from the state's
publication to the arrival of the command that answers it (median, p99), as the simulator
measures them, the simulator's own CPU time per step, and the loop's overhead: the loop period
less that step time, what DDS and the nodes add. Run after scripts/bootstrap.sh (the nodes are
the installed ones); `--plant linear` makes the step small, so the overhead dominates.
``BENCH_LOG=FILE`` appends the nodes' output to FILE (here and in the benchmarks built on
`run_loop`), to see why a node died.
"""
import argparse
import os
import platform
import time

os.environ.setdefault("ROS_DOMAIN_ID", str(100 + os.getpid() % 100))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"

import rclpy  # noqa: E402
from rclpy.signals import SignalHandlerOptions  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402

from finger_common import ros_interface as ri  # noqa: E402
from finger_common.paths import child_env, config_dir  # noqa: E402
from finger_common.launcher import Launcher  # noqa: E402
from finger_common.run_spec import load_run_spec  # noqa: E402


def loop_spec(plant: str = "physical", steps: int = 2000, mesh_every: int = 0, name: str = "bench_loop"):
    """The shipped PI run (config/run_pi.yaml) for ``steps`` lockstep steps, without a recorder."""
    spec = load_run_spec(config_dir() / "run_pi.yaml").with_overrides(name=name)
    spec = spec.with_parameters("finger_sim", {"max_steps": steps, "mesh_every": mesh_every,
                                               "diagnostics_every": 10**6, "start_after_subscribers": 2})
    if plant == "linear":
        from finger_sim.config import LINEAR

        spec = spec.with_parameters("finger_sim", LINEAR)
    return spec.with_parameters("reference_publisher", {"trajectory": "{kind: sine, duration: 1000}"})


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process so far [s], from /proc."""
    fields = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def machine_busy_seconds() -> float:
    """Busy CPU time of the whole machine so far [s], summed over its cores, from /proc/stat."""
    ticks = [int(x) for x in open("/proc/stat").readline().split()[1:]]
    return (sum(ticks) - ticks[3] - ticks[4]) / os.sysconf("SC_CLK_TCK")  # less idle and iowait


class CpuMeter:
    """Where the CPU went during a run: each named process's CPU time and the machine's busy time,
    sampled from /proc (the simulator exits at the run's end, so its last sample is its figure).
    ``cores()`` gives each as cores used over the run's wall time."""

    def __init__(self, pids: dict[str, int]):
        self.pids = dict(pids)
        self.restart()

    def restart(self) -> None:
        """Count from now (the loop's first state: not the nodes' start-up)."""
        self.first = {name: self._read(pid) for name, pid in self.pids.items()}
        self.last = dict(self.first)
        self.machine0, self.machine = machine_busy_seconds(), None
        self.t0, self.t = time.monotonic(), None
        self.next_sample = 0.0

    @staticmethod
    def _read(pid: int):
        try:
            return cpu_seconds(pid)
        except (OSError, IndexError, ValueError):  # gone
            return None

    def sample(self, every: float = 0.25) -> None:
        now = time.monotonic()
        if now < self.next_sample:
            return
        self.next_sample = now + every
        for name, pid in self.pids.items():
            value = self._read(pid)
            if value is not None:
                self.last[name] = value
        self.machine, self.t = machine_busy_seconds(), now

    def cores(self) -> dict[str, float]:
        """{name: cores}, with ``machine`` the whole machine's busy cores."""
        wall = self.t - self.t0
        out = {name: (self.last[name] - self.first[name]) / wall for name in self.pids
               if self.first[name] is not None and self.last[name] is not None}
        out["machine"] = (self.machine - self.machine0) / wall
        return out


def run_loop(spec, on_state=lambda msg: None, timeout: float = 600.0, raw: bool = False,
             watch: dict[str, int] | None = None, cpu: dict | None = None) -> dict:
    """Run ``spec`` to its end; the simulator's final diagnostics values. ``on_state`` gets every
    state (the listener is the state's second subscriber, as a recorder would be; it returns False
    for one that is not the loop's), as its bytes if
    ``raw`` (a listener under a flood: rclpy's message objects took it 0.65 core at 6 000 a second).
    ``cpu``, if given, is filled with `CpuMeter.cores` of the nodes, this process (``probe``) and
    the processes in ``watch`` ({name: pid}) over the loop."""
    from rclpy.executors import SingleThreadedExecutor

    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)  # Ctrl-C: a KeyboardInterrupt, the finally stops the nodes
    node = rclpy.create_node("bench_probe", namespace=spec.namespace)
    executor = SingleThreadedExecutor(context=node.context)  # one for the run: rclpy.spin_once builds one per call
    executor.add_node(node)
    final, meter = {}, None
    started = False

    def on_diag(msg):
        for s in msg.status:
            if s.message.startswith("done"):
                final.update({kv.key: kv.value for kv in s.values})

    def on_one(msg):
        nonlocal started
        if on_state(msg) is not False and not started:  # the loop's first state: the CPU counts from here
            started = True
            meter.restart()

    def on_states(msg):
        on_one(msg)
        for queued in ri.take_queued(states):
            on_one(queued)

    node.create_subscription(DiagnosticArray, ri.DIAGNOSTICS, on_diag, ri.LATEST_QOS)
    # served as the loop's nodes serve theirs (ri.loop_spin): a listener is a subscriber like them
    states = node.create_subscription(ri.JointState, ri.STATE, on_states, ri.CONTROL_QOS, raw=raw,
                                      callback_group=ri.LoopGroup())
    launcher = Launcher(spec, env=child_env(), output=open(os.environ.get("BENCH_LOG", os.devnull), "a")).start()
    meter = CpuMeter({**{name: p.pid for name, p in launcher.processes.items()}, "probe": os.getpid(), **(watch or {})})
    t0 = time.monotonic()

    def keep_going() -> bool:
        meter.sample()
        return launcher.processes["finger_sim"].poll() is None and time.monotonic() - t0 < timeout

    try:
        ri.loop_spin(node, executor, keep_going, 0.05)
        if cpu is not None:
            cpu.update(meter.cores())
        end = time.monotonic() + 2.0
        while not final and time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
    finally:
        code = launcher.processes["finger_sim"].poll()
        launcher.stop()
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown()
    if not final:
        ended = "still running" if code is None else f"exit code {code}"
        raise SystemExit(f"no final diagnostics from finger_sim ({ended}, {time.monotonic() - t0:.1f} s after the start)")
    return final


SIGNED_PER_STEP = 4
"""Messages a keyed loop signs a step: the state, the tick (clock_tag), the command and one
reference (the publisher sends each stamp's once, a step ahead); and checks: the controller the
state and the reference, the simulator the command, the reference publisher the tick."""
CHECKED_PER_STEP = 4


def signing_cost(n: int = 20000) -> tuple[float, float]:
    """(sign, verify) [us per message] of a state: what a keyed node spends on a publication before
    rclpy's (the serialization in Python and the tag's HMAC; counted whole, though rclpy's publish
    of the message itself would have serialized it too) and on a read (the check)."""
    import timeit

    from rclpy.serialization import serialize_message

    from finger_common import auth

    key = bytes(range(32))
    m = ri.state_msg(50_000_000, 0.3, 0.1, 5e3)
    m.header.frame_id = auth.run_frame("0123456789abcdef", signed=True)
    data = serialize_message(m)
    signed = auth.sign(key, "/finger/state", data)
    sign = timeit.timeit(lambda: auth.sign(key, "/finger/state", serialize_message(m)), number=n) / n
    verify = timeit.timeit(lambda: auth.verify(key, "/finger/state", signed), number=n) / n
    return sign * 1e6, verify * 1e6


def keyed(spec, folder):
    """The spec with a run key for every node, as `finger run` gives one (finger_bringup.runs)."""
    from finger_common import auth

    path = auth.new_key_file(folder)
    for node in spec.node_names:
        spec = spec.with_parameters(node, {auth.KEY_PARAMETER: str(path)})
    return spec


def machine() -> str:
    return f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores"


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--mesh-every", type=int, default=0, help="publish the mesh every N steps (0: never)")
    ap.add_argument("--plant", choices=("physical", "linear"), default="physical")
    ap.add_argument("--keyed", action="store_true", help="the run's key for every node, as finger run gives it: "
                                                          "states, ticks, references and commands signed and checked")
    args = ap.parse_args()
    import tempfile

    with tempfile.TemporaryDirectory() as folder:
        spec = loop_spec(args.plant, args.steps, args.mesh_every)
        final = run_loop(keyed(spec, folder) if args.keyed else spec)
    executor = ri.executor_choice()
    print(f"closed loop, lockstep over DDS (rmw_fastrtps_cpp, loopback), {args.plant} plant, {final['step']} steps, "
          f"{executor} executor ({ri.EXECUTOR_VARIABLE}), {machine()}\n")
    overhead = 1e3 / float(final["loop_steps_per_s"]) - float(final["step_cpu_ms"])
    print("| control steps / s (wall) | latency median [ms] | latency p99 [ms] | simulator CPU per step [ms] "
          "| loop overhead per step [ms] |")
    print("|---:|---:|---:|---:|---:|")
    print(f"| {final['loop_steps_per_s']} | {final['latency_median_ms']} | {final['latency_p99_ms']} | "
          f"{final['step_cpu_ms']} | {overhead:.2f} |")
    sign, verify = signing_cost()
    period = 1e3 / float(final["loop_steps_per_s"])
    per_step = (SIGNED_PER_STEP * sign + CHECKED_PER_STEP * verify) * 1e-3
    print(f"\nsigning (finger_common.auth, timeit): {sign:.1f} us to sign and {verify:.1f} us to check a state; "
          f"{SIGNED_PER_STEP} signed and {CHECKED_PER_STEP} checked a step: {per_step:.3f} ms, "
          f"{100 * per_step / period:.1f} % of this loop's period ({period:.2f} ms){' (keyed run)' if args.keyed else ''}")


if __name__ == "__main__":
    main()

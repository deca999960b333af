"""The lockstep loop under attack: its rate and its result while a stranger floods it.

    .venv/bin/python benchmarks/bench_attack.py [--steps 1000] [--rate 18000] [--plant linear]

Runs the shipped PI loop (bench_loop.py's) calm, then with an attacker process in its namespace
publishing ``--rate`` messages a second for the whole run, then calm again (the spread):

- ``commands``: pressure commands stamped in the past and the far future, NaN, inf, -1000 Pa and
  1e30 Pa (issue 15's flood was 179 000 in 10 s);
- ``inputs``: NaN and 1e300 rad references, NaN and inf states at the loop's next stamp, a
  /clock and a state 50 000 s ahead (what the controllers refuse);
- ``decoy``: the ``inputs`` flood published to topics no node of the loop hears: what the
  attacker's own CPU costs the loop on this machine, apart from the loop's handling of the flood;
- ``clock``, ``state``, ``reference``: one part of ``inputs`` alone (fake ticks 50 000 s ahead;
  NaN and inf states; NaN and 1e300 rad references), to see which part costs the loop what.

``--controller-wall-time`` runs the PI with ``use_sim_time: false`` (not how the stack runs it):
what rclpy's TimeSource, which wakes every ``use_sim_time`` node at each /clock message, costs.

Prints the loop's control steps per wall second, the loss against the first calm run, and
whether every state the listener heard is the calm run's to the bit (under a flood of states the
listener itself can miss some: it is a subscriber like any other), and where the CPU went over
the loop: the machine's busy cores and each process's (the simulator, the PI, the reference
publisher, this probe, the attacker), from /proc. A loop that needs about a core in sequence on a
machine whose cores the flood's senders and readers fill loses rate to the CPU it cannot get.
"""
import argparse
import math
import subprocess
import sys
import time

from bench_loop import loop_spec, machine, run_loop

import rclpy  # noqa: E402 (bench_loop has set the DDS domain)
from rclpy._rclpy_pybind11 import RCLError  # noqa: E402
from rclpy.executors import ExternalShutdownException  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import FluidPressure, JointState  # noqa: E402
from trajectory_msgs.msg import JointTrajectory  # noqa: E402

from finger_common import cdr  # noqa: E402
from finger_common import ros_interface as ri  # noqa: E402

DT = 50_000_000
FUTURE = 50_000 * 1_000_000_000


def volley(kind: str, pubs: dict, next_stamp: int) -> int:
    """One round of hostile messages at the loop's next stamp; returns how many were sent. (A valid
    pressure at the stamp the simulator waits for would be a command like the controller's; no node
    can tell them apart, and the simulator reports the second writer.)"""
    if kind == "commands":
        past = next_stamp - 2 * DT if next_stamp >= 2 * DT else next_stamp + 2000 * DT
        cmd = pubs["cmd"]
        for stamp, value in ((past, 1000.0), (next_stamp + 1000 * DT, 1000.0), (next_stamp, math.nan),
                             (next_stamp - DT, math.inf), (next_stamp - DT, -1000.0), (next_stamp + FUTURE, 1e30)):
            cmd.publish(ri.pressure_msg(stamp, value))
        return 6
    if kind == "clock":
        for _ in range(6):
            pubs["clock"].publish(Clock(clock=ri.time_msg(next_stamp + FUTURE)))
        return 6
    if kind == "state":
        for value in (math.nan, math.inf) * 3:
            pubs["state"].publish(ri.state_msg(next_stamp, value, 0.0, 0.0))
        return 6
    if kind == "reference":
        for value in (math.nan, 1e300) * 3:
            pubs["ref"].publish(ri.reference_msg(next_stamp, 0.05, [value, 0.3]))
        return 6
    pubs["ref"].publish(ri.reference_msg(next_stamp, 0.05, [math.nan, 0.3]))
    pubs["ref"].publish(ri.reference_msg(next_stamp, 0.05, [1e300, 0.3]))
    pubs["state"].publish(ri.state_msg(next_stamp, math.nan, 0.0, 0.0))
    pubs["state"].publish(ri.state_msg(next_stamp, math.inf, 0.0, 0.0))
    pubs["clock"].publish(Clock(clock=ri.time_msg(next_stamp + FUTURE)))
    pubs["state"].publish(ri.state_msg(next_stamp + FUTURE, 0.5, 0.0, 0.0))
    return 6


def attacker(kind: str, namespace: str, rate: float) -> None:
    """The attacking process: paced to ``rate`` messages a second until killed."""
    from rclpy.signals import SignalHandlerOptions

    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("attacker", namespace=namespace)
    to = "/bench_decoy/" if kind == "decoy" else ""  # topics nobody of the loop hears
    pubs = dict(cmd=node.create_publisher(FluidPressure, to + ri.PRESSURE_CMD, ri.CONTROL_QOS),
                ref=node.create_publisher(JointTrajectory, to + ri.REFERENCE, ri.CONTROL_QOS),
                state=node.create_publisher(JointState, to + ri.STATE, ri.CONTROL_QOS),
                clock=node.create_publisher(Clock, "/bench_decoy" + ri.CLOCK if to else ri.CLOCK, ri.CONTROL_QOS))
    kind = "inputs" if kind == "decoy" else kind
    latest = [0]

    def on_state(msg):  # the loop's states; its own (NaN, inf, far ahead) would run its stamps away
        stamp = ri.stamp_ns(msg.header.stamp)
        if stamp < FUTURE and all(math.isfinite(x) for x in msg.position):
            latest[0] = max(latest[0], stamp)

    for topic in {ri.STATE, to + ri.STATE}:  # the decoy hears its own flood too: the same CPU
        node.create_subscription(JointState, topic, on_state, ri.CONTROL_QOS)
    sent, t0 = 0, time.monotonic()
    try:
        while rclpy.ok():
            rclpy.spin_once(node, timeout_sec=0)
            due = rate * (time.monotonic() - t0)
            while sent < due:
                sent += volley(kind, pubs, latest[0] + DT)
            time.sleep(0.001)
    except (KeyboardInterrupt, ExternalShutdownException, RCLError, RuntimeError):  # the bench's SIGINT (mid-take)
        pass
    print(f"sent {sent} in {time.monotonic() - t0:.1f} s, {time.process_time():.1f} s of CPU", flush=True)


def attacked_run(spec, kind: str | None, rate: float):
    """(final diagnostics, {stamp: tip angle}, the attacker's report, the CPU cores each process and
    the machine used over the loop: bench_loop.CpuMeter) of one run."""
    states, cpu = {}, {}
    proc = None

    def on_state(data) -> bool:  # the loop's states, not the attacker's (NaN, inf, far ahead), read as the controllers do
        try:
            stamp, theta = cdr.read_state(data)
        except (ValueError, TypeError):  # TypeError: not little-endian CDR (None)
            return False
        if not (math.isfinite(theta) and stamp < FUTURE):
            return False
        states.setdefault(stamp, theta)
        return True

    if kind:
        proc = subprocess.Popen([sys.executable, __file__, "--attacker", kind, "--namespace", spec.namespace,
                                 "--rate", str(rate)], stdout=subprocess.PIPE, text=True)
        time.sleep(2.0)  # the attacker is up and matched before the loop starts
        # it hears the loop's states too: the simulator starts once the PI, the probe and it are
        # matched (with 2, a probe matched late missed the loop's first states: "11 / 11 heard")
        spec = spec.with_parameters("finger_sim", {"start_after_subscribers": 3})
    try:
        final = run_loop(spec, on_state=on_state, raw=True, watch={"attacker": proc.pid} if proc else None, cpu=cpu)
    finally:
        report = ""
        if proc:
            proc.send_signal(2)
            report = proc.communicate(timeout=30)[0].strip() or f"died (exit code {proc.returncode})"
    return final, states, report, cpu


def cpu_cell(cpu: dict) -> str:
    """``machine: sim + controller + reference + probe + attacker`` in cores (of os.cpu_count())."""
    parts = [f"{cpu.get(name, 0.0):.2f}" for name in ("finger_sim", "pi_controller", "reference_publisher", "probe")]
    attacker = f" + {cpu['attacker']:.2f}" if "attacker" in cpu else ""
    return f"{cpu['machine']:.2f}: {' + '.join(parts)}{attacker}"


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=1000)
    ap.add_argument("--rate", type=float, default=18_000.0, help="hostile messages per second")
    ap.add_argument("--plant", choices=("physical", "linear"), default="linear")
    ap.add_argument("--kinds", default="commands,inputs,decoy", help="attacks to run, comma-separated")
    ap.add_argument("--lockstep-timeout", type=float, default=None,
                    help="finger_sim's lockstep_timeout [s] (default the shipped 1 s, then it holds the pressure: "
                         "a loop starved of CPU makes another run; a long one keeps it the same run, slower)")
    ap.add_argument("--controller-wall-time", action="store_true",
                    help="run the PI with use_sim_time false: what the TimeSource's wake-ups cost under fake clocks")
    ap.add_argument("--attacker", help=argparse.SUPPRESS)
    ap.add_argument("--namespace", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.attacker:
        return attacker(args.attacker, args.namespace, args.rate)
    spec = loop_spec(args.plant, args.steps, name="bench_attack")
    if args.lockstep_timeout is not None:
        spec = spec.with_parameters("finger_sim", {"lockstep_timeout": args.lockstep_timeout})
    if args.controller_wall_time:
        spec = spec.with_parameters("pi_controller", {"use_sim_time": False})
    print(f"lockstep PI loop under attack, {args.plant} plant, {args.steps} steps, {args.rate:g} hostile "
          f"messages/s, lockstep_timeout {args.lockstep_timeout or 'as shipped'}, "
          f"{'PI on wall time, ' if args.controller_wall_time else ''}{machine()}\n")
    print("| run | control steps / s (wall) | loss vs calm | states equal to calm's | sim refused / stale "
          "| lockstep timeouts | CPU [cores]: machine: sim + PI + reference + probe (+ attacker) | attacker |")
    print("|---|---:|---:|---:|---:|---:|---|---|")
    calm = None
    for kind in (None, *args.kinds.split(","), None):
        final, states, report, cpu = attacked_run(spec, kind, args.rate)
        rate = float(final["loop_steps_per_s"])
        if calm is None:
            calm = (rate, states)
        # the listener may miss states under a flood (its own queue): count those it heard that differ
        heard = [s for s in calm[1] if s in states]
        differ = sum(1 for s in heard if states[s] != calm[1][s])
        print(f"| {kind or 'calm'} | {rate:.1f} | {100 * (1 - rate / calm[0]):.1f} % | "
              f"{len(heard) - differ} / {len(heard)} heard ({differ} differ) | "
              f"{final.get('refused', '?')} / {final.get('stale', '?')} | {final.get('timeouts', '?')} "
              f"| {cpu_cell(cpu)} | {report or '-'} |", flush=True)


if __name__ == "__main__":
    sys.exit(main())

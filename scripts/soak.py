#!/usr/bin/env python3
"""Soak: several fingers in lockstep for minutes while their nodes are killed and restarted, then checks.

    .venv/bin/python scripts/soak.py                          # 3 fingers, 10 minutes, PI
    .venv/bin/python scripts/soak.py --minutes 2 --fingers 2 --controller mixed --seed 3

Each finger lives in its namespace /soak_<i>: finger_sim (lockstep, ``timeout_policy: hold``), the
reference publisher (a sine far longer than any soak), a controller (PI, or the FMC from its default
weights file) and a recorder (bags/soak_<date>/soak_<i>/recorder_<n>/). Every node is its own
process started by finger_bringup's Launcher, so each has its process group and is stopped with
SIGINT, SIGTERM, then SIGKILL, on Ctrl-C and failures too. ``/clock`` is remapped to ``<ns>/clock``:
it is an absolute topic, and fingers in one DDS domain would otherwise all tick each other's
reference publishers and controllers.

After a fault-free warm-up (the rate's reference window), a fault every ``--fault-every`` seconds
on a random finger: SIGKILL of the controller, restarted after a pause; SIGKILL of the recorder,
restarted into a new bag folder (the killed bag is repaired with finger_common.bag.repair at the
end); a restart of the reference publisher (SIGKILL or SIGINT); a burst of bad commands (NaN, ±inf,
negative, huge) on pressure_cmd from a stranger node. Simulators are not killed: the checks follow
one simulator's continuity, and a restarted simulator would start a new finger at t = 0. The last
``--quiet`` seconds are fault-free; then each simulator is told to stop cleanly a few steps later
(its live ``max_steps`` parameter), which gives its exact step count.

The checks (rules in finger_bringup/soak_checks.py) and the report go to stdout and to
results/soak_<date>/soak.md (with soak.json and soak.png). Exit code 0 when every check passes, 1
when one fails (named in the report), 2 for bad arguments, 130 on Ctrl-C.
"""
from __future__ import annotations

import argparse
import array
import json
import math
import os
import platform
import random
import signal
import statistics
import struct
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "src" / "finger_bringup"))  # soak_checks may be newer than the installed copy

from finger_bringup.cli import child_env, config_dir, run_config  # noqa: E402
from finger_common.launcher import Launcher, LaunchError  # noqa: E402
from finger_common.run_spec import NodeSpec, RunSpec  # noqa: E402
from finger_bringup.soak_checks import (  # noqa: E402
    StampTracker, coverage, cpu_seconds, has_recorded, md_table, memory_trend, merge_intervals, read_bag, rss_kb,
    value_at, window_rates)

DT_NS = 50_000_000
"""The simulator's solver.dt in finger_sim.yaml (the soak does not change it)."""
REFERENCE = "{kind: sine, amplitude: 0.3, offset: 0.7, frequency: 0.2, duration: 1000000}"
FAULT_KINDS = ("controller", "recorder", "reference", "bad_commands")
FAULT_WEIGHTS = (3, 2, 2, 2)
CONTROLLERS = {"pi": ("pi_controller", "pi_controller", "pi_controller.yaml"),
               "fmc": ("fmc_controller", "fmc_controller", "fmc_controller.yaml")}
REFUSED_VALUES = (math.nan, math.inf, -math.inf, -1000.0)
HUGE_VALUE = 1e12
STOP_MARGIN_STEPS = 20
"""The simulators stop this many steps after the last state the observer saw."""


def now() -> float:
    return time.monotonic()


# ------------------------------------------------------------------------------------------ processes

@dataclass(eq=False)
class Instance:
    """One process of one node: a restart is a new instance."""

    finger: "Finger"
    role: str
    number: int
    launcher: Launcher
    pid: int
    started: float
    log: Path
    bag: Path | None = None
    ended: float | None = None
    how: str | None = None
    """'SIGKILL', 'SIGINT' (stopped by the soak mid-run), 'end' (stopped at the end), 'exited N' (by itself)."""
    returncode: int | None = None
    out: object = None
    """The log file the launcher writes the node's output to."""
    rss_t: array.array = field(default_factory=lambda: array.array("d"))
    rss_kb: array.array = field(default_factory=lambda: array.array("d"))
    cpu_s: array.array = field(default_factory=lambda: array.array("d"))
    """CPU time at each RSS sample [s]."""

    @property
    def name(self) -> str:
        return f"{self.finger.ns}/{self.role} #{self.number}"

    @property
    def process(self):
        return next(iter(self.launcher.processes.values()))


class Finger:
    """One finger's node specs and the processes that run them, current and past."""

    def __init__(self, index: int, controller: str, args, bags_dir: Path, logs_dir: Path):
        self.index = index
        self.ns = f"/soak_{index}"
        self.controller = controller
        self.args = args
        self.bags_dir = bags_dir / self.ns.strip("/")
        self.logs_dir = logs_dir / self.ns.strip("/")
        self.current: dict[str, Instance | None] = {}
        self.instances: list[Instance] = []
        self.counts: dict[str, int] = {}
        clock = {"/clock": f"{self.ns}/clock"}
        ctl_name, ctl_exe, ctl_params = CONTROLLERS[controller]
        cfg = config_dir()
        self.specs = {
            "finger_sim": NodeSpec(
                name="finger_sim", package="finger_sim", executable="finger_sim", remappings=clock,
                parameters=(cfg / "finger_sim.yaml", {
                    "timeout_policy": "hold", "lockstep_timeout": args.lockstep_timeout, "startup_timeout": 120.0,
                    "start_after_subscribers": 3,  # controller, recorder and the soak's observer
                    "mesh_every": args.mesh_every, "diagnostics_every": 20})),
            "reference": NodeSpec(name="reference_publisher", package="finger_sim", executable="reference_publisher",
                                  remappings=clock,
                                  parameters=(cfg / "reference_publisher.yaml", {"trajectory": REFERENCE})),
            "controller": NodeSpec(name=ctl_name, package="fmc_controller", executable=ctl_exe, remappings=clock,
                                   parameters=(cfg / ctl_params,)),
        }
        self.run = RunSpec(name=f"soak_{index}", namespace=self.ns, ends_with="finger_sim",
                           nodes=tuple(self.specs.values()), source="scripts/soak.py")

    def recorder_spec(self, bag: Path) -> NodeSpec:
        return NodeSpec(name="recorder", package="finger_bringup", executable="recorder",
                        remappings={"/clock": f"{self.ns}/clock"},
                        parameters=({"bag": str(bag.resolve()), "compression": "zstd",
                                     "chunk_size": self.args.chunk_kib * 1024,
                                     "run_config": json.dumps(run_config(self.run))},))

    def start(self, role: str, epoch: float) -> Instance:
        """Start a new process for `role` (from the main thread: the children's death signal follows it)."""
        n = self.counts[role] = self.counts.get(role, 0) + 1
        bag = None
        if role == "recorder":
            bag = self.bags_dir / f"recorder_{n}"
            spec = self.recorder_spec(bag)
        else:
            spec = self.specs[role]
        run = RunSpec(name=f"soak_{self.index}_{role}_{n}", namespace=self.ns, ends_with=spec.name, nodes=(spec,),
                      source="scripts/soak.py")
        self.logs_dir.mkdir(parents=True, exist_ok=True)
        log = self.logs_dir / f"{spec.name}_{n}.log"
        out = open(log, "w", buffering=1)
        launcher = Launcher(run, env=child_env(), output=out)
        launcher.start()
        inst = Instance(self, role, n, launcher, launcher.processes[spec.name].pid, now() - epoch, log, bag, out=out)
        if self.args.nice:
            try:  # each node is its own session, hence its own autogroup: nice the group
                Path(f"/proc/{inst.pid}/autogroup").write_text(str(self.args.nice))
            except OSError:
                pass
        self.current[role] = inst
        self.instances.append(inst)
        return inst

    def end(self, inst: Instance, how: str, epoch: float, sig: int | None = None) -> None:
        """Stop `inst`: SIGKILL its group (a crash), or the launcher's SIGINT, SIGTERM, SIGKILL sequence."""
        if sig == signal.SIGKILL:
            try:
                os.killpg(inst.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        inst.launcher.stop()  # reaps, and stops whatever is left
        inst.returncode = inst.process.returncode
        inst.ended, inst.how = now() - epoch, how
        inst.out.close()
        if self.current.get(inst.role) is inst:
            self.current[inst.role] = None


# ------------------------------------------------------------------------------------------- observer

class Observer:
    """The soak's own ROS side, alive the whole run: diagnostics of every simulator, each finger's state
    stamps (raw, by the continuity rule), a stranger node that publishes bad commands, and the client
    that sets a simulator's max_steps at the end. Spins in a background thread."""

    def __init__(self, fingers: list[Finger], epoch: float):
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions
        from diagnostic_msgs.msg import DiagnosticArray
        from rcl_interfaces.srv import SetParameters
        from sensor_msgs.msg import FluidPressure, JointState

        from finger_common import ros_interface as ri

        self.ri, self.rclpy, self.epoch = ri, rclpy, epoch
        self.context = rclpy.Context()
        rclpy.init(args=[], context=self.context, signal_handler_options=SignalHandlerOptions.NO)
        self.node = rclpy.create_node("soak_observer", context=self.context, start_parameter_services=False)
        self.stranger = rclpy.create_node("soak_stranger", context=self.context, start_parameter_services=False)
        self.by_sim = {f"{f.ns}/finger_sim": f.ns for f in fingers}
        self.diag = {f.ns: dict(t=array.array("d"), step=array.array("d"), timeouts=array.array("d"),
                                last={}, done_step=None) for f in fingers}
        self.states = {f.ns: StampTracker(DT_NS) for f in fingers}
        self.pubs, self.param_clients = {}, {}
        self.node.create_subscription(DiagnosticArray, ri.DIAGNOSTICS, self._on_diagnostics, ri.CONTROL_QOS)
        for f in fingers:
            self.node.create_subscription(JointState, f"{f.ns}/{ri.STATE}",
                                          lambda data, ns=f.ns: self._on_state(ns, data), ri.CONTROL_QOS, raw=True)
            self.pubs[f.ns] = self.stranger.create_publisher(FluidPressure, f"{f.ns}/{ri.PRESSURE_CMD}", ri.CONTROL_QOS)
            self.param_clients[f.ns] = self.node.create_client(SetParameters, f"{f.ns}/finger_sim/set_parameters")
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.executor.add_node(self.stranger)
        self.thread = threading.Thread(target=self._spin, name="soak-observer", daemon=True)
        self.thread.start()

    def _spin(self):
        try:
            self.executor.spin()
        except Exception:  # shutdown while spinning
            pass

    def _on_state(self, ns: str, data: bytes):
        sec, nanosec = struct.unpack_from("<iI", data, 4)  # after the 4-byte CDR encapsulation header
        self.states[ns].add(sec * 1_000_000_000 + nanosec, data, time.time_ns())

    def _on_diagnostics(self, msg):
        t = now() - self.epoch
        for status in msg.status:
            ns = self.by_sim.get(status.name)
            if ns is None:
                continue
            values = {kv.key: kv.value for kv in status.values}
            d = self.diag[ns]
            try:
                d["t"].append(t)
                d["step"].append(float(values["step"]))
                d["timeouts"].append(float(values["timeouts"]))
            except (KeyError, ValueError):
                continue
            d["last"] = values
            if status.message.startswith("done after"):
                d["done_step"] = int(values["step"])

    def last_step(self, ns: str) -> int | None:
        return self.states[ns].steps(self.states[ns].last)

    def send_bad_commands(self, ns: str) -> tuple[int, int]:
        """NaN, ±inf and a negative value (to be refused), then a huge one (clamped if it wins the race
        with the controller, stale if not), all stamped with the newest state. Returns (refusable, huge)."""
        pub = self.pubs[ns]
        if pub.get_subscription_count() == 0:
            return 0, 0
        stamp = self.states[ns].last or 0
        for v in REFUSED_VALUES:
            pub.publish(self.ri.pressure_msg(stamp, v))
        pub.publish(self.ri.pressure_msg(stamp, HUGE_VALUE))
        return len(REFUSED_VALUES), 1

    def set_max_steps(self, ns: str, steps: int, timeout: float = 10.0) -> bool:
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter

        client = self.param_clients[ns]
        if not client.wait_for_service(timeout_sec=timeout):
            return False
        value = Parameter("max_steps", Parameter.Type.INTEGER, int(steps)).to_parameter_msg()
        req = SetParameters.Request(parameters=[value])
        future = client.call_async(req)
        end = now() + timeout
        while not future.done() and now() < end:
            time.sleep(0.02)
        return future.done() and all(r.successful for r in future.result().results)

    def close(self):
        if getattr(self, "closed", False):
            return
        self.closed = True
        try:
            self.executor.shutdown(timeout_sec=2.0)
        finally:
            self.node.destroy_node()
            self.stranger.destroy_node()
            self.rclpy.try_shutdown(context=self.context)
            self.thread.join(timeout=2.0)


# --------------------------------------------------------------------------------------------- faults

@dataclass(eq=False)
class Fault:
    t: float
    """Soak time [s] of the kill (or of the burst)."""
    finger: Finger
    kind: str
    detail: str
    victim: Instance | None = None
    successor: Instance | None = None
    restart_due: float | None = None
    recovered: float | None = None
    back_seen: bool = False


def fault_schedule(rng: random.Random, start: float, stop: float, every: float) -> list[tuple[float, str]]:
    """Fault times roughly `every` s apart in [start, stop); every kind comes once before any repeats."""
    times, i = [], 0
    while True:
        t = start + every * (i + 0.5) + rng.uniform(-every / 3, every / 3)
        if t >= stop:
            break
        times.append(t)
        i += 1
    first = list(FAULT_KINDS)
    rng.shuffle(first)
    kinds = first + rng.choices(FAULT_KINDS, weights=FAULT_WEIGHTS, k=max(0, len(times) - len(first)))
    return list(zip(times, kinds))


class Soak:
    def __init__(self, args):
        self.args = args
        self.rng = random.Random(args.seed)
        self.epoch = now()
        self.wall_epoch_ns = time.time_ns()
        kinds = ((["pi", "fmc"] * args.fingers)[:args.fingers] if args.controller == "mixed"
                 else [args.controller] * args.fingers)
        self.fingers = [Finger(i, kinds[i], args, args.bags, args.out / "logs") for i in range(args.fingers)]
        self.faults: list[Fault] = []
        self.pending: list[Fault] = []
        self.unexpected: list[str] = []
        self.stop_problems: list[str] = []
        self.sent = {f.ns: dict(refusable=0, huge=0) for f in self.fingers}
        self.self_rss = (array.array("d"), array.array("d"), array.array("d"))
        """This script's own samples: time, RSS, CPU time."""
        self.observer: Observer | None = None
        self.t0 = None
        self.t_end = None
        self.t_stop = None
        """Soak time at which the end began (no faults or samples after it); set by `finish`."""

    def t(self) -> float:
        return now() - self.epoch

    def say(self, text: str) -> None:
        print(f"[soak {self.t():7.1f} s] {text}", flush=True)

    # ---- run -----------------------------------------------------------------------------------
    def run(self) -> None:
        a = self.args
        self.observer = Observer(self.fingers, self.epoch)
        for f in self.fingers:
            for role in ("finger_sim", "reference", "controller", "recorder"):
                f.start(role, self.epoch)
        self.say(f"started {len(self.fingers)} fingers ({', '.join(f'{f.ns}: {f.controller}' for f in self.fingers)}); "
                 f"waiting for their loops")
        deadline = now() + 120.0
        while not all((self.observer.last_step(f.ns) or 0) >= 1 for f in self.fingers):
            self.supervise()
            if now() > deadline:
                raise RuntimeError("the loops did not start within 120 s: "
                                   + "; ".join(f"{f.ns}: {self.observer.last_step(f.ns)}" for f in self.fingers))
            time.sleep(0.05)
        self.t0 = self.t()
        duration = a.minutes * 60.0
        self.t_end = self.t0 + duration
        events = fault_schedule(self.rng, self.t0 + a.warmup, self.t_end - a.quiet, a.fault_every)
        self.say(f"loops running; soak of {duration:g} s with {len(events)} faults, warm-up {a.warmup:g} s, "
                 f"quiet end {a.quiet:g} s")
        next_rss = self.t()
        next_status = self.t() + 30.0
        while self.t() < self.t_end or self.pending or not self.all_back():
            t = self.t()
            while events and events[0][0] <= t:
                _, kind = events.pop(0)
                if not self.inject(kind):  # no finger can take it now: try again a little later
                    if t + 1.0 < self.t_end - a.quiet:
                        events.append((t + 1.0, kind))
                        events.sort(key=lambda e: e[0])
                    else:
                        self.say(f"dropped a {kind} fault: no finger could take it before the quiet end")
            for fault in [p for p in self.pending if p.restart_due <= t]:
                self.pending.remove(fault)
                fault.successor = fault.finger.start(fault.victim.role, self.epoch)
                self.say(f"restarted {fault.successor.name} (pid {fault.successor.pid})")
            if t >= next_rss:
                self.sample_rss(t)
                next_rss += a.rss_every
            if t >= next_status:
                next_status += 30.0
                self.say("steps " + ", ".join(f"{f.ns}: {self.observer.last_step(f.ns)}" for f in self.fingers))
            if not self.supervise():
                return
            time.sleep(0.02)
        self.sample_rss(self.t())

    def supervise(self) -> bool:
        """Note any node that exited by itself; restart controllers, references and recorders. False when a
        simulator is gone (the soak cannot go on)."""
        for f in self.fingers:
            for role, inst in list(f.current.items()):
                if inst is None or inst.process.poll() is None:
                    continue
                code = inst.process.returncode
                self.unexpected.append(f"{inst.name} exited with code {code} at {self.t():.1f} s: "
                                       + " | ".join(inst.launcher.tail(inst.launcher.spec.ends_with)[-2:]))
                f.end(inst, f"exited {code}", self.epoch)
                self.say(self.unexpected[-1])
                if role == "finger_sim":
                    return False
                f.start(role, self.epoch)
        return True

    def inject(self, kind: str) -> bool:
        """Inject one fault on a random finger that can take it; False when none can (yet)."""
        a, t = self.args, self.t()
        role = {"controller": "controller", "recorder": "recorder", "reference": "reference"}.get(kind)
        busy = {fa.finger for fa in self.faults if fa.victim is not None and not self.back(fa)}
        candidates = [f for f in self.fingers if f not in busy or kind == "bad_commands"]
        if role == "recorder":  # a recorder killed before a state reached its file leaves nothing to read
            candidates = [f for f in candidates if f.current.get("recorder") is not None
                          and has_recorded(f.current["recorder"].bag / f"{f.current['recorder'].bag.name}_0.mcap",
                                           f"{f.ns}/state")]
        if not candidates:
            return False
        f = self.rng.choice(candidates)
        if kind == "bad_commands":
            refusable, huge = self.observer.send_bad_commands(f.ns)
            self.sent[f.ns]["refusable"] += refusable
            self.sent[f.ns]["huge"] += huge
            fault = Fault(t, f, kind, f"{refusable} refusable (NaN, inf, -inf, -1000 Pa) + {huge} huge "
                                      f"({HUGE_VALUE:g} Pa)")
            self.faults.append(fault)
            self.say(f"{f.ns}: bad commands: {fault.detail}")
            return True
        victim = f.current[role]
        sig = signal.SIGKILL if kind != "reference" or self.rng.random() < 0.5 else signal.SIGINT
        how = "SIGKILL" if sig == signal.SIGKILL else "SIGINT"
        pause = self.rng.uniform(*a.restart_pause)
        f.end(victim, how, self.epoch, sig=sig)
        fault = Fault(t, f, kind, f"{how} {victim.name}, restart after {pause:.1f} s", victim=victim,
                      restart_due=self.t() + pause)
        self.faults.append(fault)
        self.pending.append(fault)
        self.say(f"{f.ns}: {fault.detail}")
        return True

    def all_back(self) -> bool:
        """Every restarted node has taken over, or the last one is past --recover-within (then the check fails)."""
        waiting = [fa for fa in self.faults if fa.victim is not None and not self.back(fa)]
        return not waiting or self.t() > max(fa.t for fa in waiting) + self.args.recover_within

    def back(self, fault: Fault) -> bool:
        """Whether a killed node's successor has taken over (seen live): one fault at a time per finger,
        so each recovery time belongs to one fault."""
        if fault.back_seen or fault.successor is None:
            return fault.back_seen
        if fault.kind == "recorder":
            inst = fault.successor
            fault.back_seen = has_recorded(inst.bag / f"{inst.bag.name}_0.mcap", f"{fault.finger.ns}/state")
            return fault.back_seen
        d = self.observer.diag[fault.finger.ns]
        t, step, held = d["t"], d["step"], d["timeouts"]
        before = next((i for i in range(len(t) - 1, -1, -1) if t[i] < fault.successor.started), None)
        if before is not None:
            fault.back_seen = (step[-1] - held[-1]) - (step[before] - held[before]) >= 2
        return fault.back_seen

    def sample_rss(self, t: float) -> None:
        for f in self.fingers:
            for inst in f.current.values():
                if inst is not None:
                    kb, cpu = rss_kb(inst.pid), cpu_seconds(inst.pid)
                    if kb is not None and cpu is not None:
                        inst.rss_t.append(t)
                        inst.rss_kb.append(kb)
                        inst.cpu_s.append(cpu)
        for series, value in zip(self.self_rss, (t, rss_kb(os.getpid()), cpu_seconds(os.getpid()))):
            series.append(value)

    # ---- end -----------------------------------------------------------------------------------
    def finish(self) -> None:
        """Stop each simulator cleanly a few steps on (exact step count, last state flushed to the
        recorder), then the recorders (bags closed), then the rest."""
        obs = self.observer
        self.t_stop = self.t()
        for f in self.fingers:
            target = (obs.last_step(f.ns) or 0) + STOP_MARGIN_STEPS
            if not obs.set_max_steps(f.ns, target):
                self.stop_problems.append(f"{f.ns}: could not set finger_sim's max_steps")
        deadline = now() + 30.0 + STOP_MARGIN_STEPS * self.args.lockstep_timeout
        sims = [f.current.get("finger_sim") for f in self.fingers]
        for sim in filter(None, sims):
            try:
                sim.process.wait(timeout=max(0.1, deadline - now()))
            except Exception:
                self.stop_problems.append(f"{sim.finger.ns}: finger_sim did not finish after max_steps")
        self.end_together(filter(None, sims))
        for sim in filter(None, sims):
            if sim.returncode != 0:
                self.stop_problems.append(f"{sim.finger.ns}: finger_sim ended with code {sim.returncode}")
        time.sleep(0.5)  # the last diagnostics reach the observer
        for roles in (("recorder",), ("controller", "reference")):
            insts = [f.current[r] for f in self.fingers for r in roles if f.current.get(r) is not None]
            self.end_together(insts)
            for inst in insts:
                if inst.returncode != 0:
                    self.stop_problems.append(f"{inst.name} ended with code {inst.returncode} after SIGINT")
        self.say("every node stopped")

    def end_together(self, insts) -> None:
        """Stop several nodes at once (each launcher waits for its own): shutdown takes ~1 s a node."""
        threads = [threading.Thread(target=i.finger.end, args=(i, "end", self.epoch)) for i in insts]
        for th in threads:
            th.start()
        for th in threads:
            th.join()

    def stop_all(self) -> None:
        """Whatever happened: no process of this soak survives it (all stopped at once)."""
        def stop(inst):
            try:
                inst.launcher.stop()
            except LaunchError as exc:
                self.stop_problems.append(str(exc))
            if not inst.out.closed:
                inst.out.close()
        threads = [threading.Thread(target=stop, args=(i,)) for f in self.fingers for i in f.instances]
        for th in threads:
            th.start()
        for th in threads:
            th.join()
        if self.observer is not None:
            self.observer.close()


# --------------------------------------------------------------------------------------------- checks

def recovery_times(soak: Soak) -> None:
    """For each controller or reference fault: the first diagnostic after the restart in which the
    simulator had answered steps again (step - timeouts grew by 2 or more since the kill). For a recorder:
    the new bag's first state."""
    for fault in soak.faults:
        d = soak.observer.diag[fault.finger.ns]
        if fault.kind in ("controller", "reference") and fault.successor is not None:
            t, answered = d["t"], [s - h for s, h in zip(d["step"], d["timeouts"])]
            after_kill = [i for i, ti in enumerate(t) if ti >= fault.t]
            if not after_kill:
                continue
            base = answered[after_kill[0]]
            for i in after_kill:
                if t[i] >= fault.successor.started and answered[i] >= base + 2:
                    fault.recovered = t[i]
                    break


def judge(soak: Soak) -> tuple[list[dict], dict]:
    """Every check as {name, ok, detail}, and the numbers behind them for the report."""
    a, obs = soak.args, soak.observer
    checks, facts = [], {"fingers": {}, "bags": [], "memory": [], "rates": {}}
    recovery_times(soak)

    # bags: readable, each continuous, and together covering the run
    bag_problems, cover_problems, coverage_rows = [], [], []
    for f in soak.fingers:
        recs = [i for i in f.instances if i.role == "recorder"]
        checked = []
        for inst in recs:
            # a recorder that was killed, or died, left its bag unclosed: repaired as a user would
            unclosed = inst.how == "SIGKILL" or not (inst.bag / "metadata.yaml").is_file()
            bc = read_bag(inst.bag, f.ns, DT_NS, killed=unclosed)
            checked.append(bc)
            facts["bags"].append((f, inst, bc))
            if not bc.readable:
                bag_problems.append(f"{inst.bag}: " + "; ".join(bc.errors))
            if bc.states is not None and not bc.states.continuous:
                cover_problems.append(f"{inst.bag}: " + "; ".join(bc.states.problems()))
        final = obs.diag[f.ns]["done_step"]
        cov = coverage([(bc.states or StampTracker(DT_NS), bc.killed) for bc in checked], final, DT_NS)
        cover_problems += [f"{f.ns}: {p}" for p in cov.problems]
        facts["fingers"][f.ns] = dict(final_step=final, coverage=cov, bags=checked)
        coverage_rows.append((f, cov))
    n_bags = len(facts["bags"])
    n_repaired = sum(1 for _, _, bc in facts["bags"] if bc.killed)
    n_msgs = sum(bc.messages for _, _, bc in facts["bags"])
    checks.append(dict(name="bags readable", ok=not bag_problems and n_bags > 0,
                       detail="; ".join(bag_problems) or
                       f"{n_bags} bags ({n_repaired} repaired after SIGKILL): every one opened by rosbags' Reader "
                       f"with all {n_msgs} messages deserialised, and by read_run"))
    unrec = sum(c.unrecorded_steps for _, c in coverage_rows)
    windows = sum(len(c.unrecorded) for _, c in coverage_rows)
    checks.append(dict(name="no step lost or duplicated (bags)", ok=not cover_problems,
                       detail="; ".join(cover_problems) or
                       f"every bag continuous at dt; consecutive bags disjoint, from step 0 to each simulator's final "
                       f"step; {unrec} steps unrecorded in {windows} windows, each after a killed recorder"))

    # the observer's own view of every state, the simulator's counter
    live_problems = []
    for f in soak.fingers:
        tr, final = obs.states[f.ns], obs.diag[f.ns]["done_step"]
        live_problems += [f"{f.ns}: {p}" for p in tr.problems()]
        if tr.first is not None and tr.first != 0:
            live_problems.append(f"{f.ns}: the observer's first state is step {tr.steps(tr.first)}")
        if final is not None and tr.steps(tr.last) != final:
            live_problems.append(f"{f.ns}: the observer's last state is step {tr.steps(tr.last)}, "
                                 f"the simulator made {final}")
        steps = list(obs.diag[f.ns]["step"])
        if any(b < c for b, c in zip(steps[1:], steps)):
            live_problems.append(f"{f.ns}: the simulator's step counter went back")
    checks.append(dict(name="no step lost or duplicated (live observer)", ok=not live_problems,
                       detail="; ".join(live_problems) or
                       "the soak's own subscriber saw every step of every simulator, 0..K at dt, repeats byte-identical "
                       "republications, K equal to the simulator's count"))

    # bad commands
    bad = []
    for f in soak.fingers:
        refused = int(obs.diag[f.ns]["last"].get("refused", -1))
        facts["fingers"][f.ns]["refused"] = refused
        if refused != soak.sent[f.ns]["refusable"]:
            bad.append(f"{f.ns}: sent {soak.sent[f.ns]['refusable']} NaN/inf/negative commands, "
                       f"simulator refused {refused}")
    total = sum(s["refusable"] for s in soak.sent.values())
    checks.append(dict(name="bad commands refused", ok=not bad,  # a fault-free soak sends none and refuses none
                       detail="; ".join(bad) or (f"{total} NaN/inf/negative commands sent, as many refused (the state "
                                                 f"untouched); huge ones clamped or stale" if total
                                                 else "none sent, none refused")))

    # recovery after each restart
    late = []
    for fault in soak.faults:
        if fault.kind == "recorder" and fault.successor is not None:
            bc = next((bc for _, i, bc in facts["bags"] if i is fault.successor), None)
            if bc is not None and bc.states is not None and bc.states.first_time_ns is not None:
                fault.recovered = (bc.states.first_time_ns - soak.wall_epoch_ns) / 1e9
        if fault.kind in ("controller", "recorder", "reference"):
            if fault.recovered is None:
                late.append(f"{fault.finger.ns} {fault.kind} at {fault.t - soak.t0:.1f} s never recovered")
            elif fault.recovered - fault.t > a.recover_within:
                late.append(f"{fault.finger.ns} {fault.kind} at {fault.t - soak.t0:.1f} s took "
                            f"{fault.recovered - fault.t:.1f} s")
    rec = [fa.recovered - fa.t for fa in soak.faults if fa.recovered is not None]
    checks.append(dict(name="every restart recovered", ok=not late,
                       detail="; ".join(late) or (f"{len(rec)} restarts, back after {min(rec):.1f}-{max(rec):.1f} s "
                                                  f"(limit {a.recover_within:g} s)" if rec else "no restart")))

    # memory of the long-lived processes
    since = soak.t0 + a.warmup
    mem_bad = []
    long_lived = [i for f in soak.fingers for i in f.instances if i.number == 1 and i.how == "end"]
    series = [(i.name, i.pid, i.rss_t, i.rss_kb, i.cpu_s) for i in long_lived]
    series.append(("soak.py (observer, injector)", os.getpid(), *soak.self_rss))
    for name, pid, ts, kb, cpu in series:
        trend = memory_trend(ts, kb, since)
        if trend is not None and len(ts) > 1:
            trend["cpu_pct"] = 100.0 * (cpu[-1] - cpu[0]) / (ts[-1] - ts[0])
        facts["memory"].append((name, pid, trend))
        if trend is None:
            mem_bad.append(f"{name}: too few samples after the warm-up")
        elif trend["growth_pct_per_10min"] >= a.rss_limit_pct:
            mem_bad.append(f"{name}: {trend['slope_kb_per_min']:+.0f} kB/min = "
                           f"{trend['growth_pct_per_10min']:+.2f} % per 10 min")
    worst = max((tr["growth_pct_per_10min"] for _, _, tr in facts["memory"] if tr), default=math.nan)
    checks.append(dict(name="memory flat", ok=not mem_bad,
                       detail=("; ".join(mem_bad) + f" (limit {a.rss_limit_pct:g} % per 10 min)") if mem_bad else
                       f"{len(series)} processes alive the whole run, worst {worst:+.2f} % per 10 min after the "
                       f"{a.warmup:g} s warm-up (limit {a.rss_limit_pct:g} %)"))

    # loop rate
    rate_bad = []
    for f in soak.fingers:
        d = obs.diag[f.ns]
        outages = [(fa.t, fa.recovered if fa.recovered is not None else soak.t_end) for fa in soak.faults
                   if fa.finger is f and fa.kind in ("controller", "reference")]
        rows = window_rates(d["t"], d["step"], soak.t0, soak.t_stop, a.rate_window, outages)
        sim = next(i for i in f.instances if i.role == "finger_sim")
        for r in rows:  # the simulator's CPU per step: what a slower loop would come from
            w0, w1 = soak.t0 + r["start"], soak.t0 + r["start"] + a.rate_window
            cpu = value_at(sim.rss_t, sim.cpu_s, w1) - value_at(sim.rss_t, sim.cpu_s, w0) if len(sim.rss_t) > 1 else 0
            usable = r["steps"] > 0 and len(sim.rss_t) > 1 and r["outage_s"] == 0  # holds would inflate it
            r["sim_cpu_ms_per_step"] = 1e3 * cpu / r["steps"] if usable else None
        facts["rates"][f.ns] = dict(rows=rows, outages=merge_intervals(outages))
        if not rows or rows[0]["net"] is None:
            rate_bad.append(f"{f.ns}: no full first window")
            continue
        ref = rows[0]["net"]
        for r in rows[1:]:
            if r["net"] is not None and r["net"] < a.rate_min_fraction * ref:
                rate_bad.append(f"{f.ns}: {r['net']:.0f} steps/s in the window at {r['start']:.0f} s, "
                                f"{r['net'] / ref:.2f} of the first window's {ref:.0f}")
    ratios = [r["net"] / v["rows"][0]["net"] for v in facts["rates"].values() if v["rows"] and v["rows"][0]["net"]
              for r in v["rows"][1:] if r["net"] is not None]
    held = (f"every {a.rate_window:g} s window's rate outside outages at least {min(ratios):.2f} of the first "
            f"window's (limit {a.rate_min_fraction:g})") if ratios else "no windows"
    checks.append(dict(name="loop rate held", ok=not rate_bad and bool(ratios), detail="; ".join(rate_bad) or held))

    # processes
    proc = soak.unexpected + soak.stop_problems
    checks.append(dict(name="processes", ok=not proc,
                       detail="; ".join(proc) or "no node exited by itself; simulators ended cleanly at max_steps, "
                                                 "recorders closed their bags on SIGINT; no process left"))
    return checks, facts


# --------------------------------------------------------------------------------------------- report

def spread(values) -> str:
    """min/median/max, or dashes."""
    return "/".join(fmt(x) for x in ((min(values), statistics.median(values), max(values)) if values else (None,) * 3))


def fmt(x, spec=".0f"):
    return "–" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, spec)


def report(soak: Soak, checks: list[dict], facts: dict) -> str:
    a, obs = soak.args, soak.observer
    ok = all(c["ok"] for c in checks)
    failed = [c["name"] for c in checks if not c["ok"]]
    lines = [f"# Soak {a.stamp}: {'PASS' if ok else 'FAIL (' + ', '.join(failed) + ')'}", "",
             f"{len(soak.fingers)} fingers ({', '.join(f'`{f.ns}` {f.controller}' for f in soak.fingers)}), "
             f"{(soak.t_stop - soak.t0) / 60:.2f} min of lockstep after start-up, {len(soak.faults)} faults "
             f"(seed {a.seed}); machine: {os.cpu_count()} cores, {platform.machine()}, Python {platform.python_version()}; "
             f"DDS domain {os.environ.get('ROS_DOMAIN_ID')}. Bags under `{a.bags}`, logs under `{a.out / 'logs'}`.", "",
             f"Command: `{' '.join([Path(sys.argv[0]).name] + sys.argv[1:])}`", "",
             "## Checks", "",
             md_table(["check", "result", "detail"],
                      [(c["name"], "PASS" if c["ok"] else "**FAIL**", c["detail"]) for c in checks], "lll"), ""]

    rows = []
    for f in soak.fingers:
        last, ff = obs.diag[f.ns]["last"], facts["fingers"][f.ns]
        rows.append((f.ns, f.controller, fmt(ff["final_step"], "d"), last.get("timeouts", "–"), last.get("refused", "–"),
                     last.get("clamped", "–"), last.get("stale", "–"), last.get("failures", "–"),
                     f"{last.get('latency_median_ms', '–')} / {last.get('latency_p99_ms', '–')}", len(ff["bags"]),
                     ff["coverage"].unrecorded_steps))
    lines += ["## Fingers", "",
              md_table(["finger", "controller", "steps K", "held steps (timeouts)", "refused", "clamped", "stale",
                        "solver failures", "latency median / p99 [ms]", "bags", "unrecorded steps"], rows), "",
              "Held steps are the simulator's lockstep timeouts (`timeout_policy: hold`: it stepped with the last "
              "pressure while a controller or reference publisher was down): expected, counted, not failed.", ""]

    rows = []
    for fault in soak.faults:
        back = "–" if fault.recovered is None else f"{fault.recovered - fault.t:.1f}"
        rows.append((f"{fault.t - soak.t0:.1f}", fault.finger.ns, fault.kind, fault.detail, back))
    lines += ["## Faults", "", md_table(["t [s]", "finger", "fault", "what", "back after [s]"], rows, "rllll"), "",
              "“Back after”: a controller or reference restart is back at the first diagnostic after it in which the "
              "simulator had answered steps again; a recorder at the first state in its new bag.", ""]

    rows = []
    for f, inst, bc in facts["bags"]:
        st = bc.states
        rows.append((f"`{inst.bag.relative_to(a.bags)}`", inst.how, "yes" if bc.killed else "no",
                     fmt(bc.repaired.get("bytes_discarded") if bc.repaired else None, "d") if bc.repaired else "–",
                     bc.messages, st.distinct if st else 0, st.republished if st else 0,
                     f"{st.steps(st.first)}..{st.steps(st.last)}" if st and st.first is not None else "–",
                     bc.read_run_samples, "ok" if bc.readable and st and st.continuous
                     else "; ".join(bc.errors + (st.problems() if st else []))))
    lines += ["## Bags", "", md_table(["bag", "recorder ended", "repaired", "bytes discarded", "messages", "states",
                                       "republished", "steps", "read_run samples", "status"], rows, "lllrrrrrrl"), ""]

    rows = []
    for name, pid, tr in facts["memory"]:
        if tr is None:
            rows.append((name, pid, "–", "–", "–", "–", "–", "–"))
            continue
        rows.append((name, pid, tr["samples"], f"{tr['start_kb'] / 1024:.1f}", f"{tr['end_kb'] / 1024:.1f}",
                     f"{tr['slope_kb_per_min']:+.1f}", f"{tr['growth_pct_per_10min']:+.3f}",
                     fmt(tr.get("cpu_pct"))))
    lines += ["## Memory of the long-lived processes", "",
              f"VmRSS from /proc/<pid>/status every {a.rss_every:g} s; a least-squares line through the samples after the "
              f"{a.warmup:g} s warm-up; flat when the growth it predicts over 10 min is below {a.rss_limit_pct:g} % of "
              f"the RSS at the start of the fit. Long-lived: the simulators and every first process never restarted, "
              f"and this script.", "",
              md_table(["process", "pid", "samples", "start RSS [MB]", "end RSS [MB]", "slope [kB/min]",
                        "growth per 10 min [%]", "CPU [% of a core]"], rows), ""]
    lines += ["The simulator's latency statistics use a bounded window (finger_sim.sim_node.LATENCY_WINDOW "
              "steps): it adds nothing after its first minute.", ""]

    rows = []
    for f in soak.fingers:
        v = facts["rates"][f.ns]
        rws = v["rows"]
        gross = [r["gross"] for r in rws]
        net = [r["net"] for r in rws if r["net"] is not None]
        first = rws[0]["net"] if rws else None
        later = [r["net"] for r in rws[1:] if r["net"] is not None]
        cpu = [r["sim_cpu_ms_per_step"] for r in rws if r.get("sim_cpu_ms_per_step") is not None]
        rows.append((f.ns, len(rws), spread(gross), spread(net),
                     fmt(first), fmt(min(later) / first if later and first else None, ".2f"),
                     f"{sum(b - a_ for a_, b in v['outages']):.1f}",
                     f"{fmt(cpu[0], '.2f')} → {fmt(cpu[-1], '.2f')}" if cpu else "–"))
    lines += ["## Loop rate", "",
              f"Steps per wall second from the simulator's step counter in /diagnostics, in {a.rate_window:g} s windows "
              f"from the start of the loops; net: outside the outages (a controller or reference publisher down until "
              f"the first answered step), judged against the first, fault-free window (limit {a.rate_min_fraction:g}).", "",
              md_table(["finger", "windows", "gross min/median/max [steps/s]", "net min/median/max [steps/s]",
                        "first window [steps/s]", "worst later / first", "outages [s]",
                        "simulator CPU per step, first → last window [ms]"], rows), ""]
    per_window = []
    for i in range(max((len(v["rows"]) for v in facts["rates"].values()), default=0)):
        cells = []
        for f in soak.fingers:
            rws = facts["rates"][f.ns]["rows"]
            cpu = rws[i].get("sim_cpu_ms_per_step") if i < len(rws) else None
            cells.append("–" if i >= len(rws) else fmt(rws[i]["net"]) + (f" ({cpu:.2f} ms)" if cpu is not None else ""))
        start = next(v["rows"][i]["start"] for v in facts["rates"].values() if i < len(v["rows"]))
        per_window.append((f"{start:.0f}", *cells))
    lines += [md_table(["window from [s]"] + [f"{f.ns} net steps/s (sim CPU per step)" for f in soak.fingers],
                       per_window), ""]

    lines += ["## Rules", "",
              "- *Bag continuity*: in log order each new state stamp is the previous one + dt; a repeated stamp must be "
              "byte-identical (the simulator republishing the state it waits on), otherwise it is a step taken twice.",
              "- *Coverage*: the bags of a finger, in recording order, hold disjoint stamp ranges; the first starts at "
              "step 0 and the last ends at the simulator's final step K (its `done after K steps` diagnostic); "
              "unrecorded steps between two bags are allowed only after a recorder that was SIGKILLed (from its last "
              "complete chunk to the next recorder's first state).",
              "- *Live observer*: the soak's own state subscriber, alive the whole run, must see 0..K by the same rule.",
              "- *Bad commands*: the simulator's `refused` count equals the NaN, ±inf and negative commands sent.",
              "- *Flat memory* and *loop rate*: as stated in their sections.", ""]
    return "\n".join(lines)


def plot(soak: Soak, facts: dict, path: Path) -> None:
    """Loop rate (per second, and per window outside outages) with the faults, and the RSS change of every
    long-lived process since the warm-up: the figures a reader checks the verdicts against."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    a = soak.args
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(10, 6.5), sharex=True)
    for i, f in enumerate(soak.fingers):
        d = soak.observer.diag[f.ns]
        if len(d["t"]) < 2:
            continue
        grid = np.arange(soak.t0, soak.t_stop, 1.0)
        per_s = np.diff(np.interp(grid, d["t"], d["step"]))
        top.plot(grid[:-1] - soak.t0, per_s, color=f"C{i}", lw=0.5, alpha=0.45)
        rows = facts["rates"][f.ns]["rows"]
        if rows:
            xs = [r["start"] for r in rows] + [rows[-1]["start"] + a.rate_window]
            nets = [r["net"] if r["net"] is not None else np.nan for r in rows]
            top.step(xs, nets + nets[-1:], where="post", color=f"C{i}", lw=1.6, label=f"{f.ns}: net per window")
    for fault in soak.faults:
        top.axvline(fault.t - soak.t0, color="k", lw=0.5, alpha=0.25)
    top.set_ylabel("steps / s")
    top.legend(fontsize=7, loc="lower left")
    top.set_title(f"soak {a.stamp}: loop rate (thin: per second; grey lines: faults) and RSS of the long-lived "
                  f"processes", fontsize=9)
    since = soak.t0 + a.warmup
    series = [(inst.name, inst.rss_t, inst.rss_kb) for f in soak.fingers for inst in f.instances
              if inst.number == 1 and inst.how == "end"] + [("soak.py", *soak.self_rss)]
    for name, ts, kb, *_ in series:
        t, v = np.asarray(ts), np.asarray(kb)
        if len(t) > 1 and np.any(t >= since):
            base = v[np.argmax(t >= since)]
            bottom.plot(t - soak.t0, (v - base) / 1024, lw=0.9, ls="--" if name == "soak.py" else "-", label=name)
    bottom.axvline(a.warmup, color="r", lw=0.6, alpha=0.5)
    bottom.set_ylabel("RSS change since the warm-up [MB]")
    bottom.set_xlabel("time since the loops started [s]")
    bottom.legend(fontsize=6, ncol=3)
    for ax in (top, bottom):
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def summary_json(soak: Soak, checks: list[dict], facts: dict) -> dict:
    return dict(
        ok=all(c["ok"] for c in checks), checks=checks,
        faults=[dict(t=fa.t - soak.t0, finger=fa.finger.ns, kind=fa.kind, detail=fa.detail,
                     recovered_after=None if fa.recovered is None else fa.recovered - fa.t) for fa in soak.faults],
        bags=[dict(path=str(inst.bag), killed=bc.killed, readable=bc.readable, messages=bc.messages,
                   first_step=bc.states.steps(bc.states.first) if bc.states else None,
                   last_step=bc.states.steps(bc.states.last) if bc.states else None) for _, inst, bc in facts["bags"]],
        fingers={ns: dict(final_step=v["final_step"], unrecorded_steps=v["coverage"].unrecorded_steps,
                          held_steps=int(soak.observer.diag[ns]["last"].get("timeouts", -1)), refused=v.get("refused"))
                 for ns, v in facts["fingers"].items()},
        memory=[dict(process=n, pid=p, **(tr or {})) for n, p, tr in facts["memory"]],
        rates={ns: v["rows"] for ns, v in facts["rates"].items()},
        diagnostics={ns: dict(t=[round(x - soak.t0, 3) for x in d["t"]], step=list(d["step"]),
                              timeouts=list(d["timeouts"])) for ns, d in soak.observer.diag.items()},
        rss={i.name: dict(t=[round(x - soak.t0, 2) for x in i.rss_t], kb=list(i.rss_kb))
             for f in soak.fingers for i in f.instances})


# ------------------------------------------------------------------------------------------------ main

def parse_args(argv=None):
    stamp = time.strftime("%Y%m%d_%H%M%S")
    ap = argparse.ArgumentParser(description="Soak the finger stack under faults, then check and report.")
    ap.add_argument("--minutes", type=float, default=10.0, help="lockstep time after start-up (default 10)")
    ap.add_argument("--fingers", type=int, default=3, help="fingers, each in /soak_<i> (default 3)")
    ap.add_argument("--controller", choices=["pi", "fmc", "mixed"], default="pi",
                    help="pi, fmc (the default weights file), or mixed (alternating per finger)")
    ap.add_argument("--seed", type=int, default=1, help="seed of the fault schedule and the victims")
    ap.add_argument("--fault-every", type=float, default=15.0, help="mean seconds between faults (default 15)")
    ap.add_argument("--warmup", type=float, default=60.0,
                    help="fault-free seconds at the start; the RSS fit starts after it (default 60)")
    ap.add_argument("--quiet", type=float, default=20.0, help="fault-free seconds at the end (default 20)")
    ap.add_argument("--restart-pause", type=float, nargs=2, default=(0.5, 3.0), metavar=("MIN", "MAX"),
                    help="seconds between a kill and the restart, drawn uniformly (default 0.5 3)")
    ap.add_argument("--recover-within", type=float, default=30.0, help="seconds a restart may take to be back (default 30)")
    ap.add_argument("--lockstep-timeout", type=float, default=1.0, help="finger_sim's lockstep_timeout [s] (default 1)")
    ap.add_argument("--mesh-every", type=int, default=50, help="finger_sim's mesh_every (default 50; the config's 10 "
                    "makes the bags about 6x larger)")
    ap.add_argument("--chunk-kib", type=int, default=256,
                    help="recorder chunk size [KiB]: what a SIGKILL can lose (default 256)")
    ap.add_argument("--rss-every", type=float, default=5.0, help="seconds between RSS samples (default 5)")
    ap.add_argument("--rss-limit-pct", type=float, default=1.0,
                    help="flat: predicted growth per 10 min below this %% of the RSS (default 1)")
    ap.add_argument("--rate-window", type=float, default=None, help="seconds per rate window (default: --warmup)")
    ap.add_argument("--rate-min-fraction", type=float, default=0.7,
                    help="every window's net rate at least this fraction of the first window's (default 0.7)")
    ap.add_argument("--bags", type=Path, default=None, help="bag folder (default bags/soak_<date>)")
    ap.add_argument("--out", type=Path, default=None, help="report folder (default results/soak_<date>)")
    ap.add_argument("--nice", type=int, default=0, help="nice value for the nodes' autogroups and this script (default 0)")
    args = ap.parse_args(argv)
    args.stamp = stamp
    args.bags = args.bags or REPO / "bags" / f"soak_{stamp}"
    args.out = args.out or REPO / "results" / f"soak_{stamp}"
    args.rate_window = args.rate_window or args.warmup
    problems = []
    if args.fingers < 1:
        problems.append("--fingers must be >= 1")
    if args.minutes * 60 <= args.warmup + args.quiet:
        problems.append("--minutes must leave time for faults after --warmup and before --quiet")
    if args.bags.exists() and any(args.bags.iterdir()):
        problems.append(f"--bags {args.bags} is not empty")
    if problems:
        ap.error("; ".join(problems))
    return args


def main(argv=None) -> int:
    args = parse_args(argv)
    os.environ.setdefault("ROS_DOMAIN_ID", str(100 + os.getpid() % 100))
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    if args.nice:
        os.nice(args.nice)
    args.bags.mkdir(parents=True, exist_ok=True)
    args.out.mkdir(parents=True, exist_ok=True)

    def on_sigterm(signum, frame):
        raise KeyboardInterrupt
    signal.signal(signal.SIGTERM, on_sigterm)
    # Ctrl-C works even when started in the background (where SIGINT comes ignored), and the nodes
    # inherit the default disposition: the launcher stops them with SIGINT first.
    signal.signal(signal.SIGINT, signal.default_int_handler)

    soak = Soak(args)
    try:
        soak.run()
        if soak.t0 is None:
            raise RuntimeError("the soak did not start")
        soak.finish()
    except KeyboardInterrupt:
        soak.say("interrupted: stopping every node")
        return 130
    except (RuntimeError, LaunchError) as exc:
        soak.say(f"soak failed: {exc}")
        return 1
    finally:
        soak.stop_all()
        killed = [str(i.bag) for f in soak.fingers for i in f.instances if i.role == "recorder" and i.how == "SIGKILL"]
        if killed and soak.t_stop is None:
            print("bags of killed recorders, not repaired (finger bag repair DIR): " + " ".join(killed), file=sys.stderr)
    soak.say("checking the bags")
    try:
        checks, facts = judge(soak)
    except KeyboardInterrupt:
        return 130
    text = report(soak, checks, facts)
    (args.out / "soak.md").write_text(text + "\n")
    (args.out / "soak.json").write_text(json.dumps(summary_json(soak, checks, facts), indent=1, default=str))
    try:
        plot(soak, facts, args.out / "soak.png")
    except Exception as exc:  # a figure is a convenience, never a verdict
        print(f"soak: no figure: {exc}", file=sys.stderr)
    print(text)
    print(f"wrote {args.out / 'soak.md'}, soak.json, soak.png")
    failed = [c["name"] for c in checks if not c["ok"]]
    if failed:
        print(f"soak: FAILED: {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())

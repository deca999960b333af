"""The run: start every finger, inject the faults on schedule, restart, sample, and stop cleanly."""
from __future__ import annotations

import array
import os
import random
import threading
import time

from finger_bringup.soak_checks import cpu_seconds, rss_kb
from finger_common import shm
from finger_common.launcher import LaunchError

from .faults import Fault, all_back, fault_schedule, inject
from .nodes import Finger, now
from .observer import Observer

STOP_MARGIN_STEPS = 20
"""The simulators stop this many steps after the last state the observer saw."""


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
        self.shm = {"start": (*shm.usage(), len(shm.zombie_segments()))}
        """Fast DDS's /dev/shm: (files, bytes, zombie segments) at "start" and "end"."""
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
        self.start_loops()
        self.t0 = self.t()
        duration = a.minutes * 60.0
        self.t_end = self.t0 + duration
        events = fault_schedule(self.rng, self.t0 + a.warmup, self.t_end - a.quiet, a.fault_every)
        self.say(f"loops running; soak of {duration:g} s with {len(events)} faults, warm-up {a.warmup:g} s, "
                 f"quiet end {a.quiet:g} s")
        next_rss = self.t()
        next_status = self.t() + 30.0
        while self.t() < self.t_end or self.pending or not all_back(self):
            t = self.t()
            self.inject_due(events, t)
            self.restart_due(t)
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

    def start_loops(self) -> None:
        """The observer, then every finger's nodes; back when every loop has made a step."""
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

    def inject_due(self, events: list[tuple[float, str]], t: float) -> None:
        while events and events[0][0] <= t:
            _, kind = events.pop(0)
            if not inject(self, kind):  # no finger can take it now: try again a little later
                if t + 1.0 < self.t_end - self.args.quiet:
                    events.append((t + 1.0, kind))
                    events.sort(key=lambda e: e[0])
                else:
                    self.say(f"dropped a {kind} fault: no finger could take it before the quiet end")

    def restart_due(self, t: float) -> None:
        for fault in [p for p in self.pending if p.restart_due <= t]:
            self.pending.remove(fault)
            fault.successor = fault.finger.start(fault.victim.role, self.epoch)
            self.say(f"restarted {fault.successor.name} (pid {fault.successor.pid})")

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
        self.shm["end"] = (*shm.usage(), len(shm.zombie_segments()))
        self.say("every node stopped")

    def end_together(self, insts) -> None:
        """Stop several nodes at once (each launcher waits for its own): shutdown takes ~1 s a node."""
        together(lambda i: i.finger.end(i, "end", self.epoch), insts)

    def stop_all(self) -> None:
        """Whatever happened: no process of this soak survives it (all stopped at once)."""
        def stop(inst):
            try:
                inst.launcher.stop()
            except LaunchError as exc:
                self.stop_problems.append(str(exc))
            if not inst.out.closed:
                inst.out.close()
        together(stop, [i for f in self.fingers for i in f.instances])
        if self.observer is not None:
            self.observer.close()


def together(target, items) -> None:
    """``target(item)`` for every item, each in its thread, all started before any is waited for."""
    threads = [threading.Thread(target=target, args=(item,)) for item in items]
    for th in threads:
        th.start()
    for th in threads:
        th.join()

"""The simulator's memory while a peer is killed and restarted, again and again.

    .venv/bin/python benchmarks/bench_restarts.py [--restarts 60] [--peer controller|bare] [--signal kill|int]

Runs the shipped PI loop on the linear plant with no step limit (lockstep, ``timeout_policy:
hold``), each node its own process. After ``--warmup`` fault-free seconds it kills one peer and
starts it again ``--restarts`` times, ``--every`` seconds apart; then it waits ``--settle``
fault-free seconds (longer than DDS's participant lease, so every dead peer is forgotten).
The peer is the PI controller (a new DDS participant with its readers and writers, matched to the
simulator's), or ``bare``: a process with one node and no topic at all (a participant only).

Prints the simulator's RSS at the end of the warm-up, after half the restarts, after all, after
the settling, the growth per restart in each half (a leak per restart grows in both), and its
resident memory by mapping before and after: the numbers behind docs/soak.md's "memory under
peer restarts".
"""
import argparse
import json
import os
import signal
import subprocess
import sys
import time

from bench_loop import loop_spec, machine

from finger_bringup.soak_checks import rss_kb  # noqa: E402
from finger_common.launcher import Launcher  # noqa: E402
from finger_common.paths import child_env  # noqa: E402
from finger_common.run_spec import RunSpec  # noqa: E402

BARE = ("import rclpy, signal, time; rclpy.init(); n = rclpy.create_node('bare_peer', namespace='{ns}');"
        " signal.signal(signal.SIGINT, lambda *a: (n.destroy_node(), rclpy.shutdown(), exit(0)));"
        " [time.sleep(0.1) for _ in iter(int, 1)]")


def mappings_kb(pid: int) -> dict[str, int]:
    """Resident kB of a process by mapping: [heap], the anonymous regions (glibc's per-thread arenas,
    thread stacks), Fast DDS's /dev/shm segments, and files, from /proc/<pid>/smaps."""
    out: dict[str, int] = {}
    name = None
    with open(f"/proc/{pid}/smaps") as f:
        for line in f:
            head = line.split()
            if "-" in head[0] and not head[0].endswith(":"):
                path = head[5] if len(head) > 5 else ""
                name = ("[heap]" if path == "[heap]" else "anonymous" if not path
                        else "/dev/shm" if path.startswith("/dev/shm") else "[stack]" if path == "[stack]" else "files")
            elif head[0] == "Rss:":
                out[name] = out.get(name, 0) + int(head[1])
    return out


class Peer:
    """The process that is killed and restarted."""

    def __init__(self, kind: str, spec, log):
        self.kind, self.spec, self.log = kind, spec, log
        self.launcher = self.proc = None

    def start(self):
        if self.kind == "bare":
            code = BARE.format(ns=self.spec.namespace)
            self.proc = subprocess.Popen([sys.executable, "-c", code], env={**os.environ, **child_env()}, stdout=self.log,
                                         stderr=subprocess.STDOUT, start_new_session=True)
            return
        node = next(n for n in self.spec.nodes if n.name == "pi_controller")
        run = RunSpec(name="peer", namespace=self.spec.namespace, ends_with=node.name, nodes=(node,),
                      source="bench_restarts.py")
        self.launcher = Launcher(run, env=child_env(), output=self.log).start()
        self.proc = self.launcher.processes[node.name]

    def stop(self, sig: int):
        try:
            os.killpg(self.proc.pid, sig)
        except ProcessLookupError:
            pass
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.killpg(self.proc.pid, signal.SIGKILL)
            self.proc.wait()
        if self.launcher is not None:
            self.launcher.stop()


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--restarts", type=int, default=60)
    ap.add_argument("--every", type=float, default=3.0, help="seconds between restarts (default 3)")
    ap.add_argument("--warmup", type=float, default=40.0, help="fault-free seconds first (default 40)")
    ap.add_argument("--settle", type=float, default=60.0, help="fault-free seconds last (default 60)")
    ap.add_argument("--peer", choices=("controller", "bare"), default="controller")
    ap.add_argument("--signal", choices=("kill", "int"), default="kill", help="SIGKILL (a crash) or SIGINT")
    ap.add_argument("--samples", type=argparse.FileType("w"), help="write every (time [s], RSS [kB]) sample here as JSON")
    args = ap.parse_args()
    sig = signal.SIGKILL if args.signal == "kill" else signal.SIGINT

    spec = loop_spec("linear", steps=0, name="bench_restarts").with_parameters(
        "finger_sim", {"timeout_policy": "hold", "lockstep_timeout": 0.2, "start_after_subscribers": 1,
                       "diagnostics_every": 20})
    fixed = RunSpec(name="loop", namespace=spec.namespace, ends_with="finger_sim",
                    nodes=tuple(n for n in spec.nodes if args.peer == "bare" or n.name != "pi_controller"),
                    source="bench_restarts.py")
    log = open(os.devnull, "w")
    loop = Launcher(fixed, env=child_env(), output=log).start()
    sim = loop.processes["finger_sim"].pid
    peer = Peer(args.peer, spec, log)
    peer.start()
    times, rss = [], []
    t0 = time.monotonic()

    def sample():
        times.append(time.monotonic() - t0)
        rss.append(rss_kb(sim))

    def wait(seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            if loop.processes["finger_sim"].poll() is not None:
                raise SystemExit(f"finger_sim ended (exit {loop.processes['finger_sim'].returncode})")
            sample()
            time.sleep(min(0.5, max(0.0, end - time.monotonic())))

    try:
        wait(args.warmup)
        after_warmup, t_faults = rss[-1], times[-1]
        maps_before = mappings_kb(sim)
        half = None
        for i in range(args.restarts):
            peer.stop(sig)
            peer.start()
            wait(args.every)
            if i + 1 == args.restarts // 2:
                half = rss[-1]
        after_restarts, t_quiet = rss[-1], times[-1]
        wait(args.settle)
        maps_after = mappings_kb(sim)
    finally:
        peer.stop(signal.SIGINT)
        loop.stop()
    if args.samples:
        json.dump(dict(faults_from_s=t_faults, quiet_from_s=t_quiet, samples=list(zip(times, rss))), args.samples)
    first, second = args.restarts // 2, args.restarts - args.restarts // 2
    print(f"simulator RSS under {args.restarts} restarts of the {args.peer} peer by SIG{args.signal.upper()}, "
          f"one every {args.every:g} s, then {args.settle:g} s without (linear plant, lockstep), {machine()}\n")
    print("| warm-up end [kB] | half the restarts [kB] | all [kB] | settled [kB] | largest [kB] "
          "| per restart, first half [kB] | per restart, second half [kB] |")
    print("|---:|---:|---:|---:|---:|---:|---:|")
    print(f"| {after_warmup} | {half} | {after_restarts} | {rss[-1]} | {max(rss)} "
          f"| {(half - after_warmup) / max(first, 1):.1f} | {(after_restarts - half) / max(second, 1):.1f} |")
    print("\nresident kB by mapping, warm-up end -> settled: " + ", ".join(
        f"{k} {maps_before.get(k, 0)} -> {maps_after.get(k, 0)}" for k in sorted(set(maps_before) | set(maps_after))))


if __name__ == "__main__":
    main()

"""Environment steps per second: the tracking env in process, over topics, and vectorised over topics.

    PYTHONPATH=src/trainer .venv/bin/python benchmarks/bench_env.py [--steps 2000]

Random continuous actions, 400-step episodes (auto-reset included), the default finger (511 nodes).
Rows: the in-process backend; `TopicBackend` with one finger_sim process; `make_topic_vec_env` over
2 and 4 processes (lockstep over DDS, loopback, own domain). Where the time goes, per vectorised
step: the simulator's CPU per step (measured in its process, from its diagnostics), the time the
trainer waits for the answers (DDS both ways, the node's callbacks and its step), and the
trainer's own Python (the environment and the backend's publishing). A simulator process is
started per row, so idle ones do not compete for the cores.
"""
import argparse
import os
import platform
import time

os.environ.setdefault("ROS_DOMAIN_ID", str(100 + os.getpid() % 100))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"

import numpy as np  # noqa: E402

from trainer.envs import FingerTrackingEnv  # noqa: E402
from trainer.topic_backend import Simulators, TopicBackend, make_topic_vec_env  # noqa: E402


class Clock:
    """Adds up the wall time spent in the wrapped calls."""

    def __init__(self):
        self.total = 0.0

    def wrap(self, fn):
        def timed(*args):
            t0 = time.perf_counter()
            try:
                return fn(*args)
            finally:
                self.total += time.perf_counter() - t0
        return timed


def timed_backends(backends):
    """Time each backend's receive (waiting for the simulator), in place."""
    clock = Clock()
    for b in backends:
        b.receive = clock.wrap(b.receive)
    return clock


def bench_in_process(steps, rng):
    env = FingerTrackingEnv()
    env.reset(seed=0)
    clock = timed_backends([env.backend])
    t0 = time.perf_counter()
    for _ in range(steps):
        *_, term, trunc, _ = env.step(rng.uniform(-1, 1, 1).astype(np.float32))
        if term or trunc:
            env.reset()
    wall = time.perf_counter() - t0
    sim_ms = 1e3 * clock.total / steps
    return dict(row="in process", n=1, steps_per_s=steps / wall, vec_ms=1e3 * wall / steps, sim_ms=sim_ms,
                wait_ms=float("nan"), py_ms=1e3 * wall / steps - sim_ms, latency_ms=float("nan"))


def bench_topics(n, steps, rng, vectorised):
    namespaces = [f"/bench_env_{i}" for i in range(n)]
    with Simulators(namespaces, {"diagnostics_every": 100}, output=open(os.devnull, "w")):
        if vectorised:
            venv = make_topic_vec_env(namespaces, timeout=30.0)
            backends = [e.backend for e in venv.envs]
            step = venv.step
            venv.reset()
        else:
            env = FingerTrackingEnv(backend=TopicBackend(namespaces[0], timeout=30.0))
            backends = [env.backend]
            env.reset(seed=0)

            def step(a):
                *_, term, trunc, _ = env.step(a[0])
                if term or trunc:
                    env.reset()
        for _ in range(50):  # warm-up: the first messages of a new connection are slower
            step(rng.uniform(-1, 1, (n, 1)).astype(np.float32))
        clock = timed_backends(backends)
        t0 = time.perf_counter()
        for _ in range(steps):
            step(rng.uniform(-1, 1, (n, 1)).astype(np.float32))
        wall = time.perf_counter() - t0
        end = time.monotonic() + 1.0
        while time.monotonic() < end:  # the last diagnostics
            backends[0]._link.executor.spin_once(timeout_sec=0.05)
        diag = [b.diagnostics for b in backends]
        (venv if vectorised else env).close()
    sim_ms = np.mean([float(d.get("step_cpu_ms", "nan")) for d in diag])
    latency = np.mean([float(d.get("latency_median_ms", "nan")) for d in diag])
    vec_ms = 1e3 * wall / steps
    wait_ms = 1e3 * clock.total / steps
    return dict(row=f"{'vectorised ' if vectorised else ''}over topics", n=n, steps_per_s=n * steps / wall,
                vec_ms=vec_ms, sim_ms=sim_ms, wait_ms=wait_ms, py_ms=vec_ms - wait_ms, latency_ms=latency)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=2000, help="vectorised steps per row (the in-process row: 4x)")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    rows = [bench_in_process(4 * args.steps, rng),
            bench_topics(1, args.steps, rng, vectorised=False),
            bench_topics(2, args.steps, rng, vectorised=True),
            bench_topics(4, args.steps, rng, vectorised=True)]
    print(f"FingerTrackingEnv, default finger, random actions, 400-step episodes; "
          f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
          f"load average {os.getloadavg()[0]:.2f} at the end\n")
    print("| environment | simulators | env steps / s | wall per (vectorised) step [ms] | simulator CPU per step [ms] "
          "| trainer waiting for answers [ms] | trainer Python [ms] | simulator's latency median [ms] |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        print(f"| {r['row']} | {r['n']} | {r['steps_per_s']:.0f} | {r['vec_ms']:.3f} | {r['sim_ms']:.3f} | "
              f"{r['wait_ms']:.3f} | {r['py_ms']:.3f} | {r['latency_ms']:.3f} |".replace("nan", "–"))
    print("\nsimulator CPU: its step alone (in process: the backend's receive); waiting: the trainer in receive(), "
          "DDS both ways + the node's callbacks + its step;\ntrainer Python: the rest of a step in the trainer "
          "(environment, publishing, resets); latency: the node's view, from publishing a state to the command "
          "that answers it.")


if __name__ == "__main__":
    main()

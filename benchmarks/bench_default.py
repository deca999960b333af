"""The default plant as users get it (FingerSim(FingerConfig()): the physical finger by its shipped
reduced model), beside its error-controlled and finer-stepped variants and the linear toy: steps
per second on one core, and each variant's error against the same model with 64 SDIRK2 substeps
(the time-converged reference) on three things: the validation history, the command history of a
PI tracking `test` (a closed-loop history the reduced model was not built on), and steps from rest.

    PYTHONPATH=src/finger_sim:src/finger_common:src/fmc_controller python benchmarks/bench_default.py \
        [--steps 200] [--no-transient]
"""

import _setup  # noqa: F401  (one thread; the checkout's packages first: benchmarks/_setup.py)

import argparse  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402


from finger_sim import FingerConfig, FingerSim, linear_finger  # noqa: E402
from finger_sim.characterize import rise_time  # noqa: E402
from finger_sim.reference import trajectory_from_spec  # noqa: E402
from finger_sim.rom import validation_history  # noqa: E402
from fmc_controller.fmc import pi_controller  # noqa: E402

REFERENCE = {"solver.tolerance": 0.0, "solver.substeps": 64}
VARIANTS = (
    ("error control, tol 1e-3 rad, Newton to 1 % of it (default)", {}),
    ("the same, Newton to its residual tolerance alone (newton_share 0)", {"solver.newton_share": 0.0}),
    ("the same, a fresh tangent at every Newton iterate", {"reuse_tangent": False}),
    ("SDIRK2 × 2 fixed", {"solver.tolerance": 0.0}),
    ("SDIRK2 × 8 fixed", {"solver.tolerance": 0.0, "solver.substeps": 8}),
    ("error control, tol 2e-3 rad", {"solver.tolerance": 2e-3}),
    ("error control, tol 3e-4 rad", {"solver.tolerance": 3e-4}),
    ("error control, tol 1e-4 rad", {"solver.tolerance": 1e-4}),
)
"""Each variant's settings; ``reuse_tangent`` is the reduced model's (ReducedFinger.reuse_tangent)."""


def plant(changes) -> FingerSim:
    """The default plant with a variant's changes."""
    settings = dict(changes)
    reuse = settings.pop("reuse_tangent", True)
    sim = FingerSim(FingerConfig().replace(**settings))
    sim.model.reuse_tangent = reuse
    return sim
PI_GAINS = (2000.0, 640000.0)  # kp [Pa/rad], ki [Pa/(rad s)]: the shipped pi_controller.yaml (2026-12-24)


def replay(changes, commands):
    """(tip angles [deg], steps/s, Newton iterations/step, substeps/step) along a command history."""
    sim = plant(changes)
    sim.step(0.0)  # compile and warm up, then start from rest
    sim.reset()
    theta, iterations, substeps = [], 0, 0
    t0 = time.perf_counter()
    for p in commands:
        r = sim.step(float(p))
        theta.append(r.observation.tip_angle)
        iterations += r.newton_iterations
        substeps += r.substeps
    seconds = time.perf_counter() - t0
    n = len(commands)
    return np.degrees(theta), n / seconds, iterations / n, substeps / n


def pi_on_test(steps):
    """The PI's commands tracking `test` on the default plant, and its steps/s in process."""
    sim = FingerSim(FingerConfig())
    dt, p_max = sim.model.config.solver.dt, sim.model.config.limits.p_max
    controller = pi_controller(*PI_GAINS, dt, p_max)
    reference = trajectory_from_spec("test")
    sim.step(0.0)
    sim.reset()
    memory, theta, commands = controller.initial_state(), sim.observe().tip_angle, []
    t0 = time.perf_counter()
    for k in range(steps):
        r = float(reference(k * dt))
        u, memory = controller.act(memory, theta, [r, float(reference((k + 1) * dt))])
        theta = sim.step(u).observation.tip_angle
        commands.append(u)
    return np.array(commands), steps / (time.perf_counter() - t0)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=200, help="steps of the validation history and of the PI (default 200)")
    ap.add_argument("--no-transient", action="store_true", help="leave out the steps from rest")
    a = ap.parse_args()
    if a.steps < 1:
        ap.error(f"--steps {a.steps}: must be >= 1")
    sim = FingerSim(FingerConfig())
    c = sim.model.config
    print(f"machine: {platform.processor() or platform.machine()}, 1 thread; {sim.model.description}; "
          f"p_max {c.limits.p_max:g} Pa")
    toy = FingerSim(linear_finger())
    toy_history = validation_history(toy.model.config.limits.p_max, c.solver.dt, a.steps)
    toy.step(0.0)
    toy.reset()
    t0 = time.perf_counter()
    for p in toy_history:
        toy.step(float(p))
    print(f"linear toy ({toy.model.description}), its validation history: {a.steps / (time.perf_counter() - t0):.0f} steps/s")
    commands, pi_rate = pi_on_test(a.steps)
    print(f"PI tracking `test` in process on the default plant ({a.steps} steps): {pi_rate:.0f} steps/s")
    histories = (("validation history", validation_history(c.limits.p_max, c.solver.dt, a.steps)),
                 ("PI's commands on `test`", commands))
    print("\n| history | plant | steps/s | Newton it./step | substeps/step | mean / max abs(Δθ) vs 64 substeps [deg] |")
    print("|---|---|---:|---:|---:|---|")
    for name, history in histories:
        ref = replay(REFERENCE, history)[0]
        for label, changes in VARIANTS:
            theta, rate, its, subs = replay(changes, history)
            d = np.abs(theta - ref)
            print(f"| {name} | {label} | {rate:.0f} | {its:.1f} | {subs:.2f} | {d.mean():.3f} / {d.max():.3f} |",
                  flush=True)
    if a.no_transient:
        return
    print("\n| step to | plant | θ(0.25 s) | θ(0.5 s) | θ(1 s) | 63 % rise [s] | error at 0.25 / 0.5 / 1 s, rise |")
    print("|---:|---|---:|---:|---:|---:|---|")
    for p in (c.limits.p_max / 2, c.limits.p_max):
        ref = None
        for label, changes in (("SDIRK2 × 64", REFERENCE),) + VARIANTS:
            s = plant(changes)
            theta = np.array([s.step(p).observation.tip_angle for _ in range(40)])
            row = np.array([theta[4], theta[9], theta[19], rise_time(theta, c.solver.dt)])
            ref = row if ref is None else ref
            err = " / ".join(f"{e:+.1f} %" for e in 100 * (row / ref - 1))
            print(f"| {p / 1e3:g} kPa | {label} | {np.degrees(row[0]):.2f} | {np.degrees(row[1]):.2f} | "
                  f"{np.degrees(row[2]):.2f} | {row[3]:.3f} | {err if changes is not REFERENCE else 'reference'} |",
                  flush=True)


if __name__ == "__main__":
    main()

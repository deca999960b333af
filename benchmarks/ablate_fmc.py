"""The FMC trainings' set-up, one choice at a time: each variant reverts one setting of rl.Settings
to the earlier (or the paper's plain) choice, trains, and is scored on what matters:

- its own training objective: the mean reward the agent learns from (-1000 e^2 clipped at -1, before
  normalisation), on 8 training references (seeds 2000-2007) through the environment's ramp-in;
- the selection score (objective.py, with its chatter charge) and the test trajectory's error and
  RMS pressure step (in process, no ramp: as Table 5.1);
- the same for the start PI itself, for reference.

    PYTHONPATH=$(ls -d src/*/ | tr '\\n' ':') python benchmarks/ablate_fmc.py [--plant linear] \
        [--algorithm ddpg] [--episodes 20] [--seed 0] [--variants all|none|name,name] [--chatter]

``--variants none`` prints only the start rows: the PI, and the PI as the tanh FMC the actor starts as.

``--chatter`` prints instead the PI's error and RMS pressure step on two validation references and
`test` for a few gains (the basis of objective.CHATTER_DEG_PER_KPA).
"""
import os

import _setup  # noqa: F401  (one thread; the checkout's packages first: benchmarks/_setup.py)

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import platform  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]

from finger_sim import FingerSim  # noqa: E402
from finger_sim.reference import random_training, trajectory_from_spec  # noqa: E402
from fmc_controller import FiniteMemoryController, pi_controller  # noqa: E402
from trainer.objective import VALIDATION_SEEDS, ValidationObjective, closed_loop  # noqa: E402
from trainer.rl import REFERENCE_PI, Settings, make_env, pi_taps, train  # noqa: E402

OWN_SEEDS = tuple(range(2000, 2008))
VARIANTS = {
    "none": None,
    "new set-up": {},
    "actor not delayed": dict(actor_delay=0),
    "actor from zero": dict(actor_init="zero"),
    "actor random (PyTorch)": dict(actor_init="random"),
    "uniform warm-up of 400": dict(warmup="uniform", learning_starts=400),
    "1 update per sample": dict(gradient_steps=1),
    "one rate 3e-3": dict(actor_learning_rate=3e-3, critic_learning_rate=3e-3),
    "actor rate 1e-5": dict(actor_learning_rate=1e-5),
    "actor rate 2e-6": dict(actor_learning_rate=2e-6),
    "sigma 0.05": dict(exploration_sigma=0.05),
    "no reward normalisation": dict(reward_normalisation=False),
    "critic sees errors only": dict(critic_inputs="errors"),
    "earlier set-up (all reverted)": dict(actor_init="random", warmup="uniform", learning_starts=400, gradient_steps=1,
                                          actor_delay=0,
                                          actor_learning_rate=3e-3, critic_learning_rate=3e-3,
                                          exploration_sigma=0.05, reward_normalisation=False,
                                          critic_inputs="errors"),
}

DQN_VARIANTS = {
    "none": None,
    "new set-up": {},
    "epsilon from 0.1": dict(dqn_epsilon_start=0.1),
    "Q rate 1e-5": dict(critic_learning_rate=1e-5),
    "Q rate 1e-5 and epsilon 0.1": dict(critic_learning_rate=1e-5, dqn_epsilon_start=0.1),
    "Q rate 1e-4 and epsilon 0.1": dict(critic_learning_rate=1e-4, dqn_epsilon_start=0.1),
    "scores from zero (hold)": dict(actor_init="zero"),
    "layer random (PyTorch) and uniform warm-up": dict(actor_init="random", warmup="uniform"),
    "hidden layer of 64 (random and uniform warm-up)": dict(dqn_hidden_units=64, actor_init="random", warmup="uniform"),
}
"""FMC-DQN's set-up, one choice at a time (--algorithm dqn): the single layer's scores start as the
PI rounded to the nearest increment (``fmc_policies.set_scores_from_taps``) and it acts
epsilon-greedily with them from the first step; each variant reverts one of those choices."""


def own_objective(controller, settings: Settings, sim) -> float:
    """The mean clipped reward per step on OWN_SEEDS, through the environment (ramp-in) as in training."""
    env = make_env(dataclasses.replace(settings, reward_normalisation=False), sim=sim)
    total, n = 0.0, 0
    for seed in OWN_SEEDS:
        env.reset(options={"reference": random_training(seed, duration=env.episode_steps * env.dt)})
        memory = controller.initial_state()
        theta = env._last.tip_angle
        for k in range(env.episode_steps):
            u, memory = controller.act(memory, theta, [env.target(k), env.target(k + 1)])
            _, reward, done, _, _ = _step_to(env, u)
            theta = env._last.tip_angle
            total, n = total + reward, n + 1
            if done:
                break
    return total / n


def _step_to(env, u):
    """One env step to the absolute pressure u (the controller's), through the env's own bookkeeping."""
    env.u = u
    env.backend.send(u)
    return env.finish_step(env.backend.receive)


def test_figures(controller, sim) -> tuple[float, float]:
    errors, chatter = closed_loop(controller, [trajectory_from_spec("test")], sim.model.config, sim, 400, ramp_in=0.0)
    return errors[0], chatter[0]


def chatter_table(plant: str) -> None:
    settings = Settings(plant=plant, actor_init="zero")
    sim = FingerSim(settings.config())
    cfg = sim.model.config
    refs = {str(s): random_training(s, duration=20.0) for s in (1000, 1003)}
    refs["test"] = trajectory_from_spec("test")
    for name, ref in refs.items():
        for kp, ki in ((2000, 640000), (4000, 640000), (8000, 640000)):
            errors, chatter = closed_loop(pi_controller(kp, ki, cfg.solver.dt, cfg.limits.p_max), [ref], cfg, sim, 400,
                                          ramp_in=0.0 if name == "test" else 1.0)
            print(f"{name:>5}  kp {kp:>6g}  ki {ki:>8g}: error {errors[0]:.3f} deg, RMS pressure step "
                  f"{chatter[0]:.3f} kPa", flush=True)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plant", default="linear", choices=("linear", "physical"))
    ap.add_argument("--algorithm", default="ddpg", choices=("ddpg", "sac", "dqn"))
    ap.add_argument("--episodes", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--variants", default="all")
    ap.add_argument("--chatter", action="store_true")
    args = ap.parse_args()
    print(f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores; plant {args.plant}", flush=True)
    if args.chatter:
        chatter_table(args.plant)
        return
    variants = DQN_VARIANTS if args.algorithm == "dqn" else VARIANTS
    names = [n for n in variants if variants[n] is not None] if args.variants == "all" else \
        [v.strip() for v in args.variants.split(",") if variants.get(v.strip()) is not None]
    base = Settings(plant=args.plant, algorithm=args.algorithm, episodes=args.episodes, seed=args.seed)
    sim = FingerSim(base.config())
    cfg = sim.model.config
    kp, ki = REFERENCE_PI[args.plant]
    pi = pi_controller(kp, ki, cfg.solver.dt, cfg.limits.p_max)
    objective = ValidationObjective(cfg, VALIDATION_SEEDS, cache=ROOT / "runs")
    env = make_env(base, sim=sim)
    tanh_pi = FiniteMemoryController(tuple(t / env.error_unit for t in pi_taps(kp, ki, base)), 0.0, "tanh",
                                     env.action_bound, cfg.limits.p_max)
    starts = [("PI (linear)", pi), ("PI as the tanh FMC the actor starts as", tanh_pi)]
    if args.algorithm == "dqn":
        from trainer.rl import fmc_of, make_model

        starts[1] = ("PI rounded to the increments (DQN)", fmc_of(make_model(base, env), env))
    for label, controller in starts:
        e, c = test_figures(controller, sim)
        print(f"{label:<32} own {own_objective(controller, base, sim):+.4f}  selection "
              f"{objective.score(controller):.4f} deg  test {e:.4f} deg, {c:.3f} kPa", flush=True)
    from fmc_controller import load_weights

    with tempfile.TemporaryDirectory() as tmp:
        for name in names:
            settings = dataclasses.replace(base, **variants[name])
            t0 = time.perf_counter()
            summary = train(settings, Path(tmp), name.replace(" ", "_"), progress=False, floors=objective.floors)
            controller, _ = load_weights(summary["artifact"])
            e, c = test_figures(controller, sim)
            print(f"{name:<32} own {own_objective(controller, base, sim):+.4f}  selection "
                  f"{summary['best']['validation_excess_deg']:.4f} deg  test {e:.4f} deg, {c:.3f} kPa  "
                  f"({summary['env_steps']} + {summary['validation_samples']} validation samples, "
                  f"{time.perf_counter() - t0:.0f} s)", flush=True)


if __name__ == "__main__":
    main()

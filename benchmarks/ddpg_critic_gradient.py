"""Does FMC-DDPG's critic point its actor uphill? The actor's update direction against the true gradient.

DDPG's actor learns only from its critic's slope in the action: its update is the deterministic
policy gradient g = d/dw mean_s Q(s, mu_w(s)) over replay-buffer states. This trains FMC-DDPG as
``trainer rl`` does (the PI start, the actor's delay, the critic seeing the context; no validation
or selection), stops at a few sample counts, and compares that g with the true gradient of the
objective the agent learns from: its mean clipped reward per step on 8 training references through
the ramp-in (``ablate_fmc.own_objective``). That objective is not smooth at the scale of the taps'
steps (a coordinate difference quotient at 1 % of the taps and at 0.5 % disagreed, cosine 0.68), so
the true gradient is a least-squares fit of central differences along random directions at a
radius of 1 % of the taps (its R^2 says how linear the objective is there), in the actor's own units,
and the decisive figure is the objective's change along each direction. Printed per stop:

- the taps, the objective, both gradients, and their cosine (1: the critic knows the way uphill);
- the share of SB3's 256-sample batches whose gradient has a positive cosine with the true one, and
  the cosine of Adam's first steps (about the sign of each component) with it;
- the objective's change after a move of 0.5, 1 and 2 % of the taps' size along each direction.

    PYTHONPATH=$(ls -d src/*/ | tr '\\n' ':') python benchmarks/ddpg_critic_gradient.py \
        [--plant linear|physical] [--seed 0] [--stops 2000 4000 8000] [--batches 200] [--directions 10]
        [--set FIELD=VALUE ...]
    ... ddpg_critic_gradient.py --critics all|NAME,NAME [--plant ...]

``--critics`` compares instead the critics of set-up variants (CRITICS), each trained with the actor
held at the PI (its delay past the stop), against one true gradient at the PI: which choice, if
any, gives a critic that knows the way uphill before the actor follows it.
"""
import os

import _setup  # noqa: F401  (one thread; the checkout's packages first: benchmarks/_setup.py)

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
import torch  # noqa: E402

from ablate_fmc import own_objective  # noqa: E402
from finger_sim import FingerSim  # noqa: E402
from fmc_controller import FiniteMemoryController  # noqa: E402
from trainer.fmc_policies import actor_layer  # noqa: E402
from trainer.rl import Settings, initial_taps, make_env, make_model, sb3_arguments  # noqa: E402


CRITICS = {
    "the set-up": ({}, 2000),
    "the set-up, 8 000 samples": ({}, 8000),
    "sigma 0.15": (dict(exploration_sigma=0.15), 2000),
    "sigma 0.015": (dict(exploration_sigma=0.015), 2000),
    "16 updates a sample": (dict(gradient_steps=16), 2000),
    "critic's rate 1e-4": (dict(critic_learning_rate=1e-4), 2000),
    "critic sees the errors only": (dict(critic_inputs="errors"), 2000),
    "gamma 0.5": (dict(hyperparameters={"gamma": 0.5}), 2000),
    "gamma 0.97": (dict(hyperparameters={"gamma": 0.97}), 2000),
    "critic of 256 x 256": (dict(hyperparameters={"policy_kwargs": {"net_arch": {"pi": [], "qf": [256, 256]}}}), 2000),
}
"""Variants of the critic's set-up (Settings overrides) and the samples each critic learns from."""


def objective_at(taps, settings, env, sim) -> float:
    controller = FiniteMemoryController(tuple(float(t) / env.error_unit for t in taps), 0.0, "tanh",
                                        env.action_bound, env.p_max)
    return own_objective(controller, settings, sim)


def change_along(direction, share, taps, j0, settings, env, sim) -> float:
    """The objective's change after a move of ``share`` of the taps' size along ``direction``."""
    step = share * np.linalg.norm(taps) * np.asarray(direction) / np.linalg.norm(direction)
    return objective_at(taps + step, settings, env, sim) - j0


def true_gradient(taps, radius, directions, settings, env, sim, rng) -> tuple[np.ndarray, float]:
    """The least-squares gradient of central differences along random unit directions at ``radius``,
    and the fit's R^2."""
    taps = np.asarray(taps, float)
    d = rng.standard_normal((directions, len(taps)))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    slopes = np.array([(objective_at(taps + radius * u, settings, env, sim)
                        - objective_at(taps - radius * u, settings, env, sim)) / (2 * radius) for u in d])
    g, *_ = np.linalg.lstsq(d, slopes, rcond=None)
    residual = slopes - d @ g
    r2 = 1.0 - float(residual @ residual) / float(slopes @ slopes) if slopes @ slopes > 0 else float("nan")
    return g, r2


def policy_gradient(model, observations: torch.Tensor) -> np.ndarray:
    """The ascent direction of DDPG's actor loss, -Q1(s, mu(s)) averaged over ``observations``."""
    layer = actor_layer(model)
    layer.weight.grad = None
    q = model.critic.q1_forward(observations, model.actor(observations))
    q.mean().backward()
    g = layer.weight.grad.detach().numpy().ravel().copy()
    layer.weight.grad = None
    model.critic.zero_grad(set_to_none=True)
    return g


def constant_slope_gradient(model, observations: torch.Tensor) -> tuple[np.ndarray, float]:
    """What the policy gradient would be if the critic's slope in the action were one constant, its
    mean c over ``observations``: c E[tanh'(w . e) e], the mean error through the actor. A slope that
    the noise does not pin down, times the errors' nonzero mean, moves every tap one way."""
    obs = observations.clone()
    action = model.actor(obs).detach().requires_grad_(True)
    q = model.critic.q1_forward(obs, action)
    (slope,) = torch.autograd.grad(q.sum(), action)
    c = float(slope.mean())
    errors = obs[:, :actor_layer(model).weight.shape[1]]
    through = (1.0 - action.detach() ** 2) * errors
    return c * through.mean(0).numpy(), c


def cosine(a, b) -> float:
    na, nb = np.linalg.norm(a), np.linalg.norm(b)
    return float(a @ b / (na * nb)) if na > 0 and nb > 0 else float("nan")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--plant", default="linear", choices=("linear", "physical"))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--stops", type=int, nargs="+", default=[2000, 4000, 8000], help="sample counts to stop at")
    ap.add_argument("--batches", type=int, default=200, help="256-sample batches drawn for the batch statistics")
    ap.add_argument("--directions", type=int, default=10, help="random directions of the true gradient's fit (0: only the objective at each stop)")
    ap.add_argument("--critics", default="", help="'all' or names of CRITICS: compare their critics at the PI")
    ap.add_argument("--critic-seeds", type=int, nargs="+", help="--critics: train each critic with these seeds "
                    "(default: --seed), against the one true gradient")
    ap.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                    help="a field of trainer.rl.Settings for the training (VALUE in JSON), e.g. actor_learning_rate=2e-6")
    args = ap.parse_args()
    overrides = {}
    for item in args.set:
        field, _, value = item.partition("=")
        try:
            overrides[field] = json.loads(value)
        except json.JSONDecodeError:
            raise SystemExit(f"--set {item}: VALUE must be JSON (a number, a string in quotes, ...)")
    unknown = sorted(set(overrides) - {f.name for f in dataclasses.fields(Settings)})
    if unknown:
        raise SystemExit(f"--set {unknown[0]}: not a field of trainer.rl.Settings")
    settings = Settings(kind="fmc", algorithm="ddpg", plant=args.plant, seed=args.seed, **overrides)
    if args.critics:
        compare_critics(settings, args)
        return
    print(f"{platform.machine()}, {os.cpu_count()} cores, one thread; plant {args.plant}, seed {args.seed}; "
          f"FMC-DDPG as trained (actor rate {sb3_arguments(settings)['actor_learning_rate']:g}, "
          f"actor delay {settings.actor_delay}, sigma {settings.exploration_sigma}, {settings.gradient_steps} updates a sample)",
          flush=True)
    torch.manual_seed(args.seed)
    sim = FingerSim(settings.config())
    env = make_env(settings, sim=sim)
    model = make_model(settings, env)
    rng = np.random.default_rng(args.seed)
    for stop in sorted(args.stops):
        t0 = time.perf_counter()
        model.learn(total_timesteps=stop - model.num_timesteps, reset_num_timesteps=False)
        train_s = time.perf_counter() - t0
        taps = actor_layer(model).weight.detach().numpy().ravel().astype(float)
        buffer = model.replay_buffer
        size = buffer.size()
        obs = torch.as_tensor(buffer.observations[:size, 0], dtype=torch.float32)
        g_dpg = policy_gradient(model, obs)
        g_const, slope = constant_slope_gradient(model, obs)
        batch_cos = []
        t1 = time.perf_counter()
        j0 = objective_at(taps, settings, env, sim)
        fmt = lambda v: "[" + ", ".join(f"{x:+.3e}" for x in v) + "]"  # noqa: E731
        if args.directions == 0:  # the objective along the training only
            print(f"\n## after {stop} samples ({train_s:.0f} s of training): taps {fmt(taps)}, own objective "
                  f"{j0:+.6f}; the critic's gradient {fmt(g_dpg)}", flush=True)
            continue
        radius = 0.01 * float(np.linalg.norm(taps) or 1e-3)
        g_true, r2 = true_gradient(taps, radius, args.directions, settings, env, sim, rng)
        for _ in range(args.batches):
            idx = rng.integers(0, size, 256)
            batch_cos.append(cosine(policy_gradient(model, obs[idx]), g_true))
        batch_cos = np.array(batch_cos)
        moves = {share: (change_along(g_dpg, share, taps, j0, settings, env, sim),
                         change_along(g_true, share, taps, j0, settings, env, sim)) for share in (0.005, 0.01, 0.02)}
        print(f"\n## after {stop} samples ({train_s:.0f} s of training, {time.perf_counter() - t1:.0f} s of "
              f"finite differences)")
        print(f"taps (actor units)       {fmt(taps)}")
        print(f"own objective            {j0:+.6f}")
        print(f"true gradient            {fmt(g_true)}  (fit at radius {radius:.1e}, {args.directions} directions, "
              f"R^2 {r2:.3f})")
        print(f"critic's gradient        {fmt(g_dpg)}  over the buffer's {size} states")
        print(f"cosine, critic vs true   {cosine(g_dpg, g_true):+.3f}; Adam's sign step vs true "
              f"{cosine(np.sign(g_dpg), g_true):+.3f}")
        print(f"the critic's mean slope  {slope:+.3e} per unit action; the gradient it alone would give has cosine "
              f"{cosine(g_dpg, g_const):+.3f} with the critic's")
        print(f"256-sample batches       {np.mean(batch_cos > 0) * 100:.0f} % uphill; their cosine median "
              f"{np.median(batch_cos):+.3f}, 10-90 % [{np.quantile(batch_cos, 0.1):+.3f}, "
              f"{np.quantile(batch_cos, 0.9):+.3f}]")
        for share, (by_critic, by_true) in moves.items():
            print(f"a move of {share * 100:g} % of the taps along the critic's: {by_critic:+.3e}; along the true "
                  f"gradient: {by_true:+.3e}", flush=True)


def compare_critics(base: Settings, args) -> None:
    names = list(CRITICS) if args.critics == "all" else [n.strip() for n in args.critics.split(",")]
    unknown = [n for n in names if n not in CRITICS]
    if unknown:
        raise SystemExit(f"--critics: {unknown[0]!r} is not one of {', '.join(CRITICS)}")
    print(f"{platform.machine()}, {os.cpu_count()} cores, one thread; plant {args.plant}, seed {args.seed}; "
          f"FMC-DDPG's critics with the actor held at the PI", flush=True)
    sim = FingerSim(base.config())
    env = make_env(base, sim=sim)
    rng = np.random.default_rng(args.seed)
    taps = np.asarray(initial_taps(base), np.float32).astype(float)  # as the actor holds them
    t0 = time.perf_counter()
    j0 = objective_at(taps, base, env, sim)
    radius = 0.01 * float(np.linalg.norm(taps))
    g_true, r2 = true_gradient(taps, radius, args.directions, base, env, sim, rng)
    j_true = change_along(g_true, 0.01, taps, j0, base, env, sim)
    print(f"the PI's taps {np.round(taps, 5).tolist()}; own objective {j0:+.6f}; true gradient "
          f"{np.round(g_true, 4).tolist()} (radius {radius:.1e}, R^2 {r2:.3f}; {time.perf_counter() - t0:.0f} s); "
          f"a 1 % move along it: {j_true:+.3e}", flush=True)
    print("\n| critic | seed | samples | cosine with the true gradient | Adam's sign step | batches uphill | "
          "a 1 % move along it | mean slope; its share (cosine) | s |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for name, seed in [(n, s) for n in names for s in (args.critic_seeds or [args.seed])]:
        overrides, samples = CRITICS[name]
        settings = dataclasses.replace(base, actor_delay=samples + 1, seed=seed, **overrides)
        t0 = time.perf_counter()
        torch.manual_seed(seed)
        train_env = make_env(settings, sim=sim)
        model = make_model(settings, train_env)
        model.learn(total_timesteps=samples)
        size = model.replay_buffer.size()
        obs = torch.as_tensor(model.replay_buffer.observations[:size, 0], dtype=torch.float32)
        g = policy_gradient(model, obs)
        g_const, slope = constant_slope_gradient(model, obs)
        batches = np.array([cosine(policy_gradient(model, obs[rng.integers(0, size, 256)]), g_true)
                            for _ in range(args.batches)])
        move = change_along(g, 0.01, taps, j0, base, env, sim)
        print(f"| {name} | {seed} | {samples} | {cosine(g, g_true):+.3f} | {cosine(np.sign(g), g_true):+.3f} | "
              f"{np.mean(batches > 0) * 100:.0f} % | {move:+.3e} | {slope:+.2e}; {cosine(g, g_const):+.2f} | "
              f"{time.perf_counter() - t0:.0f} |", flush=True)


if __name__ == "__main__":
    main()

"""`trainer`: train the finger's controllers (FMCs, plain RL, the LSTM, the PI, the direct FMC).

    trainer fmc --algorithm ddpg --name fmc_ddpg          # FMC-DDPG, in process, runs/fmc_ddpg/
    trainer fmc --algorithm ddpg --backend topics --namespaces /finger_0 /finger_1   # over DDS
    trainer baseline --algorithm sac                      # the paper's plain RL controller
    trainer lstm --samples 20000                          # LSTM inverse model (samples also as a bag)
    trainer pi                                            # PI gains by grid search
    trainer direct                                        # the best FMC of the class by gradients (or CMA-ES), no RL

The whole reproduction (training, evaluation in the ROS graph, the report) is `finger reproduce`.

Every training writes runs/<name>/: the controller file (written whenever a better one is
found, so Ctrl-C keeps the best so far), curve.csv, summary.json and TensorBoard logs (tb/:
`tensorboard --logdir runs`).
"""
from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path

from finger_common.run_spec import RUN_NAME_RE
from finger_common.settings import add_arguments, from_arguments


def run_name(text: str) -> str:
    """An argparse type: a name that stays a folder inside --out (no '/', no '..')."""
    if not RUN_NAME_RE.match(text):
        raise argparse.ArgumentTypeError(f"{text!r} is not a run name (letters, digits, '_', '.', '-'; it names "
                                         f"a folder under --out)")
    return text


def positive_int(text: str) -> int:
    """An argparse type: a whole number >= 1."""
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number >= 1")
    return value


def _hyperparameters(pairs) -> dict:
    out = {}
    for pair in pairs or []:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise SystemExit(f"trainer: --set takes KEY=VALUE (an SB3 argument), got {pair!r}")
        try:
            out[key] = json.loads(value)
        except json.JSONDecodeError:
            out[key] = value
    return out


def cmd_rl(args, kind: str) -> int:
    from .rl import Settings, env_arguments, train

    try:
        settings = from_arguments(Settings, args, kind=kind, hyperparameters=_hyperparameters(args.set))
    except ValueError as exc:
        print(f"trainer: {exc}", file=sys.stderr)
        return 2
    env = None
    if args.backend == "topics":
        from .topic_backend import make_topic_vec_env

        if not args.namespaces:
            print("trainer: --backend topics needs --namespaces of running finger_sim nodes", file=sys.stderr)
            return 2
        try:
            env = make_topic_vec_env(args.namespaces, **env_arguments(settings))
        except TimeoutError as exc:  # no simulator there: the user's setup, not a crash
            print(f"trainer: {exc}", file=sys.stderr)
            return 2
    name = args.name or f"{kind}_{args.algorithm}"
    summary = train(settings, args.out, name, env=env, progress=not args.no_progress)
    best = summary["best"]
    print(f"{settings.label}: {summary['episodes_run']} episodes, {summary['wall_time_s']:.0f} s; best at episode "
          f"{best.get('episode')} ({best.get('wall_time_s')} s): validation error in excess of the oracle's "
          f"{best.get('validation_excess_deg', float('nan')):.3f} deg -> {summary['artifact']}"
          + (" (interrupted: the best so far is kept)" if summary["interrupted"] else ""))
    return 130 if summary["interrupted"] else 0


def cmd_pi(args) -> int:
    from .pi_tuning import tune_pi, write_pi

    result = tune_pi(progress=lambda i, n: print(f"\rPI grid {i}/{n}", end="", flush=True), cache=args.out,
                     workers=args.workers)
    print()
    files = write_pi(result, args.out / (args.name or "pi"))
    b = result["best"]
    print(f"PI: kp = {b['kp']:g} Pa/rad, ki = {b['ki']:g} Pa/(rad s): {b['validation_excess_deg']:.4f} deg in excess of the "
          f"oracle's on the validation references ({result['wall_time_s']:.0f} s; {result['stopped']} of "
          f"{result['evaluations']} pairs stopped once they could not win) -> {files['weights']}, {files['params']}")
    return 0


def cmd_direct(args) -> int:
    from .direct import DirectSettings, optimise, optimise_by_gradient, shipped_pi_gains, write_direct

    try:
        settings = from_arguments(DirectSettings, args)
    except ValueError as exc:
        print(f"trainer direct: {exc}", file=sys.stderr)
        return 2
    kp, ki = settings.kp, settings.ki
    if kp is None or ki is None:
        shipped_kp, shipped_ki = shipped_pi_gains()
        kp, ki = shipped_kp if kp is None else kp, shipped_ki if ki is None else ki

    def progress(row):
        print(f"generation {row['generation']}: {row['evaluations']} evaluations, best {row['best_deg']:.4f} deg "
              f"(this generation {row['generation_best_deg']:.4f}), {row['wall_time_s']:.0f} s", flush=True)

    def step(row):
        print(f"evaluation {row['evaluation']}: {settings.cost} {row['cost']:.4g}", flush=True)

    if settings.method == "adjoint":
        result = optimise_by_gradient(kp, ki, settings.iterations, progress=step, cache=args.out,
                                      workers=settings.workers, cost=settings.cost)
    else:
        result = optimise(kp, ki, settings.evaluations, settings.workers, settings.seed, progress=progress,
                          cache=args.out)
    files = write_direct(result, args.out / (args.name or "fmc_direct"))
    how = "gradient" if settings.method == "adjoint" else "CMA-ES"
    print(f"FMC, direct ({how}): validation excess {result['validation_excess_deg']:.4f} deg (the PI it started from "
          f"{result['start_validation_excess_deg']:.4f}), {result['evaluations']} evaluations, {result['wall_time_s']:.0f} s "
          f"-> {files['weights']}")
    return 0


def cmd_arx(args) -> int:
    from finger_sim.config import plant_config
    from fmc_controller import pi_controller

    from .arx import ArxSettings, model_based_fmc, on_test, write_arx
    from .direct import shipped_pi_gains

    try:
        settings = from_arguments(ArxSettings, args)
        result = model_based_fmc(settings)
    except ValueError as exc:
        print(f"trainer arx: {exc}", file=sys.stderr)
        return 2
    files = write_arx(result, args.out / (args.name or "fmc_arx"))
    for f in result["fits"]:
        print(f"ARX (na {f['na']}, nb {f['nb']}) on {settings.samples} samples: one-step RMS {f['one_step_rms_deg']:.3f} "
              f"deg, free run {f['free_run_mean_abs_deg']:.3f} deg, {f['static_gain_deg_per_kpa']:.2f} deg/kPa")
    print(f"FMC tuned on {'the worst of them' if settings.robust else 'it'}: model cost {result['model_cost_deg']:.4f} deg (the PI {result['start_model_cost_deg']:.4f}), "
          f"{result['evaluations']} evaluations, {result['wall_time_s']:.0f} s -> {files['weights']}")
    config = plant_config(settings.plant)
    error, step = on_test(result["controller"], config)
    pi_error, pi_step = on_test(pi_controller(*shipped_pi_gains(), config.solver.dt, config.limits.p_max), config)
    print(f"on test ({settings.plant} plant): {error:.4f} deg, RMS pressure step {step:.3f} kPa; "
          f"the shipped PI {pi_error:.4f} deg, {pi_step:.3f} kPa")
    return 0


def cmd_lstm(args, argv) -> int:
    from .lstm import LstmSettings, train

    try:
        settings = from_arguments(LstmSettings, args)
    except ValueError as exc:
        print(f"trainer lstm: {exc}", file=sys.stderr)
        return 2
    folder = args.out / (args.name or "lstm")
    train(settings, folder / "model", folder / "samples_bag", command="trainer " + shlex.join(argv))
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="trainer", description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="command", required=True)
    from .arx import ArxSettings
    from .direct import DirectSettings
    from .lstm import LstmSettings
    from .rl import Settings

    def command(name: str, help_: str, settings=None, name_help: str | None = None, skip=()):
        """A subcommand: its settings' options (every field of the dataclass), --name and --out."""
        p = sub.add_parser(name, help=help_)
        if settings is not None:
            add_arguments(p, settings, skip=skip)
        p.add_argument("--name", type=run_name, help=name_help)
        p.add_argument("--out", type=Path, default=Path("runs"))
        return p

    for kind, help_ in (("fmc", "a finite memory controller (the paper's Algorithms 1-3)"),
                        ("baseline", "one of the paper's plain RL controllers (three-layer networks)")):
        p = command(kind, help_, Settings, "run name: runs/<name>/ (default <kind>_<algorithm>)",
                    skip=("kind", "hyperparameters"))  # every setting of a training
        p.add_argument("--set", nargs="*", metavar="KEY=VALUE", help="override an SB3 argument, e.g. gamma=0.95")
        p.add_argument("--backend", choices=["inprocess", "topics"], default="inprocess")
        p.add_argument("--namespaces", nargs="*", help="--backend topics: namespaces of running finger_sim nodes")
        p.add_argument("--no-progress", action="store_true", help="no progress bar")
        p.set_defaults(func=lambda a, k=("fmc" if kind == "fmc" else "rl"): cmd_rl(a, k))
    p = command("pi", "tune the PI gains on the training family")
    p.add_argument("--workers", type=positive_int, default=1,
                   help="processes scoring the grid's pairs side by side (the same table as one; default 1)")
    p.set_defaults(func=cmd_pi)
    command("direct", "the best FMC of the FMC-DDPG's class: by the exact gradient through the plant, or CMA-ES",
            DirectSettings).set_defaults(func=cmd_direct)
    command("arx", "the model-based baseline of the 400-sample claim: an ARX model fitted to a training's first "
                   "samples, the FMC tuned on it", ArxSettings).set_defaults(func=cmd_arx)
    p = command("lstm", "collect samples and train the LSTM inverse model", LstmSettings,
                "run name: runs/<name>/model and runs/<name>/samples_bag (default lstm)")
    argv = sys.argv[1:] if argv is None else list(argv)
    p.set_defaults(func=lambda a: cmd_lstm(a, argv))
    args = ap.parse_args(argv)
    try:
        return args.func(args)
    except KeyboardInterrupt:
        print("trainer: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())

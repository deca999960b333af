"""`finger reproduce`: the paper's results from scratch, judged from bags.

1. trains, with fixed seeds, in process: the PI (grid search), the LSTM inverse model (its
   samples also recorded as a bag), the FMCs with DDPG, DQN and SAC, the FMC of the same class
   found directly by CMA-ES, and the plain RL controllers with DDPG, DQN and SAC ->
   runs/<name>/<key>/ (the feasibility oracle, the floor row, needs no training);
2. runs every controller on the test trajectory and on the stress one in the ROS graph
   (`finger run`: one process per node over DDS, lockstep, recorded) -> bags/<name>/<key>/ and
   bags/<name>/stress/<key>/;
3. writes the report from those bags and the training curves -> results/<name>/report.md
   (Table 5.1 beside the paper's column, Fig. 1.1, 5.3-5.10).

``--quick`` uses tiny budgets (a smoke test of a few minutes: the numbers mean nothing).
"""
from __future__ import annotations

import csv
import datetime
import json
import os
import platform
import shutil
import subprocess
import sys
import time
from pathlib import Path

PAPER = {  # Table 5.1, average tracking error [deg]; the oracle, the direct FMC and plain RL are not in it
    "oracle": ("Feasibility oracle (floor)", None),
    "pi": ("PI controller", 0.05369), "lstm_open": ("Open-loop LSTM-based", 2.02744),
    "lstm_closed": ("Closed-loop LSTM-based", 0.02454), "fmc_sac": ("FMC, SAC algorithm", 0.75345),
    "fmc_dqn": ("FMC, DQN algorithm", 0.25283), "fmc_ddpg": ("FMC, DDPG algorithm", 0.00154),
    "fmc_direct": ("FMC, direct optimisation (CMA-ES)", None),
    "rl_ddpg": ("DDPG (plain RL)", None), "rl_dqn": ("DQN (plain RL)", None), "rl_sac": ("SAC (plain RL)", None),
}
ORDER = list(PAPER)
BUDGETS = {
    "full": dict(pi_grid=None, pi_seeds=(0, 1, 2, 3), lstm_samples=20000, lstm_epochs=1000,
                 fmc_episodes=dict(ddpg=60, dqn=60, sac=60), rl_episodes=dict(ddpg=60, dqn=60, sac=60),
                 direct_evaluations=160),
    "quick": dict(pi_grid=((5e3, 1e4, 2e4), (1.6e6, 3.2e6, 6.4e6)), pi_seeds=(0,), lstm_samples=1200,
                  lstm_epochs=15, fmc_episodes=dict(ddpg=2, dqn=2, sac=2), rl_episodes=dict(ddpg=2, dqn=2, sac=2),
                  direct_evaluations=4),
}


def _say(message: str) -> None:
    print(f"[reproduce {time.strftime('%H:%M:%S')}] {message}", flush=True)


def _train_pi(folder: Path, budget: dict) -> dict:
    from trainer.pi_tuning import KI, KP, tune_pi, write_pi

    kp, ki = budget["pi_grid"] or (KP, KI)
    result = tune_pi(kp, ki, budget["pi_seeds"])
    files = write_pi(result, folder)
    b = result["best"]
    (folder / "summary.json").write_text(json.dumps(result, indent=2) + "\n")
    return dict(file=files["params"], training=dict(
        samples=result["samples"], episodes=result["evaluations"] * len(result["seeds"]),
        wall_time_s=result["wall_time_s"], algorithm="grid search of (kp, ki) on the training family",
        note=f"kp {b['kp']:g} Pa/rad, ki {b['ki']:g} Pa/(rad s); {result['evaluations']} gain pairs x "
             f"{len(result['seeds'])} references of 400 steps"))


def _train_direct(folder: Path, budget: dict, seed: int, pi: dict | None) -> dict:
    """CMA-ES from this run's PI (or the shipped one) on the validation objective of the RL rows."""
    from trainer.direct import optimise, shipped_pi_gains, write_direct

    if pi is not None:
        gains = json.loads((Path(pi["file"]).parent / "summary.json").read_text())["best"]
        kp, ki = gains["kp"], gains["ki"]
    else:
        kp, ki = shipped_pi_gains()
    result = optimise(kp, ki, budget["direct_evaluations"], workers=min(2, os.cpu_count() or 1), seed=seed)
    files = write_direct(result, folder)
    return dict(file=files["weights"], training=dict(
        samples=result["samples"], episodes=result["evaluations"] * len(result["validation_seeds"]),
        wall_time_s=result["wall_time_s"], algorithm="CMA-ES on the validation objective (no RL)",
        note=f"{result['evaluations']} evaluations from the PI (kp {kp:g}, ki {ki:g}): validation "
             f"{result['start_validation_deg']:.4f} -> {result['validation_deg']:.4f} deg"))


def _train_lstm(folder: Path, budget: dict, seed: int) -> dict:
    from lstm_controller.train import main as lstm_main

    shutil.rmtree(folder / "samples_bag", ignore_errors=True)
    code = lstm_main(["--samples", str(budget["lstm_samples"]), "--epochs", str(budget["lstm_epochs"]),
                      "--seed", str(seed), "--out", str(folder / "model"), "--bag", str(folder / "samples_bag"),
                      "--no-eval"])
    if code != 0:
        raise RuntimeError(f"LSTM training failed (exit {code})")
    prov = json.loads((folder / "model" / "model.json").read_text())["provenance"]
    training = dict(samples=prov["samples"], episodes=prov["episodes"], wall_time_s=prov["wall_time_s"]["total"],
                    algorithm="LSTM inverse model, Adam, early stopping",
                    note=f"{prov['epochs']} epochs, best {prov['best_epoch']}; samples in {folder / 'samples_bag'}")
    return dict(file=folder / "model", training=training)


def _train_rl(runs: Path, key: str, kind: str, algorithm: str, episodes: int, seed: int) -> dict:
    from trainer.rl import Settings, train

    summary = train(Settings(kind=kind, algorithm=algorithm, episodes=episodes, seed=seed), runs, key,
                    progress=sys.stderr.isatty())
    if summary["interrupted"]:  # its best so far stays in its folder, but the reproduction stops here
        raise KeyboardInterrupt
    best = summary["best"]
    training = dict(samples=best["env_steps"], episodes=best["episode"], wall_time_s=best["wall_time_s"],
                    algorithm=summary["provenance"]["algorithm"],
                    note=f"best of {summary['episodes_run']} episodes ({summary['env_steps']} samples, "
                         f"{summary['wall_time_s']:.0f} s in all), kept by validation error")
    return dict(file=Path(summary["artifact"]), training=training, curve=runs / key / "curve.csv")


def _evaluate(key: str, controller_file: Path | None, bags: Path, results: Path, trajectory: str = "test") -> Path:
    """`finger run` of one controller on a reference ('test' or 'stress'); returns its bag."""
    choice = {"pi": "pi", "lstm_open": "lstm_open", "lstm_closed": "lstm_closed", "oracle": "oracle"}.get(
        key, "fmc" if key.startswith("fmc_") else "rl")
    if trajectory != "test":
        bags, results = bags / trajectory, results / trajectory
    bag = bags / key
    shutil.rmtree(bag, ignore_errors=True)
    given = [] if controller_file is None else ["--controller-file", str(controller_file)]
    cmd = [sys.executable, "-m", "finger_bringup.cli", "run", "--controller", choice, *given, "--trajectory",
           trajectory, "--name", key, "--bags", str(bags), "--out", str(results / "runs" / key)]
    _say("  " + " ".join(cmd[2:]))
    done = subprocess.run(cmd, capture_output=True, text=True)
    if done.returncode != 0:
        raise RuntimeError(f"evaluation run of {key} failed (exit {done.returncode}):\n{done.stderr.strip()[-2000:]}")
    return bag


def _curve(path: Path) -> list[float]:
    with path.open() as f:
        return [float(row["mean_episode_reward"]) for row in csv.DictReader(f)]


def reproduce(name: str | None = None, quick: bool = False, runs: Path = Path("runs"), bags: Path = Path("bags"),
              results: Path = Path("results"), seed: int = 0, only=None, reuse: bool = False) -> int:
    from .report import write_report

    budget_name = "quick" if quick else "full"
    budget = BUDGETS[budget_name]
    name = name or ("reproduce_quick" if quick else "reproduce")
    keys = [k for k in ORDER if not only or k in only]
    unknown = sorted(set(only or []) - set(ORDER))
    if unknown:
        print(f"finger reproduce: unknown controllers {', '.join(unknown)}; choose from {', '.join(ORDER)}",
              file=sys.stderr)
        return 2
    runs, bags, results = Path(runs) / name, Path(bags) / name, Path(results) / name
    for d in (runs, bags, results):
        d.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    trained: dict[str, dict] = {}
    cache = runs / "trained.json"
    if reuse and cache.is_file():
        trained = {k: dict(v, file=v["file"] and Path(v["file"]), **({"curve": Path(v["curve"])} if v.get("curve") else {}))
                   for k, v in json.loads(cache.read_text()).items()}
    _say(f"{name}: budget {budget_name}, seed {seed}, controllers {', '.join(keys)}")
    try:
        for key in keys:
            if key in trained:
                continue
            _say(f"training {key}")
            if key == "oracle":
                trained[key] = dict(file=None, training={})
            elif key == "pi":
                trained[key] = _train_pi(runs / "pi", budget)
            elif key == "fmc_direct":
                trained[key] = _train_direct(runs / "fmc_direct", budget, seed, trained.get("pi"))
            elif key in ("lstm_open", "lstm_closed"):
                if "lstm" not in trained:
                    trained["lstm"] = _train_lstm(runs / "lstm", budget, seed)
                trained[key] = trained["lstm"]
            else:
                kind, algorithm = key.split("_")
                episodes = budget["fmc_episodes" if kind == "fmc" else "rl_episodes"][algorithm]
                trained[key] = _train_rl(runs, key, kind, algorithm, episodes, seed)
            _say(f"  {key}: {trained[key]['training']}")
            cache.write_text(json.dumps(trained, indent=2, default=str) + "\n")
        controllers, curves = [], {}
        for key in keys:
            _say(f"evaluating {key} in the ROS graph")
            bag = _evaluate(key, trained[key]["file"], bags, results)
            stress_bag = _evaluate(key, trained[key]["file"], bags, results, "stress")
            label, paper = PAPER[key]
            controllers.append(dict(key=key, label=label, bag=bag, stress_bag=stress_bag, paper=paper,
                                    training=trained[key]["training"]))
            if trained[key].get("curve"):
                kind, algorithm = key.split("_")
                curves[f"FMC-{algorithm.upper()}" if kind == "fmc" else algorithm.upper()] = _curve(trained[key]["curve"])
    except KeyboardInterrupt:
        _say("interrupted: trainings so far are kept in " + str(runs))
        return 130
    meta = dict(run=name, budget=budget_name, seed=seed, command="finger reproduce" + (" --quick" if quick else ""),
                date=datetime.datetime.now().isoformat(timespec="seconds"), git_commit=_git_commit(),
                machine=f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
                        f"python {platform.python_version()}",
                wall_time_s=round(time.perf_counter() - t0, 1), runs=str(runs), bags=str(bags))
    report = write_report(results, controllers, curves, meta, discussion=_ranking(controllers) + _discussion(budget_name))
    _append_animation(report, bags, [c["key"] for c in controllers])
    _say(f"wrote {report} ({time.perf_counter() - t0:.0f} s in all)")
    return 0


def _append_animation(report: Path, bags: Path, keys: list[str]) -> None:
    """The deforming finger of the best-ranked FMC run (else the first run), rendered from its bag."""
    from .animate import animate

    key = next((k for k in ("fmc_ddpg", "lstm_closed", "pi") if k in keys), keys[0] if keys else None)
    if key is None:
        return
    out = report.parent / f"animation_{key}.gif"
    info = animate(bags / key, out, fps=10, speed=2.0)
    with report.open("a") as f:
        f.write(f"\n## Animation\n\n![{key}]({out.name})\n\nThe finger under `{key}` on the test trajectory, "
                f"rendered from its bag `{bags / key}` by `finger animate` ({info['frames']} frames, twice real "
                f"time).\n")


def install_defaults(runs: Path, source: Path = Path(".")) -> list[Path]:
    """Copy a finished run's trained files over the shipped defaults of the source tree (then
    re-run scripts/bootstrap.sh to install them). Their provenance travels inside each file."""
    runs, source = Path(runs), Path(source)
    if not (source / "src" / "fmc_controller").is_dir():
        raise ValueError(f"{source.resolve()} is not the repository root (no src/fmc_controller)")
    written = []
    weights = source / "src" / "fmc_controller" / "weights"
    for key, target in (("fmc_ddpg", weights / "default.yaml"), ("fmc_dqn", weights / "fmc_dqn.yaml"),
                        ("fmc_sac", weights / "fmc_sac.yaml"), ("fmc_direct", weights / "fmc_direct.yaml")):
        if (runs / key / f"{key}.yaml").is_file():
            shutil.copyfile(runs / key / f"{key}.yaml", target)
            written.append(target)
    if (runs / "lstm" / "model" / "model.json").is_file():
        target = source / "src" / "lstm_controller" / "models" / "default"
        shutil.rmtree(target, ignore_errors=True)
        shutil.copytree(runs / "lstm" / "model", target)
        written.append(target)
    for algorithm in ("ddpg", "dqn", "sac"):
        if (runs / f"rl_{algorithm}" / f"rl_{algorithm}" / "policy.json").is_file():
            target = source / "src" / "trainer" / "policies" / algorithm
            shutil.rmtree(target, ignore_errors=True)
            shutil.copytree(runs / f"rl_{algorithm}" / f"rl_{algorithm}", target)
            written.append(target)
    if (runs / "pi" / "pi_controller.yaml").is_file():
        target = source / "src" / "finger_bringup" / "config" / "pi_controller.yaml"
        shutil.copyfile(runs / "pi" / "pi_controller.yaml", target)
        written.append(target)
    return written


def _ranking(controllers: list[dict]) -> str:
    """Our ranking beside the paper's, from the bags (what the table says, in one line each)."""
    from .evaluate import read_run
    from .metrics import tracking_metrics

    ours = []
    for c in controllers:
        r = read_run(c["bag"])
        ours.append((tracking_metrics(r.t, r.theta, r.theta_ref)["mean_abs_deg"], c["label"], c["paper"]))
    ours.sort()
    paper = sorted((p, label) for _, label, p in ours if p is not None)
    lines = ["- **Ranking, ours** (average error, best first): "
             + ", ".join(f"{label} {e:.3f}" for e, label, _ in ours) + ".",
             "- **Ranking, paper** (Table 5.1): " + ", ".join(f"{label} {p:.5f}" for p, label in paper) + "."]
    return "\n".join(lines) + "\n"


def _git_commit() -> str:
    try:
        return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                              check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def _discussion(budget: str) -> str:
    text = DISCUSSION
    if budget == "quick":
        text = ("**This is a --quick run: tiny training budgets, a smoke test of the pipeline; its numbers say "
                "nothing about the controllers.**\n\n") + text
    return text


DISCUSSION = """\
- **The plant is not SOFA's finger.** Ours is a 2-D plane-strain FEM section (docs/simulator.md)
  with its own stiffness, damping and pressure range (0-25 kPa, 0-97 deg), stepped at 0.05 s; the
  paper's is SOFA's 3-D PneuNet. Absolute errors cannot match; the ranking is what can be compared.
- **The test trajectory is ours** (finger_sim.reference.test_trajectory: slow rise, plateau, slow
  and fast sines, fast steps), not the paper's Fig. 5.2, which is not given numerically. Its fast
  steps are faster than the finger can follow, so every controller has an irreducible error there
  and the maximum errors are set by those steps and by the start from rest.
- **Selection.** The FMCs and the plain RL controllers are kept by their validation error on fixed
  training-family references (not the paper's best mean episode reward, which on randomly drawn
  references mostly picks the easiest reference); the paper's rule is `--selection episode`.
- **Budgets.** 60 episodes per RL training (the paper's Fig. 1.1 shows 250 for the plain RL
  controllers): what fits this 2-core machine in minutes per controller.
- **Reward.** The agents learn from the paper's squared error clipped at -1 per step (|e| > 1.8 deg):
  unclipped, the critic's regression is dominated by the large errors of transients no controller
  avoids (measured on FMC-DDPG: 1.3-1.4 deg unclipped, 0.82-0.84 deg clipped at -1, PI 0.70 deg, on
  the test trajectory in process). The curves show the paper's unclipped reward. A squared error
  still weighs the hard, fast segments most, while Table 5.1 averages |e|: the learned FMCs beat the
  PI on the hardest training references and lose on the easy ones (measured per reference), and
  they carry less integral action than the PI (their weights sum to about half the PI's -ki dt).
- **FMC with DQN** exports a discrete FMC (argmax over per-increment linear scores); **FMC with SAC**
  has the paper's linear mean, squashed by SB3's tanh into the action bound.
"""


def main(argv=None) -> int:
    """`finger reproduce [--quick] ...`; ``--install-defaults`` copies a finished run over the shipped files."""
    import argparse

    ap = argparse.ArgumentParser(prog="finger reproduce", description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="tiny budgets: a smoke test of a few minutes")
    ap.add_argument("--name", help="run name (default reproduce or reproduce_quick)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=Path("runs"))
    ap.add_argument("--bags", type=Path, default=Path("bags"))
    ap.add_argument("--results", type=Path, default=Path("results"))
    ap.add_argument("--only", nargs="*", help="only these controllers (keys as in the report: pi, fmc_ddpg, ...)")
    ap.add_argument("--reuse", action="store_true", help="reuse trainings already in runs/<name>/ (re-evaluate)")
    ap.add_argument("--install-defaults", action="store_true",
                    help="no run: copy runs/<name>/'s trained files over the source tree's shipped defaults")
    args = ap.parse_args(argv)
    if args.install_defaults:
        name = args.name or ("reproduce_quick" if args.quick else "reproduce")
        try:
            written = install_defaults(args.out / name)
        except ValueError as exc:
            print(f"finger reproduce: {exc}", file=sys.stderr)
            return 2
        print("\n".join(f"installed {p}" for p in written) or f"nothing trained in {args.out / name}")
        return 0
    try:
        return reproduce(name=args.name, quick=args.quick, runs=args.out, bags=args.bags, results=args.results,
                         seed=args.seed, only=args.only, reuse=args.reuse)
    except KeyboardInterrupt:
        print("finger reproduce: interrupted", file=sys.stderr)
        return 130

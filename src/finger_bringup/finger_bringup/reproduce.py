"""`finger reproduce`: the paper's results from scratch, over several seeds, judged from bags.

1. trains, for each seed (default 5, ``--seeds``), every learned row: the LSTM inverse model (its
   samples also recorded as a bag; also on 2 000 and 5 000 samples, for sample efficiency), the
   FMCs with DDPG, DQN and SAC, the FMC of the same class found directly (L-BFGS-B on the exact
   gradient of the selection score, with CMA-ES on the same score as its check), and the plain
   RL controllers with DDPG, DQN and SAC; the PI's grid search and the feasibility oracle do not
   depend on a seed and run once. The trainings go side by side through Ray (this machine, or a
   cluster: ``--address``) -> runs/<name>/s<seed>/<key>/, runs/<name>/pi/;
2. runs every controller on the test trajectory and on the stress one in the ROS graph
   (`finger run`: one process per node over DDS, lockstep, recorded, two runs at a time in their
   own ROS domains) -> bags/<name>/s<seed>/<key>/ and bags/<name>/s<seed>/stress/<key>/;
3. writes the report from those bags, the training curves and the checkpoints ->
   results/<name>/report.md: Table 5.1 of the first seed beside the paper's column, Fig. 1.1,
   5.3-5.10, every figure over seeds with 95 % bootstrap intervals, which differences are
   significant, sample efficiency, the paper's claims decided, and where the time went.

``--quick`` uses tiny budgets (a smoke test of a few minutes: the numbers mean nothing);
``--report-only`` writes the report again from a finished study, without training or running.
"""
from __future__ import annotations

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
    "fmc_direct": ("FMC, direct optimisation (no RL)", None),
    "fmc_direct_cma": ("FMC, direct by CMA-ES (the gradient's check)", None),
    "rl_ddpg": ("DDPG (plain RL)", None), "rl_dqn": ("DQN (plain RL)", None), "rl_sac": ("SAC (plain RL)", None),
}
ORDER = list(PAPER)
BUDGETS = {
    "full": dict(pi_grid=None, lstm_samples=20000, lstm_epochs=1000, lstm_efficiency=(2000, 5000),
                 fmc_episodes=dict(ddpg=60, dqn=60, sac=60), rl_episodes=dict(ddpg=60, dqn=60, sac=60),
                 direct_method="adjoint", direct_evaluations=64, direct_iterations=20, direct_check_evaluations=24,
                 validation_seeds=None),
    "quick": dict(pi_grid=((2e3, 4e3, 8e3), (6.4e5, 1.28e6, 2.56e6)), lstm_samples=1200, lstm_epochs=15,
                  lstm_efficiency=(800,), fmc_episodes=dict(ddpg=2, dqn=2, sac=2), rl_episodes=dict(ddpg=2, dqn=2, sac=2),
                  direct_method="cma", direct_evaluations=4, direct_iterations=1, direct_check_evaluations=0,
                  validation_seeds=(1003,)),
}
"""validation_seeds None: trainer.objective.VALIDATION_SEEDS. The direct FMC is found by the exact
gradient (direct_method "adjoint": direct_iterations of L-BFGS-B) or by CMA-ES ("cma":
direct_evaluations); --quick takes CMA-ES's 4 evaluations, a smoke run of the study (the gradient's
own tests are trainer's). direct_check_evaluations > 0: the row fmc_direct_cma, CMA-ES on the same
score from the same PI (seed 0, once per study), the check of the gradient's ceiling that needs no
gradient; 0 leaves it out. 24 evaluations took 1 306 s on the physical finger (0.4149 deg against the
gradient's 0.4039, docs/reproduction.md), about the gradient's own 1 305 s beside it; 96 did not
finish in 34 minutes."""
DETERMINISTIC = ("oracle", "pi")
"""Rows that do not depend on a seed (a grid search, a model-based solve): trained and run once."""


def deterministic_rows(budget: dict) -> tuple[str, ...]:
    """DETERMINISTIC, and the direct FMC where the budget finds it by the gradient (L-BFGS-B from the
    PI has no seed: five seeds would run the same search five times), and its CMA-ES check (one
    search, seed 0: a check of the ceiling, not a row of the seeds' spread)."""
    return (DETERMINISTIC + (("fmc_direct",) if budget["direct_method"] == "adjoint" else ())
            + (("fmc_direct_cma",) if budget.get("direct_check_evaluations") else ()))
EVALUATION_DOMAINS_VARIABLE = "FINGER_EVALUATION_DOMAINS"
"""Two comma-separated ROS domain ids in place of 71 and 72 (the tests give each session its own)."""


def evaluation_domains() -> tuple[int, ...]:
    """The ROS domain ids of the evaluation runs that go side by side (each `finger run` in its
    own): 71 and 72, or FINGER_EVALUATION_DOMAINS."""
    text = os.environ.get(EVALUATION_DOMAINS_VARIABLE, "71,72")
    try:
        domains = tuple(int(d) for d in text.split(","))
    except ValueError:
        raise SystemExit(f"finger reproduce: {EVALUATION_DOMAINS_VARIABLE}={text!r}: "
                         f"expected domain ids like 71,72") from None
    return domains


PLANT_FILE = "plant.json"
"""runs/<name>/plant.json: the plant a study's trainings were made on (``--reuse`` checks it)."""


def study_plant(plant: str) -> dict:
    """The plant a study trains on: its name and the fingerprint of its whole configuration."""
    from finger_sim.config import plant_config
    from trainer.objective import fingerprint

    return dict(plant=plant, fingerprint=fingerprint(plant_config(plant)))


def resumes_another_plant(runs: Path, plant: dict) -> str:
    """Why ``--reuse`` must not continue the study in ``runs`` on ``plant`` ('' if it may): its
    trainings were made on another plant (or its plant is not recorded), and mixing them with new
    ones would put rows of two plants in one table."""
    path = Path(runs) / PLANT_FILE
    try:
        earlier = json.loads(path.read_text())
    except FileNotFoundError:
        return (f"{runs}: its trainings do not record their plant ({path} is missing): --reuse continues "
                f"only a study of the same plant; choose another --name, or drop --reuse to train again")
    except (OSError, ValueError) as exc:
        return f"{path}: unreadable ({exc}); choose another --name, or drop --reuse to train again"
    if earlier != plant:
        return (f"{runs}: its trainings were made on another plant ({earlier.get('plant')!r}, fingerprint "
                f"{earlier.get('fingerprint')}; this one {plant['plant']!r}, {plant['fingerprint']}): --reuse "
                f"continues only a study of the same plant; choose another --name, or drop --reuse to train again")
    return ""


def _say(message: str) -> None:
    print(f"[reproduce {time.strftime('%H:%M:%S')}] {message}", flush=True)


def _relative(path: Path, folder: Path) -> str:
    """A file of a job's folder as parallel.run_jobs carries it back ('./...')."""
    return "./" + str(Path(path).resolve().relative_to(Path(folder).resolve()))


# ----------------------------------------------------------------------------- the jobs (one Ray task each)

def job_pi(folder: Path, grid, seeds, floors, plant: str = "physical") -> dict:
    from finger_sim.config import plant_config
    from trainer.pi_tuning import KI, KP, tune_pi, write_pi

    kp, ki = grid or (KP, KI)
    result = tune_pi(kp, ki, seeds, config=plant_config(plant), floors=floors)
    files = write_pi(result, folder)
    b = result["best"]
    (folder / "summary.json").write_text(json.dumps(result, indent=2) + "\n")
    return dict(file=_relative(files["params"], folder), gains=[b["kp"], b["ki"]], training=dict(
        samples=result["samples"], episodes=result["evaluations"] * len(result["seeds"]),
        wall_time_s=result["wall_time_s"], algorithm="grid search of (kp, ki) on the validation objective",
        note=f"kp {b['kp']:g} Pa/rad, ki {b['ki']:g} Pa/(rad s); {result['evaluations']} gain pairs x "
             f"{len(result['seeds'])} references of 400 steps, {result['stopped']} pairs stopped once they "
             f"could not win"))


def job_direct(folder: Path, evaluations: int, seed: int, gains, seeds, floors, plant: str = "physical",
               iterations: int = 20, method: str = "adjoint") -> dict:
    """The class's ceiling from this run's PI on the validation objective of the RL rows: by the exact
    gradient through the plant (``adjoint``), or CMA-ES (``cma``, the check without gradients)."""
    from trainer.direct import optimise, optimise_by_gradient, write_direct
    from trainer.rl import Settings

    kp, ki = gains
    settings = Settings(kind="fmc", algorithm="ddpg", validation_seeds=tuple(seeds), plant=plant)
    if method == "adjoint":
        result = optimise_by_gradient(kp, ki, iterations, settings=settings, floors=floors)
        how = f"L-BFGS-B on the exact gradient of the score, {result['evaluations']} evaluations"
    else:
        result = optimise(kp, ki, evaluations, workers=1, seed=seed, settings=settings, floors=floors)
        how = f"CMA-ES, {result['evaluations']} evaluations"
    files = write_direct(result, folder)
    return dict(file=_relative(files["weights"], folder), training=dict(
        samples=result["samples"], episodes=result["evaluations"] * len(result["validation_seeds"]),
        wall_time_s=result["wall_time_s"], algorithm=f"{how} on the validation objective (no RL)",
        note=f"{how} from the PI (kp {kp:g}, ki {ki:g}): validation excess "
             f"{result['start_validation_excess_deg']:.4f} -> {result['validation_excess_deg']:.4f} deg"))


def job_lstm(folder: Path, samples: int, epochs: int, seed: int, plant: str = "physical") -> dict:
    from trainer.lstm import LstmSettings, train

    settings = LstmSettings(samples=samples, epochs=epochs, seed=seed, plant=plant, evaluate=False)
    prov = train(settings, folder / "model", folder / "samples_bag",
                 command=f"trainer lstm --samples {samples} --epochs {epochs} --seed {seed} --plant {plant} --no-evaluate")
    training = dict(samples=prov["samples"], episodes=prov["episodes"], wall_time_s=prov["wall_time_s"]["total"],
                    algorithm="LSTM inverse model, Adam, early stopping",
                    note=f"{prov['epochs']} epochs, best {prov['best_epoch']}; its samples recorded as a bag")
    return dict(file="./model", training=training)


def job_rl(folder: Path, kind: str, algorithm: str, episodes: int, seed: int, seeds, floors,
           plant: str = "physical") -> dict:
    from trainer.rl import Settings, train

    settings = Settings(kind=kind, algorithm=algorithm, episodes=episodes, seed=seed, validation_seeds=tuple(seeds),
                        plant=plant)
    summary = train(settings, folder.parent, folder.name, progress=False, floors=floors)
    if summary["interrupted"]:
        raise RuntimeError("the training was interrupted")
    best = summary["best"]
    training = dict(samples=best["env_steps"], samples_with_validation=best["samples"], episodes=best["episode"],
                    wall_time_s=best["wall_time_s"],
                    algorithm=summary["provenance"]["algorithm"], total_wall_time_s=summary["wall_time_s"],
                    timing=summary["timing"],
                    note=f"best of {summary['episodes_run']} episodes ({summary['env_steps']} samples, "
                         f"{summary['wall_time_s']:.0f} s in all), kept by the validation objective")
    checkpoints = {str(n): _relative(c["path"], folder) for n, c in summary["checkpoints"].items()}
    return dict(file=_relative(summary["artifact"], folder), training=training, curve="./curve.csv",
                checkpoints=checkpoints)


def _jobs(keys: list[str], budget: dict, seeds: list[int], floors, validation_seeds, plant: str = "physical") -> list:
    """Every training of the study, the longest first (so that two workers end close together)."""
    from .parallel import Job

    jobs = []
    if "pi" in keys or "fmc_direct" in keys or "fmc_direct_cma" in keys:
        jobs.append(Job("pi", 0, job_pi, dict(grid=budget["pi_grid"], seeds=validation_seeds, floors=floors,
                                              plant=plant)))
    once = "fmc_direct" in deterministic_rows(budget)
    for seed in seeds:
        if "fmc_direct" in keys and not (once and seed != seeds[0]):
            direct_seed = 0 if once else seed  # its own name: the rows below keep this loop's seed
            jobs.append(Job("fmc_direct", direct_seed, job_direct, needs=("pi/s0",), kwargs=lambda done, seed=direct_seed: dict(
                evaluations=budget["direct_evaluations"], iterations=budget["direct_iterations"], seed=seed,
                method=budget["direct_method"], gains=done["pi/s0"]["gains"],
                seeds=validation_seeds, floors=floors, plant=plant)))
        if "fmc_direct_cma" in keys and budget.get("direct_check_evaluations") and seed == seeds[0]:
            jobs.append(Job("fmc_direct_cma", 0, job_direct, needs=("pi/s0",), kwargs=lambda done: dict(
                evaluations=budget["direct_check_evaluations"], seed=0, method="cma", gains=done["pi/s0"]["gains"],
                seeds=validation_seeds, floors=floors, plant=plant)))
        for key in ("fmc_sac", "rl_sac", "fmc_ddpg", "rl_ddpg", "fmc_dqn", "rl_dqn"):
            if key in keys:
                kind, algorithm = key.split("_")
                episodes = budget["fmc_episodes" if kind == "fmc" else "rl_episodes"][algorithm]
                jobs.append(Job(key, seed, job_rl, dict(kind=kind, algorithm=algorithm, episodes=episodes, seed=seed,
                                                         seeds=validation_seeds, floors=floors, plant=plant)))
        if "lstm_open" in keys or "lstm_closed" in keys:
            jobs.append(Job("lstm", seed, job_lstm, dict(samples=budget["lstm_samples"], epochs=budget["lstm_epochs"],
                                                          seed=seed, plant=plant)))
            for n in budget["lstm_efficiency"]:
                jobs.append(Job(f"lstm_{n}", seed, job_lstm, dict(samples=n, epochs=budget["lstm_epochs"], seed=seed,
                                                                   plant=plant)))
    return jobs


def _row_job(key: str) -> str:
    return "lstm" if key in ("lstm_open", "lstm_closed") else key


def _job_name(key: str, seed: int, deterministic=DETERMINISTIC) -> str:
    """The training a row's controller comes from: a deterministic row's one job (the PI's grid
    search; the direct FMC by the gradient), else the row's job of that seed."""
    return f"{key}/s0" if key in deterministic and key != "oracle" else f"{_row_job(key)}/s{seed}"


# ----------------------------------------------------------------------------- evaluation

EVALUATION_LOCKSTEP_TIMEOUT_S = 30.0
"""[s] how long the simulator of an evaluation run waits for each command: two runs side by side
beside trainings can leave a controller (the oracle's solve) over the interactive default of 1 s,
and a held pressure would make the row's figure not the controller's (the report flags any)."""


def _evaluate(key: str, controller_file: Path | None, bags: Path, results: Path, trajectory: str = "test",
              domain: int | None = None, plant: str = "physical") -> Path:
    """`finger run` of one controller on a reference ('test' or 'stress'); returns its bag."""
    choice = {"pi": "pi", "lstm_open": "lstm_open", "lstm_closed": "lstm_closed", "oracle": "oracle"}.get(
        key, "fmc" if key.startswith("fmc_") else "rl")
    if trajectory != "test":
        bags, results = bags / trajectory, results / trajectory
    bag = bags / key
    shutil.rmtree(bag, ignore_errors=True)
    given = [] if controller_file is None else ["--controller-file", str(controller_file)]
    cmd = [sys.executable, "-m", "finger_bringup.cli", "run", "--controller", choice, *given, "--trajectory",
           trajectory, "--name", key, "--bags", str(bags), "--out", str(results / "runs" / key), "--plant", plant,
           "--lockstep-timeout", str(EVALUATION_LOCKSTEP_TIMEOUT_S)]
    env = dict(os.environ, **({"ROS_DOMAIN_ID": str(domain)} if domain is not None else {}))
    _say("  " + " ".join(cmd[2:]))
    done = subprocess.run(cmd, capture_output=True, text=True, env=env)
    if done.returncode != 0:
        raise RuntimeError(f"evaluation run of {key} failed (exit {done.returncode}):\n{done.stderr.strip()[-2000:]}")
    return bag


def _evaluate_all(runs: list[tuple[str, int, Path | None]], bags: Path, results: Path, plant: str = "physical") -> dict:
    """Every (key, seed, file) on both references, two runs side by side in their own ROS domains."""
    from concurrent.futures import ThreadPoolExecutor
    from queue import Queue

    domains: Queue = Queue()
    side_by_side = evaluation_domains()
    for d in side_by_side:
        domains.put(d)

    def one(item):
        key, seed, file, trajectory = item
        domain = domains.get()
        try:
            return _evaluate(key, file, bags / f"s{seed}", results / f"s{seed}", trajectory, domain, plant)
        finally:
            domains.put(domain)

    items = [(k, s, f, t) for k, s, f in runs for t in ("test", "stress")]
    with ThreadPoolExecutor(max_workers=len(side_by_side)) as pool:
        bags_of = list(pool.map(one, items))
    return {(k, s, t): b for (k, s, _, t), b in zip(items, bags_of)}


def _load_core(key: str, file: Path):
    """The controller core of a trained file, for the in-process sample-efficiency runs."""
    if key.startswith("lstm"):
        from lstm_controller.io import load_controller

        return load_controller(file, "open_loop" if key == "lstm_open" else "closed_loop")
    if key.startswith("fmc_"):
        from fmc_controller import load_weights

        return load_weights(file)[0]
    from rl_controller.policy import load_policy

    return load_policy(file)


def _test_error(item) -> float:
    """The paper's average error [deg] of one trained file on the test trajectory, in process."""
    from finger_sim.config import plant_config
    from finger_sim.reference import test_trajectory
    from trainer.objective import errors_deg

    key, file, plant = item
    config = plant_config(plant)
    steps = int(round(test_trajectory().duration / config.solver.dt)) + 1
    return errors_deg(_load_core(key, Path(file)), [test_trajectory()], config, steps=steps, ramp_in=0.0)[0]


def _efficiency(trained: dict, keys: list[str], seeds: list[int], budget: dict, plant: str = "physical") -> dict:
    """{row: {samples: [test error per seed]}}: the checkpoints of the learned rows and the LSTMs trained
    on fewer samples, each run in process on the test trajectory (two at a time)."""
    from concurrent.futures import ProcessPoolExecutor

    items = []
    for key in keys:
        for seed in seeds:
            result = trained.get(_job_name(key, seed, deterministic_rows(budget)))
            if not result:
                continue
            if key.startswith(("fmc_", "rl_")) and not key.startswith("fmc_direct"):
                items += [(key, int(n), seed, path) for n, path in result.get("checkpoints", {}).items()]
            elif key == "lstm_closed":
                items.append((key, budget["lstm_samples"], seed, result["file"]))
                for n in budget["lstm_efficiency"]:
                    if trained.get(f"lstm_{n}/s{seed}"):
                        items.append((key, n, seed, trained[f"lstm_{n}/s{seed}"]["file"]))
    with ProcessPoolExecutor(max_workers=2) as pool:
        errors = list(pool.map(_test_error, [(k, f, plant) for k, _, _, f in items]))
    table: dict = {}
    for (key, n, seed, _), e in zip(items, errors):
        table.setdefault(key, {}).setdefault(n, {})[seed] = e
    return {k: {n: [by_seed[s] for s in sorted(by_seed)] for n, by_seed in sorted(v.items())} for k, v in table.items()}


# ----------------------------------------------------------------------------- the study

def reproduce(name: str | None = None, quick: bool = False, runs: Path = Path("runs"), bags: Path = Path("bags"),
              results: Path = Path("results"), seeds: int = 5, only=None, reuse: bool = False,
              address: str | None = None, workers: int | None = None, first_seed: int = 0,
              plant: str = "physical") -> int:
    from finger_sim.config import plant_config
    from trainer.objective import VALIDATION_SEEDS, oracle_floors

    from .parallel import ClusterError, check_address, run_jobs, stop_ray

    if seeds < 1:
        print(f"finger reproduce: --seeds must be >= 1, got {seeds}", file=sys.stderr)
        return 2
    budget_name = "quick" if quick else "full"
    budget = BUDGETS[budget_name]
    name = name or ("reproduce_quick" if quick else "reproduce")
    keys = [k for k in ORDER if not only or k in only]
    unknown = sorted(set(only or []) - set(ORDER))
    if unknown:
        print(f"finger reproduce: unknown controllers {', '.join(unknown)}; choose from {', '.join(ORDER)}",
              file=sys.stderr)
        return 2
    if address:
        try:
            check_address(address)  # before anything is computed: an unreachable cluster is one line, at once
        except ClusterError as exc:
            print(f"finger reproduce: {exc}", file=sys.stderr)
            return 2
    seed_list = list(range(first_seed, first_seed + seeds))
    runs, bags, results = Path(runs) / name, Path(bags) / name, Path(results) / name
    cache = runs / "trained.json"
    trained = json.loads(cache.read_text()) if reuse and cache.is_file() else {}
    this_plant = study_plant(plant)
    if trained:
        problem = resumes_another_plant(runs, this_plant)
        if problem:  # before anything is written: the study's folders stay as they were
            print(f"finger reproduce: {problem}", file=sys.stderr)
            return 2
    for d in (runs, bags, results):
        d.mkdir(parents=True, exist_ok=True)
    (runs / PLANT_FILE).write_text(json.dumps(this_plant, indent=1) + "\n")
    t0 = time.perf_counter()
    started = datetime.datetime.now().isoformat(timespec="seconds")
    timing: dict = {}
    validation_seeds = tuple(budget["validation_seeds"] or VALIDATION_SEEDS)
    _say(f"{name}: budget {budget_name}, seeds {', '.join(map(str, seed_list))}, controllers {', '.join(keys)}")
    try:
        floors = oracle_floors(plant_config(plant), validation_seeds, cache=runs)
        timing["oracle_floors_s"] = round(time.perf_counter() - t0, 1)
        jobs = [j for j in _jobs(keys, budget, seed_list, floors, validation_seeds, plant) if j.name not in trained]
        t_train = time.perf_counter()
        def keep(job_name: str, result: dict) -> None:  # each finished training, at once: --reuse finds it
            trained[job_name] = result
            tmp = cache.with_name(".trained.json.tmp")
            tmp.write_text(json.dumps(trained, indent=2, default=str) + "\n")
            tmp.replace(cache)

        done, missing = run_jobs(jobs, lambda job: runs / (job.key if job.key == "pi" else f"s{job.seed}/{job.key}"),
                                 address=address, workers=workers, on_event=_say, on_result=keep,
                                 finished=trained) if jobs else ({}, {})
        trained.update(done)
        timing["training_s"] = round(time.perf_counter() - t_train, 1)
        stop_ray()
        to_run, once = [], deterministic_rows(budget)
        for key in keys:
            for seed in ([seed_list[0]] if key in once else seed_list):
                if key == "oracle":
                    to_run.append((key, seed, None))
                elif _job_name(key, seed, once) in trained:
                    to_run.append((key, seed, Path(trained[_job_name(key, seed, once)]["file"])))
        t_eval = time.perf_counter()
        _say(f"evaluating {len(to_run)} controllers on both references in the ROS graph")
        evaluated = _evaluate_all(to_run, bags, results, plant)
        timing["evaluation_s"] = round(time.perf_counter() - t_eval, 1)
        t_eff = time.perf_counter()
        efficiency = _efficiency(trained, keys, seed_list, budget, plant)
        timing["sample_efficiency_s"] = round(time.perf_counter() - t_eff, 1)
    except ClusterError as exc:
        print(f"finger reproduce: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        _say("interrupted: trainings so far are kept in " + str(runs))
        return 130
    finally:
        stop_ray()
    command = ("finger reproduce" + (" --quick" if quick else "") + f" --seeds {seeds}"
               + (f" --seed {first_seed}" if first_seed else "") + (f" --plant {plant}" if plant != "physical" else "")
               + (f" --name {name}" if name != ("reproduce_quick" if quick else "reproduce") else "")
               + (" --reuse" if reuse else "") + (" --only " + " ".join(only) if only else ""))
    date = datetime.datetime.now().isoformat(timespec="seconds")
    this = dict(command=command, started=started, date=date, git_commit=_git_commit(),
                wall_time_s=round(time.perf_counter() - t0, 1))
    meta = dict(run=name, budget=budget_name, seed=seed_list[0], seeds=seed_list, plant=plant,
                command=command, invocations=_invocations(runs, reuse) + [this],
                date=date, git_commit=this["git_commit"],
                machine=f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
                        f"python {platform.python_version()}",
                wall_time_s=this["wall_time_s"], runs=str(runs), bags=str(bags),
                validation_seeds=list(validation_seeds), oracle_floors_deg=floors)
    timing["total_s"] = round(time.perf_counter() - t0, 1)
    inputs = dict(meta=meta, keys=keys, seeds=seed_list, budget=budget_name, efficiency=efficiency,
                  missing=missing, timing=timing,
                  evaluated={f"{k}/s{s}/{t}": str(Path(b).relative_to(bags)) for (k, s, t), b in evaluated.items()})
    (runs / "study_inputs.json").write_text(json.dumps(inputs, indent=1, default=str) + "\n")
    report = write_reproduction(runs, bags, results)
    _say(f"wrote {report} ({time.perf_counter() - t0:.0f} s in all)")
    if missing:
        _say(f"{len(missing)} trainings missing (the report lists them): " + "; ".join(f"{k}: {v}" for k, v in missing.items()))
        return 1
    return 0


def _invocations(runs: Path, reuse: bool) -> list[dict]:
    """The earlier invocations of a study resumed with --reuse (its provenance lists each, since
    each trained or evaluated part of it); a study written before they were kept counts as one."""
    try:
        meta = json.loads((runs / "study_inputs.json").read_text())["meta"] if reuse else {}
    except (OSError, ValueError, KeyError, TypeError):
        return []
    if not isinstance(meta, dict) or not meta:
        return []
    if isinstance(meta.get("invocations"), list):
        return list(meta["invocations"])
    return [{k: meta.get(k) for k in ("command", "date", "git_commit", "wall_time_s")}]


def write_reproduction(runs: Path, bags: Path, results: Path) -> Path:
    """The report of a finished study, from its trainings (runs/<name>/trained.json, study_inputs.json)
    and the evaluation bags under ``bags`` (``finger reproduce --report-only``: no training, no run)."""
    from .report import write_report
    from .study import read_rewards, write_study

    runs, bags, results = Path(runs), Path(bags), Path(results)
    try:
        trained = json.loads((runs / "trained.json").read_text())
        inputs = json.loads((runs / "study_inputs.json").read_text())
    except (OSError, ValueError) as exc:
        raise ValueError(f"{runs}: no finished study to report on ({exc})") from None
    keys, seed_list, budget = inputs["keys"], inputs["seeds"], BUDGETS[inputs["budget"]]
    evaluated = {tuple(name.rsplit("/", 2)): bags / path for name, path in inputs["evaluated"].items()}
    evaluated = {(k, int(s[1:]), t): b for (k, s, t), b in evaluated.items()}
    first = seed_list[0]
    controllers, curves = [], {}
    for key in keys:
        if (key, first, "test") not in evaluated:
            continue
        label, paper = PAPER[key]
        job = trained.get(_job_name(key, first, deterministic_rows(budget)), {})
        controllers.append(dict(key=key, label=label, bag=evaluated[(key, first, "test")],
                                stress_bag=evaluated[(key, first, "stress")], paper=paper,
                                training=_with_validation_samples(job)))
        if job.get("curve"):
            curves[_curve_label(key)] = read_rewards(job["curve"])
    meta = dict(inputs["meta"], bags=str(bags))
    results.mkdir(parents=True, exist_ok=True)
    report = write_report(results, controllers, curves, meta,
                          discussion=_ranking(controllers) + _discussion(inputs["budget"]))
    study = dict(keys=keys, seeds=seed_list, labels={k: PAPER[k][0] for k in keys}, paper={k: PAPER[k][1] for k in keys},
                 bags={f"{k}/s{s}/{t}": str(b) for (k, s, t), b in evaluated.items()},
                 curves={f"{k}/s{s}": trained[f"{k}/s{s}"]["curve"] for k in keys for s in seed_list
                         if trained.get(f"{k}/s{s}", {}).get("curve")},
                 training={f"{k}/s{s}": _with_validation_samples(trained[f"{_row_job(k)}/s{s}"]) for k in keys for s in seed_list
                           if f"{_row_job(k)}/s{s}" in trained},
                 efficiency=inputs["efficiency"], missing=inputs["missing"], deterministic=list(deterministic_rows(budget)),
                 job_seconds={name: r.get("job_seconds") or r.get("training", {}).get("total_wall_time_s")
                              or r.get("training", {}).get("wall_time_s") for name, r in trained.items()},
                 lstm_samples=budget["lstm_samples"])
    write_study(report, study, inputs["timing"])
    _append_animation(report, bags / f"s{first}", [c["key"] for c in controllers])
    return report


def _with_validation_samples(job: dict) -> dict:
    """A training's record with ``samples_with_validation``: an RL training written before it was
    recorded has it in the summary.json beside its curve (its best controller's ``samples``)."""
    training = dict(job.get("training") or {})
    if "samples_with_validation" not in training and job.get("curve"):
        try:
            best = json.loads(Path(job["curve"]).with_name("summary.json").read_text())["best"]
            training["samples_with_validation"] = int(best["samples"])
        except (OSError, ValueError, KeyError, TypeError):
            pass
    return training


def _curve_label(key: str) -> str:
    kind, algorithm = key.split("_")
    return f"FMC-{algorithm.upper()}" if kind == "fmc" else algorithm.upper()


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


def install_defaults(runs: Path, source: Path = Path("."), seed: int = 0) -> list[Path]:
    """Copy a finished run's trained files (of one seed) over the shipped defaults of the source tree
    (then re-run scripts/bootstrap.sh to install them). Their provenance travels inside each file."""
    runs, source = Path(runs), Path(source)
    pi_runs, runs = runs, runs / f"s{seed}"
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
            target = source / "src" / "rl_controller" / "policies" / algorithm
            shutil.rmtree(target, ignore_errors=True)
            shutil.copytree(runs / f"rl_{algorithm}" / f"rl_{algorithm}", target)
            written.append(target)
    if (pi_runs / "pi" / "pi_controller.yaml").is_file():
        target = source / "src" / "finger_bringup" / "config" / "pi_controller.yaml"
        shutil.copyfile(pi_runs / "pi" / "pi_controller.yaml", target)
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
    """The commit of the code that runs (its own checkout first: a worktree's code run from another
    checkout is that worktree's commit), else of the working directory, else 'unknown'."""
    for where in (Path(__file__).resolve().parent, None):
        try:
            return subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                                  check=True, cwd=where).stdout.strip()
        except (OSError, subprocess.CalledProcessError):
            continue
    return "unknown"


def _discussion(budget: str) -> str:
    text = DISCUSSION
    if budget == "quick":
        text = ("**This is a --quick run: tiny training budgets, a smoke test of the pipeline; its numbers say "
                "nothing about the controllers.**\n\n") + text
    return text


DISCUSSION = """\
- **The plant is not SOFA's finger.** Ours is a 2-D plane-strain FEM section (docs/simulator.md)
  with its own stiffness, damping, wall contact and pressure range (see the plant in the provenance),
  stepped at 0.05 s; the paper's is
  SOFA's 3-D PneuNet. Absolute errors cannot match; the ranking is what can be compared.
- **Two references of ours** (the paper's Fig. 5.2 is not given numerically). `test` (the default,
  finger_sim.reference.TestTrajectory) was chosen by a stated rule before any controller ran on
  it: the feasibility oracle follows it to under 0.01 deg, from rest. `stress` (the earlier test
  trajectory) has steps faster than the finger and a start from rest at 8.6 deg: the oracle's
  0.302 deg there is error no controller can remove, and it sets every maximum.
- **Selection.** Every learned row (FMCs, plain RL, the PI's grid, the direct FMC) is kept by one
  objective on fixed training-family references (seeds 1000-1005, never a test reference), each
  blended in from rest over the first second as in training: the average error in excess of the
  oracle's plus 0.1 deg per kPa of RMS pressure step after the first second (so a ringing loop does
  not win on a hair of error), geometric mean over the references (trainer/objective.py). The paper
  keeps the best mean episode reward (`--selection episode`), which on randomly drawn references
  mostly picks the easiest reference.
- **Budgets.** 60 episodes per RL training (the paper's Fig. 1.1 shows 250 for the plain RL
  controllers), validation every 4 episodes (a validation stops once it can no longer win); what
  fits this 2-core machine.
- **Set-up.** Each FMC's actor starts as the tuned PI written in its class (no bias), with its own
  learning rates, a short warm-up and several updates per sample (docs/training.md, every choice a
  setting of trainer.rl.Settings). The agents learn from the paper's squared error clipped at -1
  per step, normalised; the curves show the paper's unclipped reward.
- **FMC with DQN** is the paper's single layer of sigmoid scores over 17 increments of F (0 and
  +-20 Pa to +-2.56 kPa, a factor 2 apart), started as the PI rounded to them; **FMC with SAC** has
  the paper's linear mean, squashed by SB3's tanh into the action bound.
- **The direct FMC** (not in the paper) is the class's ceiling: L-BFGS-B on the exact gradient of
  the selection score through the plant, from the PI, with CMA-ES on the same score as its check.
- **The training family is not `test`**: a controller tuned on the family is not tuned for
  `test`, which is the point of a test reference unlike the training data (docs/training.md).
"""


def main(argv=None) -> int:
    """`finger reproduce [--quick] ...`; ``--install-defaults`` copies a finished run over the shipped files."""
    import argparse

    ap = argparse.ArgumentParser(prog="finger reproduce", description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="tiny budgets: a smoke test of a few minutes")
    ap.add_argument("--name", help="run name (default reproduce or reproduce_quick)")
    ap.add_argument("--seeds", type=int, default=5, help="trainings per learned row (default 5), seeds --seed ...")
    ap.add_argument("--seed", type=int, default=0, help="the first seed (default 0)")
    ap.add_argument("--address", help="an existing Ray cluster (host:port, ray://host:port or auto); "
                                      "default: Ray on this machine")
    ap.add_argument("--workers", type=int, help="trainings at a time on this machine (default: its cores)")
    ap.add_argument("--plant", choices=("physical", "linear"), default="physical",
                    help="the plant of every training and run: the physical finger (default) or the faster "
                         "linear model (not the finger's physics: for smoke tests)")
    ap.add_argument("--out", type=Path, default=Path("runs"))
    ap.add_argument("--bags", type=Path, help="folder of the bags (default bags/; with --report-only, the folder "
                                              "that holds s<seed>/, default bags/<name>)")
    ap.add_argument("--results", type=Path, default=Path("results"))
    ap.add_argument("--only", nargs="*", help="only these controllers (keys as in the report: pi, fmc_ddpg, ...)")
    ap.add_argument("--reuse", action="store_true", help="reuse trainings already in runs/<name>/ (re-evaluate)")
    ap.add_argument("--report-only", action="store_true",
                    help="no training, no run: write the report again from runs/<name>/ and the bags under --bags")
    ap.add_argument("--install-defaults", action="store_true",
                    help="no run: copy runs/<name>/'s trained files over the source tree's shipped defaults")
    args = ap.parse_args(argv)
    if args.workers is not None and args.workers < 1:
        print(f"finger reproduce: --workers must be >= 1, got {args.workers}", file=sys.stderr)
        return 2
    if args.report_only:
        name = args.name or ("reproduce_quick" if args.quick else "reproduce")
        try:
            report = write_reproduction(args.out / name, args.bags or Path("bags") / name, args.results / name)
        except ValueError as exc:  # ReportError (a bag that cannot be read) is one too
            print(f"finger reproduce: {exc}", file=sys.stderr)
            return 2
        print(f"wrote {report}")
        return 0
    if args.install_defaults:
        name = args.name or ("reproduce_quick" if args.quick else "reproduce")
        try:
            written = install_defaults(args.out / name, seed=args.seed)
        except ValueError as exc:
            print(f"finger reproduce: {exc}", file=sys.stderr)
            return 2
        print("\n".join(f"installed {p}" for p in written) or f"nothing trained in {args.out / name}")
        return 0
    try:
        return reproduce(name=args.name, quick=args.quick, runs=args.out, bags=args.bags or Path("bags"),
                         results=args.results,
                         seeds=args.seeds, first_seed=args.seed, only=args.only, reuse=args.reuse,
                         address=args.address, workers=args.workers, plant=args.plant)
    except KeyboardInterrupt:
        print("finger reproduce: interrupted", file=sys.stderr)
        return 130

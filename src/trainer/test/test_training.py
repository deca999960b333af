"""Every algorithm end to end on tiny budgets; exports equal the SB3 policies; interruption keeps the best."""
from __future__ import annotations

import csv
import dataclasses
import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from finger_sim import FingerSim
from finger_sim.config import linear_finger
from fmc_controller import DiscreteFiniteMemoryController, FiniteMemoryController, FmcState, load_weights
from rl_controller.policy import PolicyFileError, load_policy, save_policy
from trainer.objective import CHATTER_DEG_PER_KPA, EXCESS_FLOOR_DEG
from trainer.rl import Settings, fmc_of, make_env, make_model, train, validates_after_delay

COARSE = 150
CASES = [(kind, algorithm) for kind in ("fmc", "rl") for algorithm in ("ddpg", "dqn", "sac")]


@pytest.fixture(scope="module")
def sim():
    return FingerSim(linear_finger().replace(mesh_nodes=COARSE))


@pytest.mark.slow  # fmc-sac 67 s: a few real SB3 episodes of each algorithm, the export and its reload under test
@pytest.mark.parametrize("kind, algorithm", CASES)
def test_each_algorithm_trains_and_exports_a_loadable_controller(tmp_path, kind, algorithm):
    settings = Settings(kind=kind, algorithm=algorithm, episodes=2, mesh_nodes=COARSE, plant="linear",
                        validation_seeds=(1000,), hyperparameters=dict(learning_starts=100))
    summary = train(settings, tmp_path, "run", progress=False)
    folder = tmp_path / "run"
    curve = (folder / "curve.csv").read_text().splitlines()
    assert len(curve) == 3 and curve[0].startswith("episode,env_steps")
    assert summary["episodes_run"] == 2 and summary["env_steps"] == 800 and not summary["interrupted"]
    rows = list(csv.DictReader(curve))
    history = [float(r["validation_excess_deg"]) for r in rows]  # validated after the first and the last
    best = summary["best"]
    # a PI-initialised FMC's start is a candidate too (episode 0), validated before the first episode
    start = 400 if kind == "fmc" else 0
    assert best["validation_excess_deg"] == pytest.approx(min(history + ([best["validation_excess_deg"]] if start else [])))
    assert best["episode"] >= (0 if start else 1)
    assert float(rows[0]["rms_step_kpa"]) >= 0.0  # the chatter the score charges for, beside the error
    # every validation sample is counted: 1 reference x 400 steps each time; an actor validated
    # before, bit for bit, is not run again (an FMC actor of DDPG or SAC waits out actor_delay, 2 000
    # samples: its episodes 1 and 2 are its start), and one that cannot beat the best stops early
    validation = [int(r["validation_samples"]) for r in rows]
    for ran, row in zip(np.diff([start] + validation), rows):
        stopped = row["validation_stopped_after"]
        if kind == "fmc" and algorithm != "dqn":
            assert ran == 0 and not stopped
        else:
            assert ran == (int(stopped) if stopped else 400)
            assert not stopped or float(row["validation_excess_deg"]) > best["validation_excess_deg"]
    assert summary["samples"] == summary["env_steps"] + validation[-1]
    assert best["samples"] == best["env_steps"] + ([start] + validation)[best["episode"]]
    for n in (400, 800):  # the sample-efficiency checkpoints: the best so far, in the deployable format
        assert (folder / "checkpoints" / f"{n}{'.yaml' if kind == 'fmc' else ''}").exists()
        assert summary["checkpoints"][n]["best"]["env_steps"] <= n
    assert list((folder / "tb").glob("*/events.out.tfevents.*")), "TensorBoard logs"
    if kind == "fmc":
        controller, data = load_weights(folder / f"fmc_{algorithm}.yaml")
        assert controller.memory_units == 4
        assert isinstance(controller, DiscreteFiniteMemoryController if algorithm == "dqn" else FiniteMemoryController)
        assert data["provenance"]["complete"] and data["provenance"]["episodes"] == summary["best"]["episode"]
    else:
        controller = load_policy(folder / f"rl_{algorithm}")
        assert controller.provenance["complete"]
    u, _ = controller.act(controller.initial_state(), 0.1, [0.3, 0.3])
    assert 0.0 <= u <= 25e3


@pytest.mark.slow  # two FMC-DDPG trainings of four short episodes
def test_the_episodes_after_the_actor_delay_are_each_validated(tmp_path):
    """validate_after_delay: the first episodes the actor learns in are validated even between
    validate_every's; the provenance records the schedule; DDPG's default is 4, SAC's 0."""
    base = Settings(kind="fmc", algorithm="ddpg", episodes=4, mesh_nodes=COARSE, plant="linear",
                    validation_seeds=(1000,), validate_every=100, actor_delay=400, gradient_steps=1,
                    learning_starts=100)
    validated = {}
    for window in (1, 2):
        summary = train(dataclasses.replace(base, validate_after_delay=window), tmp_path, f"w{window}", progress=False)
        rows = list(csv.DictReader((tmp_path / f"w{window}" / "curve.csv").read_text().splitlines()))
        validated[window] = [r["validation_excess_deg"] != "nan" for r in rows]
        assert summary["provenance"]["validate_after_delay"] == window
    # episode 1: the first; 2: the 800-sample checkpoint and the first after the delay; 4: the last
    assert validated == {1: [True, True, False, True], 2: [True, True, True, True]}
    assert validates_after_delay(Settings(algorithm="ddpg")) == 4
    assert validates_after_delay(Settings(algorithm="sac")) == 0
    assert validates_after_delay(Settings(algorithm="dqn")) == validates_after_delay(Settings(kind="rl")) == 0


@pytest.mark.parametrize("algorithm", ["ddpg", "dqn", "sac"])
def test_the_exported_fmc_acts_as_the_sb3_policy(sim, algorithm):
    env = make_env(Settings(algorithm=algorithm), sim=sim)
    model = make_model(Settings(algorithm=algorithm), env)
    fmc = dataclasses.replace(fmc_of(model, env), p_max=1e9)  # no clipping: compare the increments
    rng = np.random.default_rng(0)
    for _ in range(20):
        obs = rng.normal(0.0, 3.0, env.observation_space.shape).astype(np.float32)  # errors [deg] (then the critic's context)
        action, _ = model.predict(obs, deterministic=True)
        expected = env._increment(action)
        # one FMC step from a memory holding obs[1:], with measurement - reference = obs[0]
        state = FmcState(tuple(float(x) * env.error_unit for x in obs[1:env.k + 1]) + (0.0,), 5e8)
        u, _ = fmc.step(state, float(obs[0]) * env.error_unit, 0.0)
        assert u - 5e8 == pytest.approx(expected, rel=1e-5, abs=1e-3)


@pytest.mark.parametrize("algorithm", ["ddpg", "dqn"])
def test_a_saved_policy_acts_as_the_sb3_model(tmp_path, sim, algorithm):
    settings = Settings(kind="rl", algorithm=algorithm)
    env = make_env(settings, sim=sim)
    model = make_model(settings, env)
    loaded = load_policy(save_policy(tmp_path / "p", model, env, {"algorithm": "test"}))
    for theta, ref, u0 in [(0.1, 0.3, 0.0), (0.8, 0.5, 12e3), (0.4, 0.4, 5e3)]:
        action, _ = model.predict(np.array([theta, ref, u0 / 25e3], np.float32), deterministic=True)
        u, _ = loaded.act(loaded.initial_state(u0), theta, [ref, ref])
        assert u == pytest.approx(min(max(u0 + env._increment(action), 0.0), 25e3))


def test_bad_policy_folders_get_one_line_naming_them(tmp_path):
    with pytest.raises(PolicyFileError, match="no such policy folder"):
        load_policy(tmp_path / "missing")
    (tmp_path / "p").mkdir()
    (tmp_path / "p" / "policy.json").write_text('{"schema": "rl_policy/1", "algorithm"')
    with pytest.raises(PolicyFileError, match="not valid JSON"):
        load_policy(tmp_path / "p")
    (tmp_path / "p" / "policy.json").write_text(json.dumps(dict(
        schema="rl_policy/1", algorithm="ddpg", observation=["tip_angle", "reference", "pressure / p_max"],
        action=dict(kind="continuous", bound=5000.0), dt=0.05, p_max=25e3, provenance={})))
    with pytest.raises(PolicyFileError, match="no policy.zip"):
        load_policy(tmp_path / "p")
    (tmp_path / "p" / "policy.zip").write_bytes(b"not a zip")
    with pytest.raises(PolicyFileError, match=r"policy.json: no manifest .*`finger sign "):
        load_policy(tmp_path / "p")  # written by hand: unsigned
    from finger_common.checksum import sign
    sign(tmp_path / "p")  # accepted on purpose: the zip itself is then checked
    with pytest.raises(PolicyFileError, match="cannot load it as an SB3 DDPG model"):
        load_policy(tmp_path / "p")


@pytest.mark.slow  # a real DDPG training (one validation reference) interrupted by a signal once its first episode gave a best candidate to keep
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_an_interrupted_training_leaves_its_best_weights(tmp_path, signum):
    """The signal may land anywhere, also inside a numba kernel of the simulator: the stop is cooperative."""
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    proc = subprocess.Popen([sys.executable, "-m", "trainer.cli", "fmc", "--episodes", "100", "--plant", "linear", "--mesh-nodes",
                             str(COARSE), "--out", str(tmp_path), "--name", "cut", "--no-progress",
                             "--set", "learning_starts=50", "--validation-seeds", "1003"], env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    curve = tmp_path / "cut" / "curve.csv"
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not (curve.is_file() and len(curve.read_text().splitlines()) >= 2):
            time.sleep(0.2)
        assert curve.is_file(), "no episode finished"
        proc.send_signal(signum)
        out, _ = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 130, out
    assert "interrupted: the best so far is kept" in out
    controller, data = load_weights(tmp_path / "cut" / "fmc_ddpg.yaml")
    summary = json.loads((tmp_path / "cut" / "summary.json").read_text())
    assert summary["interrupted"] and data["provenance"]["interrupted"] and not data["provenance"]["complete"]
    assert data["provenance"]["episodes"] == summary["best"]["episode"] >= 0  # 0: the start (the PI) was kept
    assert controller.memory_units == 4


@pytest.mark.slow  # spawns two processes that each build a plant
def test_pi_tuning_in_two_processes_gives_the_same_table(tmp_path):
    from trainer.pi_tuning import tune_pi

    config = linear_finger().replace(mesh_nodes=COARSE)
    kwargs = dict(kp_grid=(5e3, 1e4), ki_grid=(1.6e6, 3.2e6), seeds=(1003,), config=config, cache=tmp_path)
    one, two = tune_pi(**kwargs), tune_pi(**kwargs, workers=2)
    assert two["best"] == one["best"] and two["workers"] == 2
    for a, b in zip(one["table"], two["table"]):  # which losing pairs stop, and where, depends on the order they end
        if a["stopped_after_steps"] is None and b["stopped_after_steps"] is None:
            assert a == b
        else:
            assert min(a["validation_excess_deg"], b["validation_excess_deg"]) > one["best"]["validation_excess_deg"]
    with pytest.raises(ValueError, match="workers must be a whole number >= 1, got 0"):
        tune_pi(**kwargs, workers=0)
    done = subprocess.run([sys.executable, "-m", "trainer.cli", "pi", "--workers", "0"], capture_output=True, text=True)
    assert done.returncode == 2 and "'0' is not a whole number >= 1" in done.stderr


@pytest.mark.slow
def test_pi_tuning_picks_the_best_pair_of_its_grid(tmp_path):
    from trainer.pi_tuning import tune_pi, write_pi

    result = tune_pi((5e3, 1e4), (1.6e6, 3.2e6), seeds=(1003,), config=linear_finger().replace(mesh_nodes=COARSE),
                     cache=tmp_path)
    assert len(result["table"]) == 4
    assert result["best"]["validation_excess_deg"] == min(r["validation_excess_deg"] for r in result["table"])
    stopped = [r for r in result["table"] if r["stopped_after_steps"] is not None]
    assert result["stopped"] == len(stopped) >= 1 and result["best"] not in stopped
    assert result["samples"] == sum(r["stopped_after_steps"] or 400 for r in result["table"])  # the steps it ran
    floor = result["objective"]["oracle_floors_deg"][0]
    for r in result["table"]:  # one reference: its excess over the oracle plus the chatter charge
        assert r["validation_excess_deg"] == pytest.approx(max(r["validation_error_deg"] - floor, EXCESS_FLOOR_DEG)
                                                           + CHATTER_DEG_PER_KPA * r["rms_step_kpa"])
    files = write_pi(result, tmp_path)
    controller, data = load_weights(files["weights"])
    assert data["provenance"]["kp"] == result["best"]["kp"]
    assert "ros__parameters" in files["params"].read_text()


@pytest.mark.slow
def test_trainer_lstm_records_its_samples_as_a_bag(tmp_path):
    from rosbags.rosbag2 import Reader

    from trainer.cli import main

    assert main(["lstm", "--samples", "800", "--epochs", "2", "--out", str(tmp_path), "--name", "l"]) == 0
    assert (tmp_path / "l" / "model" / "model.json").is_file()
    with Reader(tmp_path / "l" / "samples_bag") as reader:
        assert reader.message_count == 802  # two episodes: theta_0 ... theta_400 each
        assert [c.topic for c in reader.connections] == ["/lstm_data/state"]


def test_trainer_lstm_with_too_few_samples_says_so(capsys):
    from trainer.cli import main

    assert main(["lstm", "--samples", "400", "--epochs", "1", "--out", "/tmp/never-written"]) == 2
    assert "trainer lstm: samples must be in [800, 1e+08], got 400" in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.parametrize("kind, algorithm", [("fmc", "dqn"), ("rl", "sac")])
def test_the_controller_nodes_load_the_exported_files_and_close_the_loop(tmp_path, sim, kind, algorithm):
    from trainer.rl import export

    settings = Settings(kind=kind, algorithm=algorithm)
    env = make_env(settings, sim=sim)
    artifact = export(make_model(settings, env), env, settings, tmp_path / ("c.yaml" if kind == "fmc" else "c"),
                      {"algorithm": "untrained, for the test"})
    done = subprocess.run([sys.executable, "-m", "finger_bringup.cli", "run", "--controller",
                           "fmc" if kind == "fmc" else "rl", "--controller-file", str(artifact), "--steps", "20",
                           "--plant", "linear",  # the plant the files were made on (its p_max)
                           "--no-record", "--name", f"t_{kind}", "--out", str(tmp_path / "out"), "--timeout", "120"],
                          capture_output=True, text=True, timeout=180)
    assert done.returncode == 0, done.stderr[-3000:]
    assert "average" in done.stdout.lower()

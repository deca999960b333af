import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import trainer  # noqa: F401  (registers the environment)
from finger_sim import FingerSim
from finger_sim.config import linear_finger
from trainer import FingerTrackingEnv

COARSE = linear_finger().replace(mesh_nodes=150)


@pytest.fixture(scope="module")
def sim():
    return FingerSim(COARSE)


@pytest.mark.parametrize("observation", ["errors", "tip"])
@pytest.mark.parametrize("action", ["continuous", "discrete"])
def test_passes_the_gymnasium_and_sb3_checkers(sim, observation, action):
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = FingerTrackingEnv(observation=observation, action=action, episode_steps=20, sim=sim)
    check_env(env, skip_render_check=True)
    sb3_check_env(FingerTrackingEnv(observation=observation, action=action, episode_steps=20, sim=sim), warn=True)


def test_registered_and_episodes_of_400_steps(sim):
    env = gymnasium.make("finger_trainer/FingerTracking-v0", sim=sim)
    obs, info = env.reset(seed=1)
    assert obs.shape == (5,)  # the current error and four memory units
    steps, done = 0, False
    while not done:
        obs, r, term, trunc, info = env.step(np.zeros(1, np.float32))
        assert r <= 0.0 and np.isfinite(r)
        steps += 1
        done = term or trunc
    assert steps == 400 and trunc


def test_seeded_episodes_repeat_and_references_come_from_the_training_family(sim):
    a, b = FingerTrackingEnv(episode_steps=30, sim=sim), FingerTrackingEnv(episode_steps=30, sim=sim)
    runs = []
    for env in (a, b):
        obs, info = env.reset(seed=7)
        assert info["reference"]["kind"] == "random"
        seq = [obs]
        for k in range(30):
            seq.append(env.step(np.array([np.sin(k)], np.float32))[0])
        runs.append(np.array(seq))
    assert np.array_equal(runs[0], runs[1])
    _, other = a.reset(seed=8)
    assert other["reference"] != info["reference"]


def test_the_error_memory_is_the_fmc_s(sim):
    env = FingerTrackingEnv(memory_units=2, episode_steps=10, sim=sim)
    obs, _ = env.reset(seed=3)
    history = [obs[0], 0.0, 0.0]
    for _ in range(4):
        obs, *_ = env.step(np.array([0.5], np.float32))
        history.insert(0, obs[0])
        assert np.allclose(obs, history[:3])

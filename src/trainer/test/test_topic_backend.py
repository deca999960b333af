"""The environment over topics against real finger_sim processes (lockstep over DDS, own domain):
the same trajectory as in process, to the bit, one simulator or several at once."""
from __future__ import annotations

import time

import numpy as np
import pytest

pytest.importorskip("rclpy")

from stable_baselines3.common.vec_env import DummyVecEnv  # noqa: E402

from finger_sim import StepFailedError  # noqa: E402
from finger_sim.config import LINEAR, linear_finger  # noqa: E402
from trainer.envs import FAILURE_REWARD, FingerTrackingEnv, InProcessBackend  # noqa: E402
from trainer.topic_backend import (LockstepError, Simulators, TopicBackend,  # noqa: E402
                                   make_topic_vec_env)

COARSE = {**LINEAR, "mesh_nodes": 150}  # the simulator nodes run the linear model on a coarse mesh
CONFIG = linear_finger().replace(mesh_nodes=150)
STEPS = 20


STARTUP = 60.0
"""[s] how long a test waits for a simulator's first answer: the four of the fixture start at once
beside another test worker, and on 2 cores the last may take over 10 s (it did, once, in the
quick tier); this bounds a hang, it does not judge speed."""


@pytest.fixture(scope="module")
def sims():
    """Four simulators started at once: two plain, one whose every step fails, one that holds."""
    plain = Simulators(["/tb_a", "/tb_b"], COARSE)
    failing = Simulators(["/tb_fail"], {**COARSE, "solver.max_iterations": 1, "solver.newton_rtol": 1e-14})
    holding = Simulators(["/tb_hold"], {**COARSE, "lockstep_timeout": 0.1, "timeout_policy": "hold"})
    groups = (plain, failing, holding)
    try:
        for g in groups:
            g.start()
        yield dict(plain=plain, failing=failing)
        plain.check()  # they did not die under the tests
    finally:
        for g in groups:
            g.stop()


class Recording:
    """A backend wrapper that keeps every sample it hands out."""

    def __init__(self, backend):
        self.backend, self.samples = backend, []
        self.dt, self.p_max = backend.dt, backend.p_max

    def _keep(self, sample):
        self.samples.append(sample)
        return sample

    def reset(self):
        return self._keep(self.backend.reset())

    def send(self, pressure):
        self.backend.send(pressure)

    def receive(self):
        return self._keep(self.backend.receive())

    def close(self):
        self.backend.close()


def actions(n, seed=0):
    return np.random.default_rng(seed).uniform(-1.0, 1.0, (n, 1)).astype(np.float32)


def run(env, acts, seed):
    """Episodes of STEPS steps, reset on truncation: (observations, rewards)."""
    obs, _ = env.reset(seed=seed)
    out, rewards = [obs], []
    for a in acts:
        obs, r, term, trunc, _ = env.step(a)
        assert not term
        out.append(obs)
        rewards.append(r)
        if trunc:
            obs, _ = env.reset()
            out.append(obs)
    return np.array(out), np.array(rewards)


def test_same_trajectory_as_in_process_including_a_reset(sims):
    topic = Recording(TopicBackend("/tb_a", timeout=STARTUP))
    local = Recording(InProcessBackend(config=CONFIG))
    acts = actions(STEPS + 12)
    try:
        runs = [run(FingerTrackingEnv(observation="tip", episode_steps=STEPS, backend=b), acts, seed=3)
                for b in (topic, local)]
    finally:
        topic.close()
    assert len(topic.samples) == len(local.samples) == len(acts) + 2  # two resets
    theta = np.array([[s.tip_angle for s in b.samples] for b in (topic, local)])
    tips = np.array([[s.tip_position for s in b.samples] for b in (topic, local)])
    assert np.max(np.abs(theta[0] - theta[1])) < 1e-12
    assert np.max(np.abs(tips[0] - tips[1])) < 1e-12
    assert theta[0, STEPS + 1] == theta[0, 0]  # at rest again after the reset
    assert np.ptp(theta[0]) > 0.05  # the finger moved
    for a, b in zip(*runs):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-9)


def test_a_vectorised_env_steps_every_simulator_and_matches_in_process(sims):
    n_steps = STEPS + 5  # through an auto-reset
    namespaces = sims["plain"].namespaces
    venv = make_topic_vec_env(namespaces, episode_steps=STEPS)
    ref = DummyVecEnv([lambda: FingerTrackingEnv(episode_steps=STEPS, config=CONFIG) for _ in namespaces])
    try:
        assert venv.num_envs == 2
        for v in (venv, ref):
            v.seed(11)
        np.testing.assert_array_equal(venv.reset(), ref.reset())
        for k, a in enumerate(actions(2 * n_steps, seed=1).reshape(n_steps, 2, 1)):
            (o1, r1, d1, i1), (o2, r2, d2, i2) = venv.step(a), ref.step(a)
            np.testing.assert_allclose(o1, o2, rtol=0, atol=1e-9)
            np.testing.assert_allclose(r1, r2, rtol=0, atol=1e-9)
            np.testing.assert_array_equal(d1, d2)
            assert d1.all() == (k == STEPS - 1)
            for x, y in zip(i1, i2):
                assert x.keys() == y.keys() and x["pressure"] == y["pressure"]
                if "terminal_observation" in x:
                    np.testing.assert_allclose(x["terminal_observation"], y["terminal_observation"], atol=1e-9)
        assert len({float(r) for r in r1}) == 2  # two fingers, two references
    finally:
        venv.close()


@pytest.mark.slow
def test_a_missing_simulator_is_one_clear_error_within_the_timeout(sims):
    start = time.monotonic()
    with pytest.raises(TimeoutError, match=r"no finger_sim answering in /tb_nobody within 2 s .*: is it running\?$"):
        TopicBackend("/tb_nobody", timeout=2.0)
    # the good simulator must be found within the same timeout first: 2 s was too short for a
    # fresh participant's discovery on a loaded 2-core machine (failed twice in 3 CI runs)
    with pytest.raises(TimeoutError, match="/tb_nobody"):
        make_topic_vec_env(["/tb_a", "/tb_nobody"], timeout=6.0)
    assert time.monotonic() - start < 20.0  # no hang (a generous bound: this machine is shared)
    TopicBackend("/tb_a", timeout=STARTUP).close()  # the backend of the good one was closed: it can be driven again


def test_a_refused_step_raises_step_failed_and_a_simulator_that_left_is_named(sims):
    backend = TopicBackend("/tb_fail", timeout=STARTUP)
    try:
        rest = backend.reset()
        backend.send(20e3)
        with pytest.raises(StepFailedError, match="finger_sim in /tb_fail: .*did not converge"):
            backend.receive()
        assert "did not converge" in backend.diagnostics["step_failed"]  # the reason as a key, not parsed prose
        env = FingerTrackingEnv(episode_steps=STEPS, backend=backend)
        env.reset(seed=0)
        _, reward, terminated, _, info = env.step(np.ones(1, np.float32))
        assert terminated and reward == FAILURE_REWARD and "failure" in info
        assert backend.reset() == rest  # still serving
        sims["failing"].stop()
        backend.send(0.0)
        with pytest.raises(ConnectionError, match="finger_sim in /tb_fail is gone"):
            backend.receive()
    finally:
        backend.close()


def test_a_simulator_stepping_on_its_own_is_detected(sims):
    backend = TopicBackend("/tb_hold", timeout=STARTUP)
    try:
        backend.reset()
        backend.send(5000.0)
        backend.receive()  # now it has started: after 0.1 s without a command it holds 5 kPa
        time.sleep(1.0)
        backend.send(12000.0)
        with pytest.raises(LockstepError, match="/tb_hold .* 5000 Pa, not the 12000 Pa sent"):
            backend.receive()
    finally:
        backend.close()


@pytest.mark.slow
def test_an_fmc_trains_over_topics_on_two_simulators_at_once(sims, tmp_path):
    from fmc_controller import load_weights
    from trainer.rl import Settings, env_arguments, train

    settings = Settings(episodes=2, mesh_nodes=150, plant="linear", validation_seeds=(1000,), hyperparameters=dict(learning_starts=100))
    env = make_topic_vec_env(sims["plain"].namespaces, **env_arguments(settings))  # as `trainer fmc --backend topics`
    summary = train(settings, tmp_path, "over_topics", env=env, progress=False)
    assert summary["env_steps"] == 800 and summary["episodes_run"] == 2  # one 400-step episode on each
    controller, data = load_weights(summary["artifact"])
    assert controller.memory_units == 4 and data["provenance"]["complete"]

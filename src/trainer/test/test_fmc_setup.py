"""The FMC trainings as a practitioner sets them up: the paper's actor exactly (no bias, DQN's single
layer of sigmoid scores), started from the PI, two learning rates, a normalised reward, a critic that
sees more than the actor, and the one-line refusals of bad settings and files."""
from __future__ import annotations

import math

import numpy as np
import pytest
import torch
import yaml

from finger_sim import FingerSim
from finger_sim.config import linear_finger
from fmc_controller import FiniteMemoryController, WeightsFileError, load_weights, pi_controller, save_weights
from fmc_controller.fmc import FmcState
from trainer.envs import CONTEXT
from trainer.rl import ACTOR_LEARNING_RATE, REFERENCE_PI, Settings, fmc_of, make_env, make_model, pi_taps

COARSE = 150


@pytest.fixture(scope="module")
def sim():
    return FingerSim(linear_finger().replace(mesh_nodes=COARSE))


def _settings(**changes) -> Settings:
    return Settings(plant="linear", mesh_nodes=COARSE, **changes)


@pytest.mark.parametrize("algorithm", ["ddpg", "sac"])
def test_the_actor_starts_as_the_pi_without_a_bias_and_keeps_no_bias(sim, algorithm):
    settings = _settings(algorithm=algorithm, learning_starts=64, gradient_steps=2, actor_delay=100)
    env = make_env(settings, sim=sim)
    model = make_model(settings, env)
    start = fmc_of(model, env)
    assert start.bias == 0.0
    kp, ki = REFERENCE_PI["linear"]
    pi = pi_controller(kp, ki, env.dt, env.p_max)
    state = FmcState((0.0,) * 5, 10e3)
    for e in (1e-4, -3e-4):  # small errors: tanh(z) ~ z, so the FMC's increment is the PI's
        u_fmc, _ = start.step(state, e, 0.0)
        u_pi, _ = pi.step(FmcState((0.0, 0.0), 10e3), e, 0.0)
        assert u_fmc - 10e3 == pytest.approx(u_pi - 10e3, rel=2e-3)
    model.learn(90)  # the critic learns, the actor waits for actor_delay samples
    assert fmc_of(model, env).weights == start.weights
    assert model.actor.optimizer.param_groups[0]["lr"] == 0.0
    model.learn(200, reset_num_timesteps=False)
    trained = fmc_of(model, env)
    assert trained.bias == 0.0 and trained.weights != start.weights  # trained, and the bias stayed out
    # two rates: the actor's own, the critic's from the schedule
    assert model.actor.optimizer.param_groups[0]["lr"] == ACTOR_LEARNING_RATE[algorithm, settings.plant]
    assert model.critic.optimizer.param_groups[0]["lr"] == settings.critic_learning_rate


@pytest.mark.parametrize("kind", ["fmc", "rl"])
def test_sac_explores_with_its_initial_std_in_every_state(sim, kind):
    """exp(log_std_init) whatever the observation: SB3 ignores log_std_init without gSDE, and its
    log-std layer's uniform draw explored with about 5-13 kPa increments a step, a different std
    for every error."""
    import torch

    settings = Settings(plant="linear", mesh_nodes=COARSE, kind=kind, algorithm="sac")
    env = make_env(settings, sim=sim)
    model = make_model(settings, env)
    log_std_init = settings_log_std_init(settings)
    rng = np.random.default_rng(0)
    observations = torch.as_tensor(rng.normal(0.0, 3.0, (16, *env.observation_space.shape)), dtype=torch.float32)
    _, log_std, _ = model.actor.get_action_dist_params(observations)
    assert torch.allclose(log_std, torch.full_like(log_std, log_std_init))


def settings_log_std_init(settings: Settings) -> float:
    from trainer.rl import sb3_arguments

    return sb3_arguments(settings)["policy_kwargs"]["log_std_init"]


def test_an_actor_validated_before_is_not_run_again(tmp_path):
    """While the actor waits out actor_delay it is the initial one, bit for bit: its validations after
    episodes 2 and 3 are episode 1's score, and cost (and count) no plant samples."""
    from trainer.rl import train

    settings = _settings(episodes=3, validation_seeds=(1000,), validate_every=1, learning_starts=64,
                         gradient_steps=1, actor_delay=100_000)
    summary = train(settings, tmp_path, "waiting", progress=False)
    rows = (tmp_path / "waiting" / "curve.csv").read_text().splitlines()[1:]
    scores = {row.split(",")[7] for row in rows}
    assert len(rows) == 3 and len(scores) == 1, rows  # validated after every episode, one score
    assert summary["validation_samples"] == 400 and summary["samples"] == 1200 + 400


def test_an_actor_with_a_bias_is_not_exported(sim):
    import torch

    settings = _settings(algorithm="ddpg")
    env = make_env(settings, sim=sim)
    model = make_model(settings, env)
    with torch.no_grad():
        model.actor.mu[0].bias.fill_(0.01)
    with pytest.raises(ValueError, match="bias.*the paper's FMC has none"):
        fmc_of(model, env)


def test_the_critic_sees_the_context_and_the_actor_only_the_errors(sim):
    settings = _settings(algorithm="ddpg")
    env = make_env(settings, sim=sim)
    assert env.observation_space.shape == (settings.memory_units + 1 + CONTEXT,)
    model = make_model(settings, env)
    assert model.actor.mu[0].in_features == settings.memory_units + 1
    assert model.critic.qf0[0].in_features == settings.memory_units + 1 + CONTEXT + 1  # + the action
    obs, _ = env.reset(seed=0)
    theta, r0 = env._last.tip_angle, env.target(0)
    assert obs[settings.memory_units + 1:].tolist() == pytest.approx([theta, r0, env.target(1), 0.0], abs=1e-6)
    # the actor's answer does not depend on the context
    other = obs.copy()
    other[settings.memory_units + 1:] = [0.5, -0.5, 0.2, 0.9]
    a1, _ = model.predict(obs, deterministic=True)
    a2, _ = model.predict(other, deterministic=True)
    assert a1 == pytest.approx(a2)
    plain = make_env(_settings(algorithm="ddpg", critic_inputs="errors"), sim=sim)
    assert plain.observation_space.shape == (settings.memory_units + 1,)


def test_fmc_dqn_is_one_layer_of_sigmoid_scores_and_exports_the_same_argmax(sim):
    settings = _settings(algorithm="dqn")
    env = make_env(settings, sim=sim)
    model = make_model(settings, env)
    layers = list(model.q_net.q_net)
    assert [type(m).__name__ for m in layers] == ["Linear", "Sigmoid"]
    controller = fmc_of(model, env)
    assert not controller.hidden_weights
    rng = np.random.default_rng(1)
    for _ in range(20):
        obs = rng.normal(0.0, 2.0, 5).astype(np.float32)
        action, _ = model.predict(obs, deterministic=True)
        assert int(np.argmax(controller.scores(obs.astype(float) * env.error_unit))) == int(action)
    hidden = make_model(_settings(algorithm="dqn", dqn_hidden_units=16, actor_init="random"), env)
    assert [type(m).__name__ for m in hidden.q_net.q_net] == ["Linear", "Sigmoid", "Linear"]


def test_fmc_dqn_starts_as_the_pi_rounded_to_the_nearest_increment(sim):
    """The single layer's scores from the PI's taps: its greedy increment is the PI's, rounded."""
    settings = _settings(algorithm="dqn")
    env = make_env(settings, sim=sim)
    model = make_model(settings, env)
    assert type(model).__name__ == "FmcDQN" and model.warmup_with_actor
    controller, taps = fmc_of(model, env), pi_taps(*REFERENCE_PI["linear"], settings)
    rng = np.random.default_rng(2)
    for _ in range(200):
        e = rng.normal(0.0, 1.0, settings.memory_units + 1)  # errors in the observation's unit (degrees)
        pi_increment = settings.action_bound * float(np.dot(taps, e))
        nearest = env.increments[np.argmin(np.abs(env.increments - pi_increment))]
        assert env.increments[int(np.argmax(controller.scores(e * env.error_unit)))] == nearest
    for name, parameter in model.q_net.state_dict().items():  # the target network starts the same
        assert torch.equal(parameter, model.q_net_target.state_dict()[name])
    hold = fmc_of(make_model(_settings(algorithm="dqn", actor_init="zero"), env), env)
    assert env.increments[int(np.argmax(hold.scores(rng.normal(0.0, 1.0, 5) * env.error_unit)))] == 0.0
    with pytest.raises(ValueError, match="actor_init 'pi' needs FMC-DQN's single layer .* with dqn_hidden_units 16 "
                                         "choose actor_init 'random'"):
        _settings(algorithm="dqn", dqn_hidden_units=16)
    assert make_model(_settings(algorithm="dqn", dqn_epsilon_start=0.1), env).exploration_initial_eps == 0.1


def test_the_normalised_reward_keeps_returns_in_the_unit_interval(sim):
    settings = _settings(algorithm="dqn")
    env = make_env(settings, sim=sim)
    env.reset(seed=3)
    rewards, paper = [], []
    for k in range(60):
        _, r, _, _, info = env.step(0 if k < 30 else len(settings.increments) - 1)
        rewards.append(r)
        paper.append(info["paper_reward"])
    gamma = settings.gamma
    assert min(rewards) >= 0.0 and max(rewards) <= 1.0 - gamma + 1e-12
    expected = [(1 - gamma) * (max(p, settings.reward_floor) - settings.reward_floor) / -settings.reward_floor
                for p in paper]
    assert rewards == pytest.approx(expected)
    with pytest.raises(ValueError, match="reward_normalisation needs a reward_floor"):
        _settings(reward_floor=None)


def test_pi_taps_are_the_pi_in_the_actors_units(sim):
    settings = _settings()
    env = make_env(settings, sim=sim)
    taps = pi_taps(1000.0, 2e5, settings)
    assert taps[0] == pytest.approx(-(1000.0 + 2e5 * env.dt) * env.error_unit / env.action_bound)
    assert taps[1] == pytest.approx(1000.0 * env.error_unit / env.action_bound) and taps[2:] == [0.0] * 3


def test_the_reference_pi_of_the_physical_finger_is_the_shipped_one():
    from finger_common.paths import config_dir

    params = yaml.safe_load((config_dir() / "pi_controller.yaml").read_text())["/**"]["ros__parameters"]
    assert REFERENCE_PI["physical"] == (params["kp"], params["ki"])


def test_an_initial_pi_file_is_read_and_one_for_another_plant_refused(tmp_path):
    good = tmp_path / "pi_controller.yaml"
    good.write_text(yaml.safe_dump({"/**": {"ros__parameters": {"kp": 1234.0, "ki": 5e5, "dt": 0.05,
                                                                 "p_max": 25e3}}}))
    assert _settings(initial_pi=str(good)).initial_gains() == (1234.0, 5e5)
    other = tmp_path / "other.yaml"
    other.write_text(yaml.safe_dump({"/**": {"ros__parameters": {"kp": 4000.0, "ki": 6.4e5, "dt": 0.05,
                                                                  "p_max": 10e3}}}))
    with pytest.raises(ValueError, match=r"other.yaml: a PI for another plant \(dt 0.05 s, p_max 10000 Pa; the "
                                         r"linear plant has dt 0.05 s, p_max 25000 Pa\)"):
        _settings(initial_pi=str(other))
    with pytest.raises(ValueError, match="missing.yaml"):
        _settings(initial_pi=str(tmp_path / "missing.yaml"))
    broken = tmp_path / "broken.yaml"
    broken.write_text("{/**: {ros__parameters: {kp: fast}}}")
    with pytest.raises(ValueError, match="broken.yaml: "):
        _settings(initial_pi=str(broken))
    assert _settings(initial_pi=str(other), actor_init="zero").actor_init == "zero"  # not read when not used


@pytest.mark.parametrize("field, value, message", [
    ("actor_learning_rate", 0.0, r"actor_learning_rate must be in \[1e-08, 1\]"),
    ("gradient_steps", 0, r"gradient_steps must be in \[1, 100\]"),
    ("exploration_sigma", 2.0, r"exploration_sigma must be in \[0, 1\]"),
    ("actor_init", "pid", "actor_init must be one of pi, zero, random"),
    ("critic_inputs", "all", "critic_inputs must be one of context, errors"),
])
def test_a_settings_value_out_of_range_is_one_line(field, value, message):
    with pytest.raises(ValueError, match=message):
        _settings(**{field: value})


def test_a_weights_file_with_a_bias_is_refused_until_converted(tmp_path):
    path = save_weights(tmp_path / "biased.yaml", FiniteMemoryController((-20.0, 2.0, 0, 0, 0), 0.002, "tanh", 8000.0,
                                                                         10e3), 0.05, {"algorithm": "test"})
    with pytest.raises(WeightsFileError, match=r"biased.yaml: bias 0.002 .* 16 Pa per step, a constant ramp .*"
                                               r"`finger sign .*biased.yaml`"):
        load_weights(path)
    data = yaml.safe_load(path.read_text())  # the conversion the message names: bias 0, then re-sign
    data["bias"] = 0.0
    path.write_text(yaml.safe_dump(data))
    from finger_common.checksum import sign

    sign(path)
    controller, _ = load_weights(path)
    assert controller.bias == 0.0
    # a centred sigmoid (offset -scale/2, bias 0) has no ramp and loads
    centred = save_weights(tmp_path / "sigmoid.yaml", FiniteMemoryController((-1.0, 0.5), 0.0, "sigmoid", 400.0, 10e3,
                                                                             offset=-200.0), 0.05, {"algorithm": "t"})
    assert load_weights(centred)[0].offset == -200.0
    assert math.isfinite(load_weights(centred)[0].weights[0])


def test_an_environment_built_for_other_settings_is_one_line(sim):
    env = make_env(_settings(critic_inputs="errors"), sim=sim)
    with pytest.raises(ValueError, match=r"observations have shape \(5,\), these settings \(4 memory units, "
                                         r"critic_inputs 'context'\) need \(9,\): build it with env_arguments"):
        make_model(_settings(), env)

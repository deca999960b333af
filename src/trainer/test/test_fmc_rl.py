"""FMC-DDPG end to end on a tiny budget: trains, keeps the best actor, exports a file the node loads."""
import numpy as np

from finger_sim import FingerConfig, FingerSim
from fmc_controller import load_weights, save_weights
from trainer import FingerTrackingEnv
from trainer.fmc_rl import train_fmc_ddpg


def test_fmc_ddpg_runs_and_exports_a_loadable_weights_file(tmp_path):
    env = FingerTrackingEnv(episode_steps=40, sim=FingerSim(FingerConfig().replace(mesh_nodes=150)))
    fmc, keep = train_fmc_ddpg(episodes=3, env=env, learning_starts=40)
    assert len(keep.episode_rewards) == 3 and keep.best_mean == max(keep.episode_rewards)
    assert fmc.memory_units == 4 and fmc.activation == "tanh" and fmc.scale == env.action_bound
    path = save_weights(tmp_path / "fmc.yaml", fmc, 0.05, {"algorithm": "test", "episodes": 3})
    loaded, data = load_weights(path)
    assert loaded.weights == fmc.weights and np.isfinite(loaded.bias)

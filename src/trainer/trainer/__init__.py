"""Training of the finger's controllers (no ROS in the core): gymnasium environments first.

The environment is registered as ``finger_trainer/FingerTracking-v0``.
"""
import gymnasium

from .envs import FingerTrackingEnv

gymnasium.register(id="finger_trainer/FingerTracking-v0", entry_point="trainer.envs:FingerTrackingEnv")

__all__ = ["FingerTrackingEnv"]

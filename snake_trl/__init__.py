"""snake_trl: the energy-saving snake gait paper as a native TorchRL pipeline on PyBullet."""

import gymnasium

from snake_trl.core import SnakeConfig, SnakeCore
from snake_trl.env import SnakeEnv
from snake_trl.metrics import episode_metrics, evaluate, summarize
from snake_trl.presets import load_preset, preset_names
from snake_trl.serpenoid import (
    SerpenoidGait,
    optimized_gait,
    serpenoid_angles,
    serpenoid_policy,
)
from snake_trl.training import load_env, load_policy
from snake_trl.transforms import EpisodeEnergy

__version__ = "0.1.0"
GYM_ID = "snake_trl/Snake-v0"

if GYM_ID not in gymnasium.registry:
    gymnasium.register(GYM_ID, entry_point="snake_trl.gym_env:SnakeGymEnv")

__all__ = [
    "GYM_ID",
    "EpisodeEnergy",
    "SerpenoidGait",
    "SnakeConfig",
    "SnakeCore",
    "SnakeEnv",
    "episode_metrics",
    "evaluate",
    "load_env",
    "load_policy",
    "load_preset",
    "optimized_gait",
    "preset_names",
    "serpenoid_angles",
    "serpenoid_policy",
    "summarize",
]

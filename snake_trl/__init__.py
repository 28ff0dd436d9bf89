"""snake_trl: the energy-saving snake gait paper as a native TorchRL pipeline on PyBullet.

The torch-free parts (`SnakeConfig`, `SnakeCore`, the presets, `snake_trl.infra.sweep`,
`snake_trl.studies.stats`, `snake_trl.infra.rundir`) import without torch; the TorchRL parts below
are imported on first use.
"""

# ruff: noqa: E402 (the quiet start comes before the package's other imports)
from snake_trl.quiet import quiet_start_of_a_command

quiet_start_of_a_command()  # before the imports below: a Ctrl-C while they load is one line

import importlib
import importlib.metadata

import gymnasium

from snake_trl.sim.config import SnakeConfig, load_preset, preset_names
from snake_trl.sim.gym_env import GYM_ID
from snake_trl.sim.single import SnakeCore

try:
    __version__ = importlib.metadata.version("snake_trl")
except importlib.metadata.PackageNotFoundError:  # a source tree that was never installed
    __version__ = "0+unknown"

if GYM_ID not in gymnasium.registry:
    gymnasium.register(
        GYM_ID,
        entry_point="snake_trl.sim.gym_env:SnakeGymEnv",
        max_episode_steps=SnakeConfig().max_episode_steps,
        # the env passes gymnasium's full checker (tests/test_gym_and_transforms.py); the
        # passive one breaks the env for good after a first reset it refused (a bad seed)
        disable_env_checker=True,
    )

_LAZY = {
    "SnakeEnv": "snake_trl.sim.env",
    "EpisodeEnergy": "snake_trl.sim.transforms",
    "episode_metrics": "snake_trl.sim.metrics",
    "evaluate": "snake_trl.sim.metrics",
    "summarize": "snake_trl.sim.metrics",
    "SerpenoidGait": "snake_trl.sim.serpenoid",
    "optimized_gait": "snake_trl.sim.presets",
    "serpenoid_angles": "snake_trl.sim.serpenoid",
    "serpenoid_policy": "snake_trl.sim.serpenoid",
    "load_env": "snake_trl.train.checkpoints",
    "load_policy": "snake_trl.train.checkpoints",
}


def __getattr__(name: str):
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'snake_trl' has no attribute {name!r}")


def __dir__():
    return sorted([*globals(), *_LAZY])


__all__ = ["GYM_ID", "SnakeConfig", "SnakeCore", "load_preset", "preset_names", *_LAZY]

"""``snake_trl/Snake-v1``: the same `SnakeCore` physics behind Gymnasium's API, for SB3."""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from snake_trl.sim.config import SnakeConfig
from snake_trl.sim.keys import INFO_KEYS
from snake_trl.sim.single import SnakeCore

GYM_ID = "snake_trl/Snake-v1"
"""The id ``import snake_trl`` registers this env under."""


NO_LIMIT = 10**9
"""The env's own step limit where Gymnasium's ``TimeLimit`` sets the real one."""


class SnakeGymEnv(gym.Env):
    """`snake_trl.SnakeEnv`'s robot and task as a `gymnasium.Env`.

    Keyword arguments are `SnakeConfig` fields; ``preset`` starts from an ``envs/`` preset.
    ``info`` is flat (numbers and arrays only, so vector envs and TorchRL's ``GymEnv`` batch
    it): the power and positions under the names the TorchRL env uses, each reward term as
    ``reward_<term>`` and ``physics_fault``. The time limit is Gymnasium's ``TimeLimit``, as
    for Gymnasium's own envs: the registered id's 1800 steps, or ``gymnasium.make(...,
    max_episode_steps=N)``'s N (``-1``, Gymnasium's own "no ``TimeLimit``": an episode then
    ends only at the target or a fault); the env itself truncates only where it is given a
    ``max_episode_steps`` of its own (``SnakeGymEnv(max_episode_steps=N)``). A step is one
    decision: with ``action_repeat`` k, ``TimeLimit``'s N is N decisions (N k control steps).
    Reset noise, if any, comes from Gymnasium's ``np_random``.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(self, preset: str | None = None, render_mode: str | None = None, **kwargs):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(
                f"render_mode={render_mode!r} is not accepted; accepted: None, 'rgb_array'"
            )
        # no limit of its own unless given one: TimeLimit's is the limit (see above)
        kwargs.setdefault("max_episode_steps", NO_LIMIT)
        if preset is None:
            self.config = SnakeConfig(**kwargs)
        else:  # "" too: SnakeConfig.from_preset names what it accepts
            self.config = SnakeConfig.from_preset(preset, **kwargs)
        self.snake = SnakeCore(self.config)
        self.render_mode = render_mode
        low, high = self.config.action_low, self.config.action_high
        self.action_space = gym.spaces.Box(
            low.astype(np.float32), high.astype(np.float32), dtype=np.float32
        )
        size = self.config.observation_size
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (size,), dtype=np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Gymnasium's reset. The env takes no reset options (its start's noise is the config's
        ``reset_noise``): any given are refused, not dropped."""
        if options:
            raise ValueError(
                f"options={options!r} is not accepted: this env takes no reset options; "
                "accepted: None or {} (a start's noise is set by make(..., reset_noise=x))"
            )
        if isinstance(seed, int) and seed >= 2**64:  # as SnakeEnv's (gymnasium checks the rest)
            raise ValueError(f"seed={seed!r} is out of range; accepted: an integer in [0, 2**64)")
        super().reset(seed=seed)
        noise = self.config.reset_noise
        angles = (
            self.np_random.uniform(-noise, noise, self.config.num_joints) if noise > 0 else None
        )
        out = self.snake.reset(angles)
        return out["observation"].astype(np.float32), self._info(out)

    def step(self, action):
        """Gymnasium's step; `action` is checked by `SnakeCore.step`."""
        out = self.snake.step(action)
        info = self._info(out)
        info.update({f"reward_{k}": v for k, v in out["reward_terms"].items()})
        info["physics_fault"] = out["physics_fault"]
        return (
            out["observation"].astype(np.float32),
            out["reward"],
            out["terminated"],
            out["truncated"],
            info,
        )

    @staticmethod
    def _info(out: dict) -> dict:
        return {k: out[k] for k in INFO_KEYS if k in out}

    def render(self):
        return self.snake.render() if self.render_mode == "rgb_array" else None

    def close(self):
        self.snake.close()

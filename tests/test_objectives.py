"""The speed-constrained energy objective, on hand-made batches."""

import re

import pytest
import torch
from tensordict import TensorDict

from snake_trl.errors import ConfigError
from snake_trl.sim.config import GRAVITY, SnakeConfig
from snake_trl.train.objectives import ObjectiveConfig, SpeedConstrainedEnergy, make_objective

ENV = SnakeConfig(num_joints=5, action_mode="omega")  # 6 spheres of 1 kg, 1/30 s steps


def batch(progress, abs_power):
    steps = len(progress)
    step = TensorDict(
        {
            "progress_m": torch.tensor(progress, dtype=torch.float32).reshape(steps, 1),
            "joint_abs_power": torch.tensor(abs_power, dtype=torch.float32).reshape(steps, 5),
            "reward": torch.zeros(steps, 1),
        },
        [steps],
    )
    return TensorDict({"next": step}, [steps])


def test_the_reward_is_the_lagrangian_of_speed_and_cost_of_transport():
    cfg = ObjectiveConfig(name="speed_constrained", target_speed=0.3, multiplier=2.0, scale=10.0)
    objective = make_objective(cfg, ENV)
    data = batch([0.02, 0.0], [[3.0] * 5, [0.0] * 5])
    objective.relabel(data)
    weight, dt = 6 * GRAVITY, 1 / 30
    expected = [
        10 * (2.0 * (0.02 - 0.3 * dt) - 15.0 * dt / weight),
        10 * (2.0 * (0.0 - 0.3 * dt)),
    ]
    assert data["next", "reward"].squeeze(-1).tolist() == pytest.approx(expected, rel=1e-5)
    assert make_objective(ObjectiveConfig(), ENV) is None, "the paper's reward is the env's"


def test_the_multiplier_rises_while_too_slow_and_falls_when_fast_never_below_zero():
    objective = SpeedConstrainedEnergy(
        ObjectiveConfig(name="speed_constrained", target_speed=0.3, multiplier=1.0), ENV
    )
    slow = batch([0.15 / 30] * 4, [[1.0] * 5] * 4)  # 0.15 m/s, half the target
    logged = objective.ascend(slow)
    assert logged["batch_speed_mps"] == pytest.approx(0.15, rel=1e-5)
    assert objective.multiplier == pytest.approx(1.0 + 0.5 * 0.5, rel=1e-5)
    fast = batch([0.9 / 30] * 4, [[1.0] * 5] * 4)  # 0.9 m/s, three times it
    for _ in range(3):
        objective.ascend(fast)
    assert objective.multiplier == 0.0
    restored = SpeedConstrainedEnergy(ObjectiveConfig(name="speed_constrained"), ENV)
    objective.multiplier = 1.7
    restored.load_state_dict(objective.state_dict())
    assert restored.multiplier == 1.7
    for bad in (float("nan"), -1.0, float("inf")):  # a checkpoint's, edited: one line on resume
        with pytest.raises(ValueError, match="multiplier=.*; accepted: a finite number >= 0"):
            restored.load_state_dict({"multiplier": torch.tensor(bad)})
    assert restored.multiplier == 1.7


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"name": "fastest"}, "objective.name='fastest' is not known; accepted: paper, speed"),
        ({"target_speed": 0.0}, "objective.target_speed=0.0 is out of range"),
        ({"multiplier": -1.0}, "objective.multiplier=-1.0 is out of range"),
        ({"multiplier_lr": float("nan")}, "objective.multiplier_lr=nan"),
    ],
)
def test_bad_objective_settings(kwargs, message):
    with pytest.raises(ConfigError, match=re.escape(message)):
        ObjectiveConfig(**kwargs)

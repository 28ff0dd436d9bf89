"""The paper's actor and critic."""

from __future__ import annotations

import math

import torch
from tensordict.nn import AddStateIndependentNormalScale, InteractionType, TensorDictModule
from torch import nn
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator

from snake_trl.core import SnakeConfig

HIDDEN = (100, 50, 25)
"""The paper's actor and critic: three tanh layers of 100, 50 and 25 units (Tables IV, V)."""


def make_models(
    cfg: SnakeConfig,
    interaction: InteractionType = InteractionType.RANDOM,
    init_scale: float = 1.0,
    zero_init: bool = False,
) -> tuple[ProbabilisticActor, ValueOperator]:
    """The paper's actor (a TanhNormal over the action bounds) and critic, for the env `cfg`.

    `interaction` is the actor's behaviour outside any ``set_exploration_type`` context;
    `init_scale` the actor's initial standard deviation before the tanh. `zero_init` zeroes the
    actor's output layer, so its mean action starts at the middle of the bounds whatever it
    observes: in a residual mode, a zero correction, the equation gait itself.
    """
    n_obs, n_act = cfg.observation_size, len(cfg.action_low)
    low = torch.as_tensor(cfg.action_low, dtype=torch.float32)
    high = torch.as_tensor(cfg.action_high, dtype=torch.float32)
    mean = MLP(
        in_features=n_obs, out_features=n_act, num_cells=list(HIDDEN), activation_class=nn.Tanh
    )
    if zero_init:
        nn.init.zeros_(mean[-1].weight)
        nn.init.zeros_(mean[-1].bias)
    actor_net = nn.Sequential(
        mean,
        AddStateIndependentNormalScale(n_act, scale_lb=1e-4, init_value=math.log(init_scale)),
    )
    actor = ProbabilisticActor(
        TensorDictModule(actor_net, in_keys=["observation"], out_keys=["loc", "scale"]),
        in_keys=["loc", "scale"],
        distribution_class=TanhNormal,
        distribution_kwargs={"low": low, "high": high, "tanh_loc": False},
        return_log_prob=True,
        default_interaction_type=interaction,
    )
    critic = ValueOperator(
        MLP(in_features=n_obs, out_features=1, num_cells=list(HIDDEN), activation_class=nn.Tanh),
        in_keys=["observation"],
    )
    return actor, critic

"""PPO learns the paper's snake gait (17 joints, the agent picks omega every 1/30 s).

    python recipes/ppo_snake.py                                  # the paper's setting
    python recipes/ppo_snake.py collector.total_frames=50000 seed=3
    python recipes/ppo_snake.py resume=artifacts/runs/<run>/last.pt

Every config field below can be set as ``group.field=value``. The run directory gets the
resolved config, the torchrl logger's CSV files, ``last.pt`` / ``best.pt`` and ``eval.json``.

Budget. The paper's Table II lists "total timesteps 2e4" and "batch size 5e4", which contradict
each other and the 145k steps of its Fig. 6. Its conclusion says training converges after 100k
steps, so we train for 100k frames, in 50 batches of 2000 (2 workers x 10 snakes x 100
steps); benchmarks/RESULTS.md has the loop's speed.
`collector.total_frames=150000` runs the Fig. 6 budget.
"""

from __future__ import annotations

from snake_trl.cli import quiet_start

quiet_start(__name__)  # a Ctrl-C while torch loads: "interrupted", exit 130, no traceback

import sys
from dataclasses import dataclass, field

import torch
from torchrl.objectives import ClipPPOLoss, HardUpdate
from torchrl.objectives.value import GAE

from snake_trl.cli import run_recipe
from snake_trl.sim.checks import check, counts
from snake_trl.train.checkpoints import actor_feedback
from snake_trl.train.collection import (
    make_collector,
    make_minibatch_buffer,
    ppo_minibatch_keys,
)
from snake_trl.train.config import MAX_PASSES, RecipeConfig, check_mini_batch
from snake_trl.train.exploration import exploring_policy
from snake_trl.train.loop import Recipe, Trainer
from snake_trl.train.models import make_models
from snake_trl.train.objectives import ObjectiveConfig, make_objective
from snake_trl.train.run import load_recipe_config

RECIPE = Recipe(name="ppo_snake", label="PPO")


@dataclass
class LossConfig:
    gamma: float = 0.95
    """Discount factor (Table II): a horizon of 1/(1 - gamma) decisions, each
    env.overrides.action_repeat/30 s (the run prints it; 0.95 is 20 decisions, 0.67 s)."""
    gae_lambda: float = 0.95
    """GAE lambda (Table II)."""
    clip_epsilon: float = 0.2
    """PPO clip range (Table II)."""
    critic_coeff: float = 0.5
    """Value-loss coefficient (Table II)."""
    entropy_coeff: float = 0.0
    """Entropy bonus; 0 skips the TanhNormal entropy estimate."""
    epochs: int = 20
    """Passes over each batch (Table II), at most 1000."""
    mini_batch_size: int = 250
    """Frames per gradient step."""

    def __post_init__(self):
        check("loss.gamma", self.gamma, 0, 1, low_open=True)
        check("loss.gae_lambda", self.gae_lambda, 0, 1)
        check("loss.clip_epsilon", self.clip_epsilon, 0, 1, low_open=True, high_open=True)
        check("loss.critic_coeff", self.critic_coeff, 0, low_open=True)
        check("loss.entropy_coeff", self.entropy_coeff, 0)
        check("loss.epochs", self.epochs, 1, MAX_PASSES, integer=True)
        counts("loss", mini_batch_size=self.mini_batch_size)


@dataclass
class Config(RecipeConfig):
    loss: LossConfig = field(default_factory=LossConfig)
    objective: ObjectiveConfig = field(default_factory=ObjectiveConfig)

    def __post_init__(self):
        check_mini_batch(self)
        super().__post_init__()


def main(argv: list[str]) -> None:
    cfg, checkpoint = load_recipe_config(Config, RECIPE.name, argv)
    snake = cfg.env.snake()  # the SnakeConfig: body and task
    torch.manual_seed(cfg.seed)
    torch.set_num_threads(1)

    # Create the models
    noise, feedback = cfg.exploration.noise, actor_feedback(cfg, snake, checkpoint)
    actor, critic = make_models(
        snake,
        init_scale=cfg.model.init_scale,
        zero_init=cfg.model.zero_init,
        noise=noise,
        feedback=feedback,
    )
    # The collector's policy: the actor, its draws correlated in time if exploration.noise says
    policy = exploring_policy(actor, noise, snake)

    # Create the advantage module, the loss and the optimizer
    advantage = GAE(
        gamma=cfg.loss.gamma, lmbda=cfg.loss.gae_lambda, value_network=critic, average_gae=False
    )
    lagged = cfg.collector.policy_lag > 0
    loss_module = ClipPPOLoss(
        actor,
        critic,
        clip_epsilon=cfg.loss.clip_epsilon,
        entropy_bonus=cfg.loss.entropy_coeff > 0,
        entropy_coeff=cfg.loss.entropy_coeff,
        critic_coeff=cfg.loss.critic_coeff,
        loss_critic_type="l2",
        normalize_advantage=True,
        # A batch collected one update behind (collector.policy_lag=1): decoupled PPO, the clip
        # around the policy the update starts from, the surrogate weighted by pi / pi_behaviour
        delay_actor=lagged,
    )
    proximal = HardUpdate(loss_module, value_network_update_interval=1) if lagged else None
    optim = torch.optim.Adam(loss_module.parameters(), lr=cfg.optim.lr)

    # Create the replay buffer for the minibatch epochs, and the keys the loss reads from it
    buffer = make_minibatch_buffer(cfg.collector.frames_per_batch, cfg.loss.mini_batch_size)
    minibatch_keys = ppo_minibatch_keys(loss_module)

    # The objective: the env's (paper) reward, or one that prices energy
    # (snake_trl.train.objectives)
    objective = make_objective(cfg.objective, snake)

    # Create the run: logger, checkpoints, evaluation (and the state of a resumed run)
    state = {"adam": optim, "sampler": buffer.sampler}
    if objective is not None:
        state["objective"] = objective
    trainer = Trainer(RECIPE, cfg, snake, {"actor": actor, "critic": critic}, state, checkpoint)

    # Create the collector: env.num_workers processes, each stepping env.num_envs snakes
    collector = make_collector(
        snake,
        cfg.seed,
        policy,
        cfg.collector.frames_per_batch,
        trainer.remaining_frames,
        cfg.env.num_workers,
        start_frames=trainer.frames,
        num_envs=cfg.env.num_envs,
        policy_lag=cfg.collector.policy_lag,
        exploration=cfg.exploration,
    )

    # The PPO update: epochs of clipped-surrogate minibatch steps, advantages recomputed
    epochs, max_grad_norm = cfg.loss.epochs, cfg.optim.max_grad_norm

    def step(batch):
        loss = loss_module(batch)
        total = loss["loss_objective"] + loss["loss_critic"]
        if "loss_entropy" in loss:
            total = total + loss["loss_entropy"]
        optim.zero_grad()
        total.backward()
        torch.nn.utils.clip_grad_norm_(loss_module.parameters(), max_grad_norm)
        optim.step()
        return loss.detach()

    if cfg.optim.compile:
        step = torch.compile(step)

    def update(data):
        if objective is not None:
            objective.relabel(data)
        if lagged:
            proximal.step()  # the proximal policy: the actor as this update starts
        losses = []
        for _ in range(epochs):
            with torch.no_grad():
                advantage(data)
            buffer.extend(data.select(*minibatch_keys, strict=False).reshape(-1))
            for batch in buffer:
                trainer.check_stop()  # a signal stops the update between two minibatches
                losses.append(step(batch))
        stats = torch.stack(losses).apply(lambda x: x.float().mean(), batch_size=[])
        metrics = {k: v.item() for k, v in stats.items()}
        if objective is not None:
            metrics.update(objective.ascend(data))
        return metrics

    # Train, evaluating as we go
    trainer.train(collector, update, policy)


if __name__ == "__main__":
    sys.exit(run_recipe(main, sys.argv[1:]))

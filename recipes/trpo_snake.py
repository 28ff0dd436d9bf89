"""TRPO learns the paper's snake gait, with the trust-region step of `snake_trl.train.trpo`.

    python recipes/trpo_snake.py                                 # the paper's setting
    python recipes/trpo_snake.py loss.max_kl=0.02 seed=3

It shares the env, the models, the run directory, the logging, the checkpoints and the
evaluation with `recipes/ppo_snake.py` (all in `snake_trl.train.loop`); what differs is the
``loss`` group and the update below: one natural-gradient policy step per batch inside a KL
trust region, then the critic fitted by Adam on the same batch.

Budget. Table III gives 2,000 steps per batch and Fig. 7 trains for 100k steps: 50 batches.
"""

from __future__ import annotations

from snake_trl.cli import quiet_start

quiet_start(__name__)  # a Ctrl-C while torch loads: "interrupted", exit 130, no traceback

import sys
from dataclasses import dataclass, field

import torch
from torchrl.objectives.value import GAE

from snake_trl.cli import run_recipe
from snake_trl.sim.checks import check, counts
from snake_trl.train.checkpoints import actor_feedback
from snake_trl.train.collection import make_collector, make_minibatch_buffer
from snake_trl.train.config import MAX_PASSES, OptimConfig, RecipeConfig, check_mini_batch
from snake_trl.train.exploration import exploring_policy
from snake_trl.train.loop import Recipe, Trainer
from snake_trl.train.models import make_models
from snake_trl.train.run import load_recipe_config
from snake_trl.train.trpo import TRPOStep

RECIPE = Recipe(name="trpo_snake", label="TRPO")


@dataclass
class LossConfig:
    gamma: float = 0.99
    """Discount factor (Table III): a horizon of 1/(1 - gamma) decisions, each
    env.overrides.action_repeat/30 s (the run prints it; 0.99 is 100 decisions, 3.3 s)."""
    gae_lambda: float = 0.98
    """GAE lambda (Table III)."""
    max_kl: float = 0.01
    """The trust region: mean KL(old || new) after a step (Table III's KL threshold)."""
    damping: float = 0.1
    """Added to the Fisher matrix's diagonal in the conjugate-gradient solve."""
    cg_iters: int = 10
    """Conjugate-gradient iterations."""
    backtrack: float = 0.5
    """Line-search step shrink factor."""
    max_backtracks: int = 10
    """Line-search tries before the step is abandoned and the parameters restored."""
    value_epochs: int = 20
    """Passes of Adam over each batch to fit the critic (Table III's 20 epochs)."""
    mini_batch_size: int = 250
    """Frames per critic gradient step."""

    def __post_init__(self):
        check("loss.gamma", self.gamma, 0, 1, low_open=True)
        check("loss.gae_lambda", self.gae_lambda, 0, 1)
        check("loss.max_kl", self.max_kl, 0, 1, low_open=True)
        check("loss.damping", self.damping, 0)
        check("loss.backtrack", self.backtrack, 0, 1, low_open=True, high_open=True)
        check("loss.cg_iters", self.cg_iters, 1, MAX_PASSES, integer=True)
        check("loss.max_backtracks", self.max_backtracks, 1, MAX_PASSES, integer=True)
        check("loss.value_epochs", self.value_epochs, 1, MAX_PASSES, integer=True)
        counts("loss", mini_batch_size=self.mini_batch_size)


@dataclass
class Config(RecipeConfig):
    loss: LossConfig = field(default_factory=LossConfig)
    optim: OptimConfig = field(default_factory=lambda: OptimConfig(lr=1e-3))
    """The critic's Adam (the policy moves by the trust-region step, not by lr)."""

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

    # Create the advantage module, the trust-region step and the critic's optimizer
    advantage = GAE(
        gamma=cfg.loss.gamma, lmbda=cfg.loss.gae_lambda, value_network=critic, average_gae=False
    )
    trpo = TRPOStep(
        actor,
        max_kl=cfg.loss.max_kl,
        damping=cfg.loss.damping,
        cg_iters=cfg.loss.cg_iters,
        backtrack=cfg.loss.backtrack,
        max_backtracks=cfg.loss.max_backtracks,
        behaviour_ratio=cfg.collector.policy_lag > 0,  # a batch collected one update behind
    )
    critic_optim = torch.optim.Adam(critic.parameters(), lr=cfg.optim.lr)

    # Create the replay buffer for the critic's epochs
    buffer = make_minibatch_buffer(cfg.collector.frames_per_batch, cfg.loss.mini_batch_size)

    # Create the run: logger, checkpoints, evaluation (and the state of a resumed run)
    trainer = Trainer(
        RECIPE,
        cfg,
        snake,
        {"actor": actor, "critic": critic},
        {"critic_adam": critic_optim, "sampler": buffer.sampler},
        checkpoint,
    )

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

    # The TRPO update: one trust-region policy step, then the critic fitted on the batch
    value_epochs, max_grad_norm = cfg.loss.value_epochs, cfg.optim.max_grad_norm

    def critic_step(batch):
        loss = (critic(batch)["state_value"] - batch["value_target"]).pow(2).mean()
        critic_optim.zero_grad()
        loss.backward()
        torch.nn.utils.clip_grad_norm_(critic.parameters(), max_grad_norm)
        critic_optim.step()
        return loss.detach()

    if cfg.optim.compile:
        critic_step = torch.compile(critic_step)

    def update(data):
        with torch.no_grad():
            advantage(data)
        flat = data.reshape(-1)
        info = trpo.step(flat)
        buffer.extend(flat.select(*critic.in_keys, "value_target"))
        critic_losses = []
        for _ in range(value_epochs):
            for batch in buffer:
                trainer.check_stop()  # a signal stops the update between two minibatches
                critic_losses.append(critic_step(batch).item())
        return {**info, "loss_critic": sum(critic_losses) / len(critic_losses)}

    # Train, evaluating as we go
    trainer.train(collector, update, policy)


if __name__ == "__main__":
    sys.exit(run_recipe(main, sys.argv[1:]))

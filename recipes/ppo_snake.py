"""PPO learns the paper's snake gait (17 joints, the agent picks omega every 1/30 s).

    python recipes/ppo_snake.py                                  # the paper's setting
    python recipes/ppo_snake.py collector.total_frames=50000 seed=3
    python recipes/ppo_snake.py resume=artifacts/runs/<run>/last.pt

Every config field below can be set as ``group.field=value``. The run directory gets the
resolved config, the torchrl logger's CSV files, ``last.pt`` / ``best.pt`` and ``eval.json``.

Budget. The paper's Table II lists "total timesteps 2e4" and "batch size 5e4", which contradict
each other and the 145k steps of its Fig. 6. Its conclusion says training converges after 100k
steps, so we train for 100k frames, in 50 batches of 2000 (1000 per worker): on 2 cores that is
about 10 minutes. `collector.total_frames=150000` runs the Fig. 6 budget.
"""

from __future__ import annotations

import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import torch
import tqdm
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

from snake_trl.config import (
    CollectorConfig,
    ConfigError,
    EnvConfig,
    EvalConfig,
    LoggerConfig,
    OptimConfig,
    parse_config,
)
from snake_trl.training import (
    EPISODE_KEYS,
    Run,
    env_kwargs,
    episode_records,
    evaluate_policy,
    load_checkpoint,
    make_env,
    make_models,
    write_json_atomic,
)

RECIPE = "ppo_snake"


@dataclass
class LossConfig:
    gamma: float = 0.95
    """Discount factor (Table II)."""
    gae_lambda: float = 0.95
    """GAE lambda (Table II)."""
    clip_epsilon: float = 0.2
    """PPO clip range (Table II)."""
    critic_coeff: float = 0.5
    """Value-loss coefficient (Table II)."""
    entropy_coeff: float = 0.0
    """Entropy bonus; 0 skips the TanhNormal entropy estimate."""
    epochs: int = 20
    """Passes over each batch (Table II)."""
    mini_batch_size: int = 250
    """Frames per gradient step."""


@dataclass
class Config:
    seed: int = 0
    """Seeds torch, the env workers (seed + w) and the evaluation env."""
    resume: str | None = None
    """A last.pt or best.pt to continue from: frames, weights, optimizer and RNG."""
    env: EnvConfig = field(default_factory=EnvConfig)
    collector: CollectorConfig = field(default_factory=CollectorConfig)
    loss: LossConfig = field(default_factory=LossConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)


def main(argv: list[str]) -> None:
    cfg = parse_config(Config, argv)
    ckpt = None
    if cfg.resume:
        ckpt = load_checkpoint(cfg.resume)
        if ckpt["recipe"] != RECIPE:
            raise ConfigError(f"resume={cfg.resume!r} is a {ckpt['recipe']} checkpoint")
        cfg = parse_config(Config, argv, base=ckpt["config"])
    kwargs = env_kwargs(cfg.env)
    torch.manual_seed(cfg.seed)
    torch.set_num_threads(1)

    # Create the env and its transforms
    train_env = make_env(kwargs, cfg.seed, cfg.env.num_workers)

    # Create the models
    actor, critic = make_models(kwargs)

    # Create the advantage module, the loss and the optimizer
    advantage = GAE(
        gamma=cfg.loss.gamma, lmbda=cfg.loss.gae_lambda, value_network=critic, average_gae=False
    )
    loss_module = ClipPPOLoss(
        actor,
        critic,
        clip_epsilon=cfg.loss.clip_epsilon,
        entropy_bonus=cfg.loss.entropy_coeff > 0,
        entropy_coeff=cfg.loss.entropy_coeff,
        critic_coeff=cfg.loss.critic_coeff,
        loss_critic_type="l2",
        normalize_advantage=True,
    )
    optim = torch.optim.Adam(loss_module.parameters(), lr=cfg.optim.lr)

    frames, best_score = 0, -float("inf")
    run = Run(RECIPE, cfg, directory=None if ckpt is None else Path(cfg.resume).parent)
    if ckpt is not None:
        actor.load_state_dict(ckpt["actor"])
        critic.load_state_dict(ckpt["critic"])
        optim.load_state_dict(ckpt["optim"])
        torch.set_rng_state(ckpt["rng"])
        frames, best_score = ckpt["frames"], ckpt["best_score"]
    if frames >= cfg.collector.total_frames:
        raise ConfigError(
            f"collector.total_frames={cfg.collector.total_frames} is not above "
            f"the {frames} frames the checkpoint already has"
        )

    # Create the collector
    collector = Collector(
        train_env,
        actor,
        frames_per_batch=cfg.collector.frames_per_batch,
        total_frames=cfg.collector.total_frames - frames,
        auto_register_policy_transforms=False,
    )

    # Create the replay buffer for the minibatch epochs
    buffer = TensorDictReplayBuffer(
        storage=LazyTensorStorage(cfg.collector.frames_per_batch),
        sampler=SamplerWithoutReplacement(),
        batch_size=cfg.loss.mini_batch_size,
    )

    def checkpoint(name):
        run.save(
            name,
            {
                "frames": frames,
                "best_score": best_score,
                "env_kwargs": kwargs,
                "actor": actor.state_dict(),
                "critic": critic.state_dict(),
                "optim": optim.state_dict(),
                "rng": torch.get_rng_state(),
            },
        )

    def evaluation(episodes):
        nonlocal best_score
        summary, results = evaluate_policy(actor, kwargs, episodes, cfg.seed)
        run.log({f"eval/{k}": v for k, v in summary.items()}, frames)
        if summary["episode_return"] > best_score:
            best_score = summary["episode_return"]
            checkpoint("best")
        return summary, results

    # The training loop
    epochs, max_grad_norm = cfg.loss.epochs, cfg.optim.max_grad_norm
    total_frames = cfg.collector.total_frames
    next_eval = (frames // cfg.eval.interval_frames + 1) * cfg.eval.interval_frames
    pbar = tqdm.tqdm(
        total=total_frames, initial=frames, disable=not cfg.logger.progress_bar, file=sys.stdout
    )
    start = time.perf_counter()
    try:
        for data in collector:
            collected = time.perf_counter()
            frames += data.numel()
            for episode in episode_records(data, kwargs):
                run.log({f"train/{k}": episode[k] for k in EPISODE_KEYS}, frames)
                pbar.set_postfix(
                    reward=f"{episode['episode_return']:.1f}",
                    power=f"{episode['mean_abs_power_w']:.1f}W",
                )

            losses = []
            for _ in range(epochs):
                with torch.no_grad():
                    advantage(data)
                buffer.extend(data.reshape(-1))
                for batch in buffer:
                    loss = loss_module(batch)
                    total = loss["loss_objective"] + loss["loss_critic"]
                    if "loss_entropy" in loss:
                        total = total + loss["loss_entropy"]
                    optim.zero_grad()
                    total.backward()
                    torch.nn.utils.clip_grad_norm_(loss_module.parameters(), max_grad_norm)
                    optim.step()
                    losses.append(loss.detach())
            collector.update_policy_weights_()
            stats = torch.stack(losses).apply(lambda x: x.float().mean(), batch_size=[])
            run.log({f"losses/{k}": v.item() for k, v in stats.items()}, frames)
            now = time.perf_counter()
            run.log(
                {
                    "charts/frames_per_s": data.numel() / (now - start),
                    "charts/collect_s": collected - start,
                    "charts/update_s": now - collected,
                },
                frames,
            )
            start = now
            pbar.update(frames - pbar.n)

            if next_eval <= frames < total_frames:  # the final evaluation covers the last
                next_eval += cfg.eval.interval_frames
                evaluation(cfg.eval.episodes)
            checkpoint("last")
    except KeyboardInterrupt:
        checkpoint("last")
        print(f"interrupted at {frames} frames; resume with resume={run.dir / 'last.pt'}")
        raise SystemExit(130) from None
    finally:
        pbar.close()
        collector.shutdown()

    # The final deterministic evaluation
    summary, episodes = evaluation(cfg.eval.final_episodes)
    write_json_atomic(
        {"frames": frames, "summary": summary, "episodes": episodes}, run.dir / "eval.json"
    )
    shown = ("reach_rate", "time_to_target_s", "speed_mps", "mean_abs_power_w")
    print(
        f"{frames} frames; final evaluation: " + ", ".join(f"{k}={summary[k]:.3f}" for k in shown)
    )
    print(f"run directory: {run.dir}")


if __name__ == "__main__":
    try:
        main(sys.argv[1:])
    except ConfigError as err:
        print(f"error: {err}", file=sys.stderr)
        raise SystemExit(2) from None

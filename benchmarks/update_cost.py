"""The PPO update's cost a batch: minibatches of the whole batch against the keys the loss reads.

    python benchmarks/update_cost.py                 # 3 rounds of each side
    python benchmarks/update_cost.py --repeats 5

One 2000-frame batch (10 snakes x 200 steps of the paper's env under an untrained actor) gets the
PPO recipe's update (20 epochs of GAE then 8 minibatches of 250 through `ClipPPOLoss`, Adam and
gradient clipping, the recipe's default hyperparameters) twice per round: once with the whole
batch in the minibatch buffer (every observation, metric and ``next`` entry copied into each
minibatch, as the recipe did before), once with only the keys the loss reads from a minibatch
(`snake_trl.train.collection.ppo_minibatch_keys`). Both start from the same weights and sampler
seed; the script checks that they end on the same parameters, bit for bit, and prints each
side's seconds per batch (the fastest of ``--repeats``, the sides alternating) and their ratio,
of the fastest runs and the median of the rounds' ratios.
One process, one torch thread.
"""

from __future__ import annotations

import argparse
import copy
import importlib.util
import statistics
import sys
import time
from pathlib import Path

import torch
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

from snake_trl import SnakeEnv
from snake_trl.train.collection import make_minibatch_buffer, ppo_minibatch_keys
from snake_trl.train.models import make_models

ROOT = Path(__file__).resolve().parents[1]


def recipe_loss_config():
    spec = importlib.util.spec_from_file_location("ppo_snake", ROOT / "recipes" / "ppo_snake.py")
    module = sys.modules["ppo_snake"] = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)  # registered first: its dataclasses look their module up
    return module.Config()


def update(data, actor, critic, cfg, select: bool) -> tuple[float, torch.Tensor]:
    """Seconds of one recipe update on `data`, and the parameters it ends on."""
    torch.manual_seed(1)
    loss_cfg = cfg.loss
    advantage = GAE(
        gamma=loss_cfg.gamma, lmbda=loss_cfg.gae_lambda, value_network=critic, average_gae=False
    )
    loss_module = ClipPPOLoss(
        actor,
        critic,
        clip_epsilon=loss_cfg.clip_epsilon,
        entropy_bonus=False,
        critic_coeff=loss_cfg.critic_coeff,
        loss_critic_type="l2",
        normalize_advantage=True,
    )
    minibatch_keys = ppo_minibatch_keys(loss_module)
    optim = torch.optim.Adam(loss_module.parameters(), lr=cfg.optim.lr)
    buffer = make_minibatch_buffer(cfg.collector.frames_per_batch, loss_cfg.mini_batch_size)
    data = data.clone()
    start = time.perf_counter()
    for _ in range(loss_cfg.epochs):
        with torch.no_grad():
            advantage(data)
        buffer.extend((data.select(*minibatch_keys, strict=False) if select else data).reshape(-1))
        for batch in buffer:
            loss = loss_module(batch)
            optim.zero_grad()
            (loss["loss_objective"] + loss["loss_critic"]).backward()
            torch.nn.utils.clip_grad_norm_(loss_module.parameters(), cfg.optim.max_grad_norm)
            optim.step()
    seconds = time.perf_counter() - start
    return seconds, torch.cat([p.detach().flatten() for p in loss_module.parameters()])


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3, help="rounds of each side")
    args = parser.parse_args()
    if args.repeats < 1:
        parser.error(f"--repeats {args.repeats} is out of range; accepted: >= 1")
    torch.set_num_threads(1)
    torch.manual_seed(0)
    cfg = recipe_loss_config()
    env = SnakeEnv(num_envs=cfg.env.num_envs, seed=0)
    actor, critic = make_models(env.config)
    steps = cfg.collector.frames_per_batch // cfg.env.num_envs
    with torch.no_grad():
        data = env.rollout(steps, actor, break_when_any_done=False)
    start = copy.deepcopy((actor.state_dict(), critic.state_dict()))
    seconds, params = {False: [], True: []}, {}
    for _ in range(args.repeats):
        for select in (False, True):
            actor.load_state_dict(start[0])
            critic.load_state_dict(start[1])
            took, params[select] = update(data, actor, critic, cfg, select)
            seconds[select].append(took)
    same = torch.equal(params[False], params[True])
    whole, keys = min(seconds[False]), min(seconds[True])
    print(f"{data.numel()} frames a batch, {len(list(data.keys(True, True)))} entries in it")
    print("| minibatches of | s/batch (each round) |\n|---|---|")
    for name, select in (("the whole batch", False), ("the loss's keys", True)):
        each = ", ".join(f"{s:.3f}" for s in seconds[select])
        print(f"| {name} | {min(seconds[select]):.3f} ({each}) |")
    rounds = [a / b for a, b in zip(seconds[False], seconds[True], strict=True)]
    print(
        f"ratio, whole / keys: {whole / keys:.2f} of the fastest runs, "
        f"{statistics.median(rounds):.2f} the median round "
        f"({min(rounds):.2f}-{max(rounds):.2f}); "
        f"the same parameters at the end: {same}"
    )
    if not same:
        raise SystemExit("the two updates ended on different parameters")


if __name__ == "__main__":
    main()

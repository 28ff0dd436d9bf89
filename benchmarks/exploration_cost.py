"""What exploration costs in energy: the training episodes' CoT over the deterministic policy's.

    python benchmarks/exploration_cost.py                       # the residual PPO seed 0
    python benchmarks/exploration_cost.py --checkpoint <run>/last.pt --starts 0-7
    python benchmarks/exploration_cost.py --runs <sweep> [<sweep> ...]   # from training logs

One checkpoint plays the perturbed starts (``reset_noise`` 0.05, start ``k`` the first reset of
``SnakeEnv(seed=k)``) once deterministically and once per exploration option, as the
collector draws training actions (`snake_trl.train.exploration`): white noise (the paper's
and TorchRL's draw), colored noise of each ``--betas`` and gSDE at each ``--intervals``. Every
option has the actor's own per-step spread: colored noise is the actor's scale times a unit
sequence; gSDE's sigma is set so that its state-dependent scale, averaged over the
deterministic episodes' states, is the actor's (the gSDE network carries the checkpoint's
weights). Prints, per option, the mean cost of transport, speed and absolute power over the
starts and the CoT ratio to the deterministic episodes', paired by start, with a 95% interval
over the starts (`snake_trl.studies.stats`).

With ``--runs``, from the training logs instead (no episode is played): per run of each sweep,
the mean CoT of its training episodes over its last `LATE` frames against its final
deterministic evaluation's (``train/`` and ``eval/cost_of_transport``), so the exploration's
share of a training episode's work is read off the runs themselves.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import numpy as np
import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type

from snake_trl.infra.rundir import read_scalar
from snake_trl.sim.config import SnakeConfig
from snake_trl.sim.metrics import rollout_metrics
from snake_trl.sim.starts import RESET_NOISE
from snake_trl.studies.stats import fmt_ci, mean_ci
from snake_trl.train.checkpoints import load_checkpoint
from snake_trl.train.collection import make_env
from snake_trl.train.config import ExplorationConfig
from snake_trl.train.exploration import exploring_policy
from snake_trl.train.models import make_models

ROOT = Path(__file__).resolve().parents[1]
DEFAULT = ROOT / "artifacts/wave_learning/residual_v035/ppo_snake__wave_residual_v035__s0/last.pt"


def episode(config: SnakeConfig, policy, start: int, exploration, mode) -> tuple[dict, object]:
    env = make_env(config, start, exploration=exploration)
    try:
        with torch.no_grad(), set_exploration_type(mode):
            td = env.rollout(config.max_episode_steps, policy, break_when_any_done=True)
        return rollout_metrics(env, td), td
    finally:
        env.close()


def gsde_copy(config: SnakeConfig, white):
    """A gSDE actor with the white checkpoint's network (its MLP's last layer the gSDE head);
    its sigma is set by `set_sigma`."""
    actor, _ = make_models(config, noise="gsde")
    net, layers = actor.module[0].module, white.module[0].module[0].state_dict()
    last = max(int(key.split(".")[0]) for key in layers)
    split = {True: {}, False: {}}
    for key, value in layers.items():
        index, name = key.split(".", 1)
        split[int(index) == last][name if int(index) == last else key] = value
    net.trunk.load_state_dict(split[False])
    net.head.load_state_dict(split[True])
    return actor


def set_sigma(actor, white, features_mean_sq: float) -> None:
    """Sigma such that gSDE's scale, at the mean squared feature norm, is the white actor's."""
    net = actor.module[0].module
    with torch.no_grad():
        _, scale = white.module[0].module[1](torch.zeros(1, net.head.out_features))
        sigma = scale.reshape(-1) / math.sqrt(features_mean_sq)
        net.log_sigma.copy_(sigma.log()[:, None].expand_as(net.log_sigma))


LATE = 50_000
"""The training frames at a run's end whose episodes `--runs` averages."""


def from_logs(sweeps: list[Path]) -> None:
    row = "| {} | {} | {} | {} | {} |"
    print(row.format("run", "frames", "late training CoT", "final evaluation CoT", "ratio"))
    print(row.format(*["---"] * 5))
    for sweep in sweeps:
        for run in sorted(p for p in sweep.iterdir() if (p / "logs").is_dir()):
            train = read_scalar(run, "train/cost_of_transport")
            final = read_scalar(run, "eval/cost_of_transport")
            if not len(train) or not len(final):
                continue
            late = train[train[:, 0] > train[:, 0].max() - LATE, 1].mean()
            cells = [f"{sweep.name}/{run.name}", int(train[:, 0].max()), f"{late:.4f}"]
            print(row.format(*cells, f"{final[-1, 1]:.4f}", f"{late / final[-1, 1]:.2f}x"))


def parse_starts(text: str) -> list[int]:
    low, _, high = text.partition("-")
    return list(range(int(low), int(high or low) + 1))


def main(argv: list[str]) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--checkpoint", type=Path, default=DEFAULT)
    parser.add_argument("--starts", default="0-3", help="perturbed starts, e.g. 0-3")
    parser.add_argument("--betas", default="0.5,1,2", help="colored-noise exponents")
    parser.add_argument("--intervals", default="1,8,30", help="gSDE redraw intervals (steps)")
    parser.add_argument("--runs", type=Path, nargs="+", help="sweeps whose training logs to read")
    args = parser.parse_args(argv)
    if args.runs:
        return from_logs(args.runs)
    starts = parse_starts(args.starts)
    betas = [float(b) for b in args.betas.split(",")]
    every = [int(n) for n in args.intervals.split(",")]
    torch.manual_seed(0)
    torch.set_num_threads(1)
    ckpt = load_checkpoint(args.checkpoint)
    config = SnakeConfig(**{**ckpt["env_kwargs"], "reset_noise": RESET_NOISE})
    white, _ = make_models(config)
    white.load_state_dict(ckpt["actor"])

    gsde = gsde_copy(config, white)
    det, squares = [], []
    for k in starts:
        metrics, td = episode(config, white, k, None, ExplorationType.DETERMINISTIC)
        det.append(metrics)
        with torch.no_grad():
            squares.append(gsde.module[0].module.trunk(td["observation"]).pow(2).sum(-1).mean())
    set_sigma(gsde, white, float(np.mean(squares)))

    options = [("white", ExplorationConfig())]
    options += [(f"colored beta={b}", ExplorationConfig("colored", float(b))) for b in betas]
    options += [(f"gsde every {n}", ExplorationConfig("gsde", gsde_interval=n)) for n in every]
    print(f"checkpoint {args.checkpoint}; starts {args.starts}")
    row = "| {} | {} | {} | {} | {} |"
    print(row.format("exploration", "CoT", "speed (m/s)", "abs power (W)", "CoT / deterministic"))
    print(row.format(*["---"] * 5))

    def show(name, results):
        cot = np.array([r["cost_of_transport"] for r in results])
        ratio = cot / np.array([r["cost_of_transport"] for r in det])
        ci = mean_ci(ratio)
        speed = np.mean([r["speed_mps"] for r in results])
        power = np.mean([r["mean_abs_power_w"] for r in results])
        interval = fmt_ci(ci, 3, unit="x")
        print(row.format(name, f"{cot.mean():.4f}", f"{speed:.3f}", f"{power:.2f}", interval))

    show("deterministic", det)
    for name, exploration in options:
        actor = gsde if exploration.noise == "gsde" else white
        policy = exploring_policy(actor, exploration.noise, config)
        noise = None if exploration.noise == "white" else exploration
        results = [episode(config, policy, k, noise, ExplorationType.RANDOM)[0] for k in starts]
        show(name, results)
        sys.stdout.flush()


if __name__ == "__main__":
    main(sys.argv[1:])

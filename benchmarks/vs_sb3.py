"""Training throughput: our PPO and TRPO recipes against Stable-Baselines3 on the same env.

    pip install -c constraints.txt -e ".[bench]"
    python benchmarks/vs_sb3.py                          # PPO and TRPO, 20k frames a side
    python benchmarks/vs_sb3.py --algos ppo --sb3-envs 2 4 --frames 40000
    python benchmarks/vs_sb3.py collector.policy_lag=1     # ours with these overrides
    python benchmarks/vs_sb3.py --algos trpo --matched-batch  # SB3 updates every 2000 frames too
    python benchmarks/vs_sb3.py collector.policy_lag=1 --repeats 2  # round-robin, twice

Ours: the recipe's default config (``env.num_workers`` processes of ``env.num_envs`` snakes,
``collector.frames_per_batch`` frames a batch), no evaluation inside the timed loop. SB3 (PPO)
and sb3-contrib (TRPO): the `snake_trl/Snake-v1` gym env in ``SubprocVecEnv`` with each of
``--sb3-envs`` envs, the same rollout length per env as ours (frames per batch / snakes), the
same networks (100-50-25 tanh actor and critic), epochs, minibatch size and the recipe's
hyperparameters, one torch thread. Each side runs in its own process, one after the other; the
rate counts the training loop only (collection plus updates, from the first batch to the last),
not imports or start-up. Each run is set against the physics limit of
``benchmarks/training_speed.py`` (two bare PyBullet loops side by side), measured before and
after it, and ``--repeats`` runs every side that many times, round-robin, so a slow spell of the
machine lands on every side. Prints frames/s of every side and its fraction of the limit, the
ratio of ours to the fastest SB3 layout of each round (both per limit), and each side's peak
memory (the summed resident memory of its process tree, polled every 0.5 s).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import psutil
from training_speed import bracketed_runs

from snake_trl.infra.rundir import read_scalar
from snake_trl.train.config import RecipeConfig

ROOT = Path(__file__).resolve().parents[1]
RECIPES = {"ppo": "ppo_snake.py", "trpo": "trpo_snake.py"}


def run_tree(args: list[str]) -> tuple[str, float]:
    """Run a command; returns its stdout and the peak summed RSS (MiB) of its process tree."""
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, text=True, cwd=ROOT)
    root, peak = psutil.Process(proc.pid), 0
    while proc.poll() is None:
        with contextlib.suppress(psutil.Error):
            tree = [root, *root.children(recursive=True)]
            peak = max(peak, sum(p.memory_info().rss for p in tree))
        time.sleep(0.5)
    out = proc.stdout.read()
    if proc.returncode:
        raise SystemExit(f"{args[1]} failed with exit code {proc.returncode}")
    return out, peak / 2**20


def run_ours(algo: str, frames: int, seed: int, overrides: list[str]) -> tuple[float, float]:
    run_dir = Path(tempfile.mkdtemp()) / algo
    _, peak = run_tree(
        [
            sys.executable,
            str(ROOT / "recipes" / RECIPES[algo]),
            f"collector.total_frames={frames}",
            f"seed={seed}",
            f"eval.interval_frames={frames + 1}",  # no evaluation inside the timed loop
            f"logger.run_dir={run_dir}",
            "logger.progress_bar=false",
            *overrides,
        ]
    )
    seconds = sum(
        read_scalar(run_dir, f"charts/{k}")[:, 1].sum() for k in ("collect_s", "update_s")
    )
    return frames / seconds, peak


SB3_SIDE = """
import json, sys, time
import gymnasium as gym
import torch
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import SubprocVecEnv

def make():
    import snake_trl  # registers the gym id in the worker process
    return gym.make(snake_trl.GYM_ID, preset="paper")

class Clock(BaseCallback):
    def _on_training_start(self):
        self.start = time.perf_counter()
    def _on_step(self):
        return True
    def _on_training_end(self):
        self.end = time.perf_counter()

if __name__ == "__main__":
    algo, frames, envs, steps, seed = sys.argv[1], *map(int, sys.argv[2:6])
    torch.set_num_threads(1)
    env = SubprocVecEnv([make] * envs)
    nets = {"net_arch": {"pi": [100, 50, 25], "vf": [100, 50, 25]},
            "activation_fn": torch.nn.Tanh}
    common = dict(n_steps=steps, batch_size=250, seed=seed, device="cpu", policy_kwargs=nets)
    if algo == "ppo":
        from stable_baselines3 import PPO
        model = PPO("MlpPolicy", env, n_epochs=20, gamma=0.95, gae_lambda=0.95,
                    clip_range=0.2, vf_coef=0.5, ent_coef=0.0, learning_rate=2e-4,
                    max_grad_norm=0.5, **common)
    else:
        from sb3_contrib import TRPO
        model = TRPO("MlpPolicy", env, gamma=0.99, gae_lambda=0.98, target_kl=0.01,
                     cg_max_steps=10, cg_damping=0.1, line_search_shrinking_factor=0.5,
                     line_search_max_iter=10, n_critic_updates=20, learning_rate=1e-3,
                     **common)
    clock = Clock()
    model.learn(total_timesteps=frames, callback=clock)
    env.close()
    print(json.dumps({"frames": model.num_timesteps, "seconds": clock.end - clock.start}))
"""


def run_sb3(algo: str, frames: int, envs: int, steps: int, seed: int) -> tuple[float, float]:
    with tempfile.TemporaryDirectory() as tmp:
        script = Path(tmp) / "sb3_side.py"
        script.write_text(SB3_SIDE)
        args = [sys.executable, str(script), algo, *map(str, (frames, envs, steps, seed))]
        out, peak = run_tree(args)
    result = json.loads(out.strip().splitlines()[-1])
    return result["frames"] / result["seconds"], peak


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algos", nargs="+", choices=tuple(RECIPES), default=list(RECIPES))
    parser.add_argument("--sb3-envs", nargs="+", type=int, default=[2, 4, 8])
    parser.add_argument("--frames", type=int, default=20_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--sb3-steps", type=int, help="SB3's n_steps (default: ours, frames per batch / snakes)"
    )
    parser.add_argument(
        "--matched-batch",
        action="store_true",
        help="SB3's n_steps = our frames per batch / its envs: the same frames per update",
    )
    parser.add_argument("--repeats", type=int, default=1, help="rounds over every side")
    parser.add_argument("overrides", nargs="*", help="group.field=value for our recipes")
    args = parser.parse_args()
    if args.matched_batch and args.sb3_steps is not None:
        parser.error("--matched-batch sets SB3's n_steps; accepted: it or --sb3-steps, not both")
    defaults = RecipeConfig()
    batch = defaults.collector.frames_per_batch
    snakes = defaults.env.num_workers * defaults.env.num_envs
    steps = batch // snakes  # each snake's rollout per batch, which SB3's n_steps matches
    sb3_steps = steps if args.sb3_steps is None else args.sb3_steps
    if args.frames < batch or args.frames % batch or min(*args.sb3_envs, args.repeats) < 1:
        parser.error(
            f"--frames {args.frames} --sb3-envs {args.sb3_envs} --repeats {args.repeats} are out "
            f"of range; accepted: frames a positive multiple of the recipes' batch ({batch}), "
            "envs and repeats >= 1"
        )
    if sb3_steps < 1:
        parser.error(f"--sb3-steps {sb3_steps} is out of range; accepted: >= 1")
    start = time.perf_counter()
    print(
        f"{args.frames} frames a side; ours: {defaults.env.num_workers} workers x "
        f"{defaults.env.num_envs} snakes, {steps} steps per snake and batch; SB3: "
        + (f"{batch} frames per batch" if args.matched_batch else f"{sb3_steps} steps per env")
        + (f"; ours with {' '.join(args.overrides)}" * bool(args.overrides))
    )
    args.algos, args.sb3_envs = list(dict.fromkeys(args.algos)), list(dict.fromkeys(args.sb3_envs))
    sides = [(algo, envs) for algo in args.algos for envs in (None, *args.sb3_envs)]
    runs, limits = {side: [] for side in sides}, []

    def run(side):
        algo, envs = side
        if envs is None:
            return run_ours(algo, args.frames, args.seed, args.overrides)
        n_steps = batch // envs if args.matched_batch else sb3_steps
        return run_sb3(algo, args.frames, envs, n_steps, args.seed)

    for (algo, envs), (rate, mib), before, after in bracketed_runs(sides, args.repeats, run):
        runs[algo, envs].append((rate, rate / ((before + after) / 2), mib))
        print(f"{algo} {envs or 'ours'}: {rate:.1f} frames/s, limit {before:.0f}, {after:.0f}")
        limits += [before] * (not limits) + [after]
    print(f"physics limit before and after each run: {', '.join(f'{v:.0f}' for v in limits)}")
    print(
        "| algorithm | side | frames/s | / physics limit (each run) "
        "| peak memory, all processes (MiB) |\n|---|---|---|---|---|"
    )
    for algo in args.algos:
        for envs in (None, *args.sb3_envs):
            rates, fractions, mibs = zip(*runs[algo, envs], strict=True)
            side = "snake_trl recipe" if envs is None else f"SB3, SubprocVecEnv x {envs}"
            each = ", ".join(f"{f:.3f}" for f in fractions)
            print(
                f"| {algo} | {side} | {np.mean(rates):.1f} | {np.mean(fractions):.3f} ({each}) "
                f"| {max(mibs):.0f} |"
            )
        # each round's ratio: ours against that round's fastest SB3 layout, both per limit
        ratios = [
            ours[1] / max(runs[algo, envs][i][1] for envs in args.sb3_envs)
            for i, ours in enumerate(runs[algo, None])
        ]
        each = ", ".join(f"{r:.2f}" for r in ratios)
        print(f"| {algo} | ours / fastest SB3, per limit | {np.mean(ratios):.2f} ({each}) | | |")
    print(f"(took {time.perf_counter() - start:.0f} s)")


if __name__ == "__main__":
    main()

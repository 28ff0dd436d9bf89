"""Training throughput: our PPO recipe against Stable-Baselines3 PPO on the same env.

    pip install -c constraints.txt -e ".[bench]"
    python benchmarks/ppo_vs_sb3.py                  # 20k frames a side
    python benchmarks/ppo_vs_sb3.py --frames 40000 --workers 2

Both sides: the paper preset (17 joints, omega mode), `--workers` env processes (the recipe's
workers, SB3's ``SubprocVecEnv``), 1000 steps per env per batch, 20 epochs of minibatches of 250,
gamma 0.95, GAE lambda 0.95, clip 0.2, Adam at 2e-4, 100-50-25 tanh actor and critic, one torch
thread. Each side runs in its own process, one after the other; the rate counts the training
loop only (collection plus updates, from the first batch to the last), not imports or start-up.
Prints frames/s of each, the ratio ours / SB3, and each side's peak memory (the summed
resident memory of its process tree, polled every 0.5 s).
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

ROOT = Path(__file__).resolve().parents[1]


def run_tree(args: list[str], **kwargs) -> tuple[str, float]:
    """Run a command; returns its stdout and the peak summed RSS (MiB) of its process tree."""
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, text=True, cwd=ROOT, **kwargs)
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


def run_ours(frames: int, workers: int, seed: int) -> tuple[float, float]:
    run_dir = Path(tempfile.mkdtemp()) / "ppo"
    _, peak = run_tree(
        [
            sys.executable,
            str(ROOT / "recipes" / "ppo_snake.py"),
            f"collector.total_frames={frames}",
            f"env.num_workers={workers}",
            f"collector.frames_per_batch={1000 * workers}",
            f"seed={seed}",
            f"eval.interval_frames={frames + 1}",  # no evaluation inside the timed loop
            f"logger.run_dir={run_dir}",
            "logger.progress_bar=false",
        ]
    )
    charts = run_dir / "logs/scalars/charts"
    seconds = sum(
        np.loadtxt(charts / f"{name}.csv", delimiter=",", ndmin=2)[:, 1].sum()
        for name in ("collect_s", "update_s")
    )
    return frames / seconds, peak


SB3_SIDE = """
import json, sys, time
import gymnasium as gym
import torch
from stable_baselines3 import PPO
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
    frames, workers, seed = map(int, sys.argv[1:4])
    torch.set_num_threads(1)
    env = SubprocVecEnv([make] * workers)
    model = PPO(
        "MlpPolicy", env, n_steps=1000, batch_size=250, n_epochs=20, gamma=0.95,
        gae_lambda=0.95, clip_range=0.2, vf_coef=0.5, ent_coef=0.0, learning_rate=2e-4,
        max_grad_norm=0.5, seed=seed, device="cpu",
        policy_kwargs={"net_arch": {"pi": [100, 50, 25], "vf": [100, 50, 25]},
                       "activation_fn": torch.nn.Tanh},
    )
    clock = Clock()
    model.learn(total_timesteps=frames, callback=clock)
    env.close()
    print(json.dumps({"frames": model.num_timesteps, "seconds": clock.end - clock.start}))
"""


def run_sb3(frames: int, workers: int, seed: int) -> tuple[float, float]:
    with tempfile.TemporaryDirectory() as tmp:
        script = Path(tmp) / "sb3_side.py"
        script.write_text(SB3_SIDE)
        out, peak = run_tree([sys.executable, str(script), str(frames), str(workers), str(seed)])
    result = json.loads(out.strip().splitlines()[-1])
    return result["frames"] / result["seconds"], peak


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=20_000)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    batch = 1000 * args.workers
    if args.workers < 1 or args.frames < batch or args.frames % batch:
        parser.error(
            f"--frames {args.frames} --workers {args.workers} are out of range; accepted: "
            f"workers >= 1 and frames a positive multiple of 1000 * workers ({batch})"
        )
    start = time.perf_counter()
    (ours, ours_mib), (sb3, sb3_mib) = (
        run(args.frames, args.workers, args.seed) for run in (run_ours, run_sb3)
    )
    print(f"{args.frames} frames, {args.workers} env workers a side")
    print("| side | frames/s | peak memory, all processes (MiB) |\n|---|---|---|")
    print(f"| snake_trl PPO recipe | {ours:.1f} | {ours_mib:.0f} |")
    print(f"| Stable-Baselines3 PPO | {sb3:.1f} | {sb3_mib:.0f} |")
    print(f"ratio, ours / SB3: {ours / sb3:.2f}  (took {time.perf_counter() - start:.0f} s)")


if __name__ == "__main__":
    main()

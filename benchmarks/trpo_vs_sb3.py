"""Our TRPO recipe against sb3-contrib's TRPO on the same env, budget and network.

    pip install -c constraints.txt -e ".[bench]"
    python benchmarks/trpo_vs_sb3.py                      # the recipe's 100k frames
    python benchmarks/trpo_vs_sb3.py --frames 20000       # a quicker look

Both sides: the paper preset (17 joints, omega mode), 2000 frames per batch (ours: the recipe's
default 2 workers x 10 snakes; sb3-contrib: 2 ``SubprocVecEnv`` envs of 1000 steps; throughput
at a matched layout is ``vs_sb3.py``'s), gamma 0.99, GAE lambda
0.98, max KL 0.01, CG 10 iterations with damping 0.1, a 10-step line search shrinking by 0.5, 20
critic epochs with Adam at 1e-3, and 100-50-25 tanh networks. The policies differ in one
documented way: ours is a TanhNormal over the action bounds, SB3's a Gaussian whose samples are
clipped. Prints the final training return, the deterministic evaluation metrics and the
wall-clock of each, side by side, and the wall-clock ratio.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SHOWN = (
    "reached",
    "time_to_target_s",
    "speed_mps",
    "mean_power_w",
    "mean_abs_power_w",
    "cost_of_transport",
)


def run_ours(frames: int, seed: int) -> dict:
    run_dir = Path(tempfile.mkdtemp()) / "trpo"
    start = time.perf_counter()
    subprocess.run(
        [
            sys.executable,
            str(ROOT / "recipes" / "trpo_snake.py"),
            f"collector.total_frames={frames}",
            f"seed={seed}",
            f"logger.run_dir={run_dir}",
            "logger.progress_bar=false",
        ],
        check=True,
        cwd=ROOT,
    )
    wall = time.perf_counter() - start
    returns = np.loadtxt(run_dir / "logs/scalars/train/episode_return.csv", delimiter=",")
    episode = json.loads((run_dir / "eval.json").read_text())["episodes"][0]
    return {"wall_s": wall, "final_train_return": float(returns[-10:, 1].mean()), **episode}


def sb3_evaluate(model, seed: int) -> dict:
    """SB3's deterministic policy on our own `SnakeEnv`, metered by the same
    `snake_trl.evaluate` as our recipe's evaluation."""
    import torch
    from tensordict.nn import TensorDictModule

    from snake_trl import SnakeEnv, evaluate

    def act(observation):
        action, _ = model.predict(observation.numpy(), deterministic=True)
        return torch.as_tensor(action, dtype=torch.float32)

    env = SnakeEnv.from_preset("paper", seed=seed)
    try:
        (metrics,) = evaluate(env, TensorDictModule(act, ["observation"], ["action"]))
    finally:
        env.close()
    return metrics


def run_sb3(frames: int, seed: int) -> dict:
    import gymnasium as gym
    import torch
    from sb3_contrib import TRPO
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import SubprocVecEnv

    from snake_trl import GYM_ID

    def make():
        import snake_trl  # noqa: F401  (registers the gym id in the worker process)

        return Monitor(gym.make(GYM_ID, preset="paper"))

    start = time.perf_counter()
    env = SubprocVecEnv([make, make])
    model = TRPO(
        "MlpPolicy",
        env,
        n_steps=1000,
        batch_size=250,
        gamma=0.99,
        gae_lambda=0.98,
        target_kl=0.01,
        cg_max_steps=10,
        cg_damping=0.1,
        line_search_shrinking_factor=0.5,
        line_search_max_iter=10,
        n_critic_updates=20,
        learning_rate=1e-3,
        seed=seed,
        policy_kwargs={
            "net_arch": {"pi": [100, 50, 25], "vf": [100, 50, 25]},
            "activation_fn": torch.nn.Tanh,
        },
    )
    model.learn(total_timesteps=frames)
    wall = time.perf_counter() - start
    returns = [ep["r"] for ep in model.ep_info_buffer]
    env.close()
    return {
        "wall_s": wall,
        "final_train_return": float(np.mean(returns[-10:])),
        **sb3_evaluate(model, seed),
    }


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=100_000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    if args.frames < 2000:
        parser.error(f"--frames {args.frames} is out of range; accepted: >= 2000 (one batch)")
    ours, sb3 = run_ours(args.frames, args.seed), run_sb3(args.frames, args.seed)
    print(f"\n{args.frames} frames, seed {args.seed}")
    print(f"| {'metric':<20} | {'snake_trl TRPO':>15} | {'sb3-contrib TRPO':>16} |")
    print(f"|{'-' * 22}|{'-' * 17}|{'-' * 18}|")
    for key in ("wall_s", "final_train_return", *SHOWN):
        print(f"| {key:<20} | {float(ours[key]):>15.3f} | {float(sb3[key]):>16.3f} |")
    print(f"wall-clock ratio (sb3 / ours): {sb3['wall_s'] / ours['wall_s']:.2f}")


if __name__ == "__main__":
    main()

"""Batched scaling: collection frames/s of 2 env workers against 1.

    python benchmarks/parallel_scaling.py

A TorchRL `Collector` drives the paper's env with a fixed random policy (the recipe's actor,
untrained) over: one `SnakeEnv` in the main process, our `YieldingParallelEnv` with 1 and 2
workers, and TorchRL's stock `ParallelEnv` with 2 workers. Rounds interleave the sides; the
table gives medians, and the speed-ups are medians of per-round ratios against the
single env in the main process.
"""

from __future__ import annotations

import argparse
import statistics
import time
from functools import partial

import torch
from torchrl.envs import ParallelEnv

from snake_trl.env import SnakeEnv
from snake_trl.parallel import YieldingParallelEnv
from snake_trl.presets import load_preset
from snake_trl.training import make_collector, make_models


def rate(make_env, frames: int) -> float:
    kwargs = load_preset("paper")
    torch.manual_seed(0)
    actor, _ = make_models(kwargs)
    env = make_env(kwargs)
    env.set_seed(0)
    collector = make_collector(env, actor, frames_per_batch=frames, total_frames=2 * frames)
    batches = iter(collector)
    next(batches)  # warm-up: worker start-up and the first reset
    start = time.perf_counter()
    next(batches)
    seconds = time.perf_counter() - start
    collector.shutdown()
    return frames / seconds


SIDES = {
    "SnakeEnv, main process": lambda kw: SnakeEnv(**kw),
    "YieldingParallelEnv, 1 worker": lambda kw: YieldingParallelEnv(1, partial(SnakeEnv, **kw)),
    "YieldingParallelEnv, 2 workers": lambda kw: YieldingParallelEnv(2, partial(SnakeEnv, **kw)),
    "torchrl ParallelEnv, 2 workers": lambda kw: ParallelEnv(2, partial(SnakeEnv, **kw)),
}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=1200, help="frames timed per side and round")
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    if args.frames < 2 or args.frames % 2 or args.rounds < 1:
        parser.error(
            f"--frames {args.frames} --rounds {args.rounds} are out of range; "
            "accepted: an even number of frames >= 2 and rounds >= 1"
        )
    torch.set_num_threads(1)
    runs = {name: [] for name in SIDES}
    for _ in range(args.rounds):
        for name, make in SIDES.items():
            runs[name].append(rate(make, args.frames))
    base = runs["SnakeEnv, main process"]
    print("| collection | frames/s | speed-up over one env in the main process |")
    print("|---|---|---|")
    for name, values in runs.items():
        speedup = statistics.median(v / b for v, b in zip(values, base, strict=True))
        print(f"| {name} | {statistics.median(values):.0f} | {speedup:.2f} |")
    two, one = runs["YieldingParallelEnv, 2 workers"], runs["YieldingParallelEnv, 1 worker"]
    ratio = statistics.median(t / o for t, o in zip(two, one, strict=True))
    print(f"2 workers / 1 worker (YieldingParallelEnv): {ratio:.2f}")


if __name__ == "__main__":
    main()

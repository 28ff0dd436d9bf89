"""Batched scaling: collection frames/s of 2 env workers against 1.

    python benchmarks/parallel_scaling.py

The recipe's actor (untrained, sampling) collects from the paper's env through: a TorchRL
`Collector` over one `SnakeEnv` in the main process, over our `YieldingParallelEnv` with 1 and 2
workers, and over TorchRL's stock `ParallelEnv` with 2 workers; and through the recipes' own
collector, whose 2-worker form is TorchRL's multi-process synchronous collector (env and actor
copy in each worker). Rounds interleave the sides; the table gives medians, and the speed-ups
are medians of per-round ratios against the single env in the main process.
"""

from __future__ import annotations

import argparse
import statistics
import time
from functools import partial

import torch
from torchrl.collectors import Collector
from torchrl.envs import ParallelEnv

from snake_trl.sim.config import SnakeConfig, load_preset
from snake_trl.sim.env import SnakeEnv
from snake_trl.sim.parallel import YieldingParallelEnv
from snake_trl.train.collection import make_collector
from snake_trl.train.models import make_models


def rate(make_collector_for, frames: int) -> float:
    """Frames/s of the second batch of `frames` (the first one starts the workers)."""
    kwargs = load_preset("paper")
    torch.manual_seed(0)
    actor, _ = make_models(SnakeConfig(**kwargs))
    collector = make_collector_for(kwargs, actor, frames)
    batches = iter(collector)
    next(batches)
    start = time.perf_counter()
    next(batches)
    seconds = time.perf_counter() - start
    collector.shutdown()
    return frames / seconds


def on_env(make_env):
    """A plain TorchRL `Collector` over the env `make_env(kwargs)` builds."""

    def build(kwargs, actor, frames):
        env = make_env(kwargs)
        env.set_seed(0)
        return Collector(env, actor, frames_per_batch=frames, total_frames=2 * frames)

    return build


def recipe(workers):
    """The recipes' own collector (`snake_trl.train.loop.make_collector`)."""
    return lambda kwargs, actor, frames: make_collector(
        SnakeConfig(**kwargs), 0, actor, frames, 2 * frames, workers
    )


SIDES = {
    "SnakeEnv, main process": on_env(lambda kw: SnakeEnv(**kw)),
    "YieldingParallelEnv, 1 worker": on_env(
        lambda kw: YieldingParallelEnv(1, partial(SnakeEnv, **kw))
    ),
    "YieldingParallelEnv, 2 workers": on_env(
        lambda kw: YieldingParallelEnv(2, partial(SnakeEnv, **kw))
    ),
    "torchrl ParallelEnv, 2 workers": on_env(lambda kw: ParallelEnv(2, partial(SnakeEnv, **kw))),
    "recipe collector, 1 worker": recipe(1),
    "recipe collector, 2 workers (multi-process)": recipe(2),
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
    for kind, two, one in (
        ("YieldingParallelEnv", "YieldingParallelEnv, 2 workers", "YieldingParallelEnv, 1 worker"),
        (
            "recipe collector",
            "recipe collector, 2 workers (multi-process)",
            "recipe collector, 1 worker",
        ),
    ):
        ratio = statistics.median(t / o for t, o in zip(runs[two], runs[one], strict=True))
        print(f"2 workers / 1 worker ({kind}): {ratio:.2f}")


if __name__ == "__main__":
    main()

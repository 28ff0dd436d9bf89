"""Training speed: the PPO or TRPO recipe's frames/s against the 2-core physics limit, in one run.

    python benchmarks/training_speed.py                       # the default config, 20k frames
    python benchmarks/training_speed.py --layouts 2x1 2x4 2x10 --frames 20000
    python benchmarks/training_speed.py --variants "" collector.policy_lag=1 optim.compile=true \
        "collector.policy_lag=1 optim.compile=true" --frames 40000
    python benchmarks/training_speed.py --recipe trpo --variants "" collector.policy_lag=1

The physics limit is two bare PyBullet loops of the paper's body run side by side in two
processes (the same motor commands and 8 substeps per control step, nothing read back), summed:
what 2 cores can step with no metering, no policy, no learning. It is measured before and after
each recipe run, and each run is set against the mean of the two, so a slow spell of the machine
lands on both sides; ``--repeats`` runs every setting that many times, round-robin. Each recipe
run's rate is its frames over its logged collection plus update time (``charts/collect_s`` and
``charts/update_s``), the first batch (worker start-up) left out. A layout ``WxN`` is
``env.num_workers=W env.num_envs=N``; the rest is the recipe's default config, with
``--frames`` frames and no evaluation inside the timed loop. Each ``--variants`` entry (a
space-separated list of overrides, "" for none) runs on every layout; the first batch's update
(where ``optim.compile`` compiles) is printed on its own.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def bare_loop(seconds: float, queue):
    from bare import bare_control_step

    from snake_trl.sim.batch import SnakeBatch
    from snake_trl.sim.config import SnakeConfig

    bare = SnakeBatch(SnakeConfig(), 1)
    bare.reset()
    body = bare.bodies[0]
    omega, steps = np.array([[bare.config.omega]]), 0
    start = time.perf_counter()
    while time.perf_counter() - start < seconds:
        bare_control_step(body, bare.joint_targets(omega)[0].tolist())
        steps += 1
    queue.put(steps / (time.perf_counter() - start))


def physics_limit(seconds: float = 10.0) -> float:
    """Control steps/s of two bare loops side by side, summed."""
    queue = mp.get_context("spawn").Queue()
    procs = [mp.get_context("spawn").Process(target=bare_loop, args=(seconds, queue)) for _ in "ab"]
    for p in procs:
        p.start()
    rates = [queue.get() for _ in procs]
    for p in procs:
        p.join()
    return sum(rates)


def bracketed_runs(settings, repeats: int, run):
    """Yield ``(setting, run(setting), limit before, limit after)`` for every setting, round-robin
    for `repeats` rounds (so a slow spell of the machine lands on every setting), each run
    between two measurements of the physics limit: the one after a run is the one before the
    next."""
    before = physics_limit()
    for _ in range(repeats):
        for setting in settings:
            result = run(setting)
            after = physics_limit()
            yield setting, result, before, after
            before = after


def recipe_rate(recipe: str, workers: int, envs: int, frames: int, extra: list[str]) -> tuple:
    run_dir = Path(tempfile.mkdtemp()) / recipe
    subprocess.run(
        [
            sys.executable,
            str(ROOT / "recipes" / f"{recipe}_snake.py"),
            f"collector.total_frames={frames}",
            f"env.num_workers={workers}",
            f"env.num_envs={envs}",
            f"eval.interval_frames={frames + 1}",  # no evaluation inside the timed loop
            f"logger.run_dir={run_dir}",
            "logger.progress_bar=false",
            *extra,
        ],
        cwd=ROOT,
        check=True,
        stdout=subprocess.DEVNULL,
    )
    charts = run_dir / "logs" / "scalars" / "charts"
    collect, update = (
        np.loadtxt(charts / f"{name}.csv", delimiter=",", ndmin=2)
        for name in ("collect_s", "update_s")
    )
    batch = collect[1, 0] - collect[0, 0]
    seconds = collect[1:, 1].sum() + update[1:, 1].sum()
    rates = (batch * (len(collect) - 1) / seconds, update[1:, 1].mean(), collect[1:, 1].mean())
    return (*rates, update[0, 1])


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--layouts", nargs="+", default=[None], help="WxN, e.g. 2x4 (default: the recipe's)"
    )
    parser.add_argument("--recipe", choices=("ppo", "trpo"), default="ppo")
    parser.add_argument("--frames", type=int, default=20_000)
    parser.add_argument("--variants", nargs="+", default=[""], help='e.g. "" optim.compile=true')
    parser.add_argument("--repeats", type=int, default=1, help="rounds over every setting")
    parser.add_argument("overrides", nargs="*", help="group.field=value for the recipe")
    args = parser.parse_args()
    if args.repeats < 1 or args.frames < 1:
        parser.error(f"--repeats {args.repeats} --frames {args.frames}; accepted: both >= 1")
    settings = []
    for layout in dict.fromkeys(args.layouts):
        if layout is None:
            sys.path.insert(0, str(ROOT / "recipes"))
            config = __import__(f"{args.recipe}_snake").Config()
            workers, envs = config.env.num_workers, config.env.num_envs
        else:
            workers, envs = (int(v) for v in layout.split("x"))
        settings += [(workers, envs, variant) for variant in dict.fromkeys(args.variants)]
    runs, limits = {setting: [] for setting in settings}, []

    def run(setting):
        workers, envs, variant = setting
        extra = [*args.overrides, *variant.split()]
        return recipe_rate(args.recipe, workers, envs, args.frames, extra)

    for setting, rate, before, after in bracketed_runs(settings, args.repeats, run):
        runs[setting].append((rate, (before + after) / 2))
        limits += [before] * (not limits) + [after]
    print(
        f"{args.recipe} recipe, {args.frames} frames a run; physics limit (2 bare loops side by "
        "side), before and after each run: "
        f"{', '.join(f'{v:.0f}' for v in limits)}"
    )
    print(
        "| workers x snakes | overrides | frames/s | / physics limit (each run) | update (s/batch) "
        "| waiting for the batch (s/batch) | first update (s) |"
    )
    print("|---|---|---|---|---|---|---|")
    for (workers, envs, variant), measured in runs.items():
        fractions = [rate[0] / limit for rate, limit in measured]
        rate, update, collect, first = np.mean([r for r, _ in measured], axis=0)
        each = ", ".join(f"{f:.3f}" for f in fractions)
        cells = [f"{workers} x {envs}", variant or "(default)", f"{rate:.0f}"]
        cells.append(f"{np.mean(fractions):.3f} ({each})")
        times = [f"{update:.2f}", f"{collect:.2f}", f"{first:.1f}"]
        print("| " + " | ".join([*cells, *times]) + " |")


if __name__ == "__main__":
    main()

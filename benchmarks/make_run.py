"""`make run`'s wall time: the main job end to end, against the 2-core physics limit.

    python benchmarks/make_run.py                                 # the default config, once
    python benchmarks/make_run.py --variants "" collector.policy_lag=1 --repeats 2

Runs ``python recipes/ppo_snake.py`` (what ``make run`` runs: the default config, 100k frames,
its evaluations included) into a temporary run directory and times it from the command's start to
its exit: imports, worker start-up, training, evaluations and the final checkpoint. The physics
limit of ``benchmarks/training_speed.py`` (two bare PyBullet loops side by side) is measured
before and after each run, so a slow spell of the machine shows; ``--repeats`` runs every variant
that many times, round-robin. Prints each run's wall time, its ratio to the goal of 4 minutes,
and the limits around it.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from training_speed import bracketed_runs

ROOT = Path(__file__).resolve().parents[1]
GOAL_S = 240.0  # issue 29's goal: make run under 4 min on 2 idle cores


def wall_time(overrides: list[str]) -> float:
    run_dir = Path(tempfile.mkdtemp()) / "ppo"
    start = time.perf_counter()
    subprocess.run(
        [sys.executable, str(ROOT / "recipes" / "ppo_snake.py"), f"logger.run_dir={run_dir}"]
        + ["logger.progress_bar=false", *overrides],
        cwd=ROOT,
        check=True,
        stdout=subprocess.DEVNULL,
    )
    return time.perf_counter() - start


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--variants", nargs="+", default=[""], help='e.g. "" optim.compile=true')
    parser.add_argument("--repeats", type=int, default=1, help="rounds over every variant")
    args = parser.parse_args()
    if args.repeats < 1:
        parser.error(f"--repeats {args.repeats} is out of range; accepted: >= 1")
    print("| overrides | wall time (s) | / 240 s | physics limit before, after (steps/s) |")
    print("|---|---|---|---|")
    variants = list(dict.fromkeys(args.variants))
    runs = bracketed_runs(variants, args.repeats, lambda variant: wall_time(variant.split()))
    for variant, seconds, before, after in runs:
        cells = [variant or "(default)", f"{seconds:.0f}", f"{seconds / GOAL_S:.2f}"]
        print("| " + " | ".join([*cells, f"{before:.0f}, {after:.0f}"]) + " |", flush=True)


if __name__ == "__main__":
    main()

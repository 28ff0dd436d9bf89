"""What thrashing parameters cost: random (A, omega, phi) actions under each smoothing.

    python recipes/action_smoothing.py --out artifacts/energy_saving/smoothing.csv

An untrained policy's actions are close to random. Here every snake draws a new action
uniformly in the ``energy_smooth`` preset's box every control step (its own generator, seeded
by snake), for ``--steps`` steps from a perturbed start, in the "serpenoid" mode (no smoothing)
and in "smooth_serpenoid" mode at each time constant. The mean absolute power and speed show
what a jumpy action costs before learning; the time constant is also how long a learned gait
takes to move its parameters (63% of the way in one time constant).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from snake_trl.core import SnakeBatch, SnakeConfig
from snake_trl.frontier import RESET_NOISE, perturbed_start
from snake_trl.presets import load_preset
from snake_trl.rundir import write_csv_atomic
from snake_trl.training import run_recipe


def random_parameters(config: SnakeConfig, snakes: int, steps: int) -> dict:
    batch = SnakeBatch(config, snakes)
    rngs = [np.random.default_rng(k) for k in range(snakes)]
    starts = [perturbed_start(config.num_joints, RESET_NOISE, k) for k in range(snakes)]
    progress, energy = np.zeros(snakes), np.zeros(snakes)
    try:
        batch.reset(None, starts)
        for _ in range(steps):
            actions = np.stack([r.uniform(config.action_low, config.action_high) for r in rngs])
            out = batch.step(actions)
            progress += out["progress_m"]
            energy += out["joint_abs_power"].sum(axis=1) * config.control_dt
    finally:
        batch.close()
    duration = steps * config.control_dt
    return {"speed_mps": progress.mean() / duration, "mean_abs_power_w": energy.mean() / duration}


def main(argv):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--taus", type=float, nargs="+", default=[0.25, 0.5, 1.0, 2.0, 4.0])
    parser.add_argument("--snakes", type=int, default=4)
    parser.add_argument("--steps", type=int, default=600)
    args = parser.parse_args(argv)
    preset = load_preset("energy_smooth")
    rows = []
    for tau in [0.0, *args.taus]:
        mode = {"action_mode": "serpenoid"} if tau == 0 else {"parameter_smoothing_s": tau}
        config = SnakeConfig(**{**preset, **mode})
        row = {"smoothing_s": tau, **random_parameters(config, args.snakes, args.steps)}
        rows.append(row)
        print(f"tau {tau:4.2f} s: {row['speed_mps']:.3f} m/s, {row['mean_abs_power_w']:.1f} W")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_csv_atomic(rows, args.out)


if __name__ == "__main__":
    run_recipe(main, sys.argv[1:])

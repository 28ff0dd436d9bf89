"""What jumpy actions cost: random actions under each smoothing time constant.

    python experiments/action_smoothing.py --out artifacts/energy_saving/smoothing.csv
    python experiments/action_smoothing.py --mode residual --noise 0.03 \
        --out artifacts/energy_saving/smoothing_residual.csv

An untrained policy's actions are close to random. Here every snake draws a new action every
control step (its own generator, seeded by snake), for ``--steps`` steps from a perturbed start,
once unsmoothed and once through each time constant:

- ``--mode serpenoid``: (A, omega, phi) uniform in the ``energy_smooth`` preset's box, in the
  "serpenoid" mode and in the "smooth_serpenoid" mode;
- ``--mode residual``: a Gaussian correction of ``--noise`` rad per joint (clipped to the box)
  on the ``energy_residual`` preset's gait, in the "residual" mode and the "smooth_residual"
  mode. A stochastic policy's exploration noise is such a correction.

The mean absolute power and speed show what a jumpy action costs before learning; the time
constant is also how long a learned gait takes to move its action (63% of the way in one time
constant).
"""

from __future__ import annotations

import argparse
import sys

import numpy as np

from snake_trl.cli import file_arg, parse_args, run_recipe
from snake_trl.infra.files import write_csv_atomic
from snake_trl.sim.batch import SnakeBatch
from snake_trl.sim.config import SnakeConfig, load_preset
from snake_trl.sim.starts import RESET_NOISE, perturbed_start

MODES = {  # --mode: (preset, unsmoothed mode, smoothed mode)
    "serpenoid": ("energy_smooth", "serpenoid", "smooth_serpenoid"),
    "residual": ("energy_residual", "residual", "smooth_residual"),
}


def random_actions(config: SnakeConfig, snakes: int, steps: int, noise: float | None) -> dict:
    """Mean speed and absolute power of `snakes` snakes given a random action every step:
    uniform in the action box, or Gaussian of std `noise` clipped to it."""
    batch = SnakeBatch(config, snakes)
    rngs = [np.random.default_rng(k) for k in range(snakes)]
    starts = [perturbed_start(config.num_joints, RESET_NOISE, k) for k in range(snakes)]
    low, high = config.action_low, config.action_high

    def draw(rng):
        if noise is None:
            return rng.uniform(low, high)
        return np.clip(rng.normal(0.0, noise, len(low)), low, high)

    progress, energy = np.zeros(snakes), np.zeros(snakes)
    try:
        batch.reset(None, starts)
        for _ in range(steps):
            out = batch.step(np.stack([draw(r) for r in rngs]))
            progress += out["progress_m"]
            energy += out["joint_abs_power"].sum(axis=1) * config.control_dt
    finally:
        batch.close()
    duration = steps * config.control_dt
    return {"speed_mps": progress.mean() / duration, "mean_abs_power_w": energy.mean() / duration}


def main(argv):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=file_arg, required=True)
    parser.add_argument("--mode", choices=sorted(MODES), default="serpenoid")
    parser.add_argument(
        "--noise", type=float, default=0.03, help="residual mode: the correction's std (rad)"
    )
    parser.add_argument("--taus", type=float, nargs="+", default=[0.25, 0.5, 1.0, 2.0, 4.0])
    parser.add_argument("--snakes", type=int, default=4)
    parser.add_argument("--steps", type=int, default=600)
    args = parse_args(parser, argv)
    if args.noise < 0 or min(args.taus) <= 0 or args.snakes < 1 or args.steps < 1:
        parser.error(
            f"--noise {args.noise} --taus {args.taus} --snakes {args.snakes} --steps {args.steps}"
            " are out of range; accepted: noise >= 0, every tau > 0, snakes and steps >= 1"
        )
    preset_name, plain, smooth = MODES[args.mode]
    preset = load_preset(preset_name)
    noise = args.noise if args.mode == "residual" else None
    rows = []
    if noise is not None:  # the gait alone, for scale
        row = {"smoothing_s": 0.0, "noise_rad": 0.0}
        rows.append({**row, **random_actions(SnakeConfig(**preset), args.snakes, args.steps, 0.0)})
    for tau in [0.0, *args.taus]:
        mode = {"action_mode": plain if tau == 0 else smooth}
        if tau:
            mode["parameter_smoothing_s"] = tau
        config = SnakeConfig(**{**preset, **mode})
        row = {"smoothing_s": tau} if noise is None else {"smoothing_s": tau, "noise_rad": noise}
        rows.append({**row, **random_actions(config, args.snakes, args.steps, noise)})
    for row in rows:
        print(", ".join(f"{k} {v:.3f}" for k, v in row.items()))
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_csv_atomic(rows, args.out)


if __name__ == "__main__":
    sys.exit(run_recipe(main, sys.argv[1:]))

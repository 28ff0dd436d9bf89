"""Hand-tune the paper's equation controller on our body: a grid over (A, omega, phi).

The paper's equation controller crawls 10 m in about 33 s (about 0.30 m/s). This grid runs the
serpenoid on the 17-joint body for every (A, omega, phi) and ranks them by how close their time
to target comes to 33 s; `envs/paper.toml` holds the chosen values.

    python experiments/tune_serpenoid.py            # writes artifacts/serpenoid/tuning.csv
"""

from __future__ import annotations

import argparse
import itertools
import os
import sys
from pathlib import Path

from snake_trl.cli import file_arg, parse_args, run_recipe
from snake_trl.infra.files import write_csv_atomic
from snake_trl.infra.pool import process_pool

PAPER_TIME_S = 33.0


def run(params):
    from snake_trl import SnakeConfig
    from snake_trl.sim.serpenoid import play_gait

    amplitude, omega, phase_offset = params
    # omega mode, exactly as the paper preset plays it: the contact dynamics amplify even a
    # float32 rounding of A or phi into a visible change in the time to target
    gait = {"amplitude": amplitude, "omega": omega, "phase_offset": phase_offset}
    metrics = play_gait(SnakeConfig(num_joints=17, action_mode="omega", **gait))
    return {
        "amplitude": amplitude,
        "omega": omega,
        "phase_offset": phase_offset,
        **{
            k: metrics[k]
            for k in (
                "reached",
                "time_to_target_s",
                "speed_mps",
                "mean_power_w",
                "mean_abs_power_w",
                "cost_of_transport",
            )
        },
    }


def main(argv: list[str] | None = None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=file_arg, default=Path("artifacts/serpenoid/tuning.csv"))
    args = parse_args(parser, argv)
    grid = list(itertools.product([0.2, 0.3, 0.4], [0.4, 0.45, 0.5, 0.55, 0.6], [0.4, 0.5, 0.6]))
    with process_pool(os.cpu_count()) as pool:
        rows = list(pool.map(run, grid))
    rows.sort(
        key=lambda r: abs(r["time_to_target_s"] - PAPER_TIME_S) if r["reached"] else float("inf")
    )
    args.out.parent.mkdir(parents=True, exist_ok=True)
    write_csv_atomic(rows, args.out)
    for row in rows[:5]:
        print(row)


if __name__ == "__main__":
    sys.exit(run_recipe(main, sys.argv[1:]))

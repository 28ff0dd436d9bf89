"""Optimize the serpenoid baseline for each joint count: a grid, then optuna's TPE.

The fair baseline for a learned gait is the best equation controller, not a hand-tuned one. For
each joint count this searches A, omega and phi (omega within the agent's own [0, 2] rad/s) for
the gait that uses the least absolute energy per metre while still reaching the target within the
time limit, and also records the fastest gait it met. A coarse grid runs first, then TPE starts
from it, with a gait that misses the target marked infeasible (``trial.set_constraint``).
Each trial is one deterministic episode in omega mode from a straight start, as the paper
preset plays it. One lucky episode does not choose a gait: the ``--top`` best trials of each
kind, and the speed-CoT frontier's cheapest and fastest gaits where the count has a frontier,
are played from the perturbed starts 20-24 (reset noise 0.05 rad; their episodes cached in
``artifacts/serpenoid/optimized/starts/``), and the pick is the one that reached from the most
of them, then the cheapest (or fastest) on their mean
(`snake_trl.studies.frontier.choose_optimized`).

    python recipes/optimize_serpenoid.py --joints 5-18 --top 4

Writes ``artifacts/serpenoid/optimized/trials_nXX.csv`` (every trial of a joint count) and
updates ``envs/optimized_serpenoid.json`` (the two chosen gaits per joint count with their means
over the choice starts, which `snake_trl.optimized_gait` reads). A joint count whose trials file
exists is not searched again, so an interrupted run resumes where it stopped.
"""

from __future__ import annotations

import argparse
import csv
import itertools
import json
import math
import os
import sys
from pathlib import Path

from snake_trl.cli import dir_arg, file_arg, parse_args, run_recipe
from snake_trl.infra.files import write_csv_atomic, write_text_atomic
from snake_trl.studies.frontier import SPACE, choose_optimized

ROOT = Path(__file__).resolve().parents[1]
GRID = {
    "amplitude": [0.15, 0.3, 0.5, 0.75],
    "omega": [0.3, 0.7, 1.2, 2.0],
    "phase_offset": [0.3, 0.7, 1.2],
}
KEYS = ("reached", "time_to_target_s", "speed_mps", "mean_power_w", "mean_abs_power_w")


def play(num_joints: int, amplitude: float, omega: float, phase_offset: float) -> dict:
    """One deterministic episode of the serpenoid on the paper's body with `num_joints`."""
    from snake_trl import SnakeConfig
    from snake_trl.sim.serpenoid import play_gait

    gait = {"amplitude": amplitude, "omega": omega, "phase_offset": phase_offset}
    config = SnakeConfig.from_preset("paper", num_joints=num_joints, **gait)
    m = play_gait(config)
    distance = m["speed_mps"] * m["episode_steps"] * config.control_dt
    return {
        **{k: m[k] for k in KEYS},
        "cost_of_transport": m["cost_of_transport"],
        "energy_per_m_j": m["energy_j"] / distance if distance > 0 else math.inf,
        "distance_m": distance,
    }


def optimize(num_joints: int, trials: int, seed: int) -> list[dict]:
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    grid = [dict(zip(GRID, v, strict=True)) for v in itertools.product(*GRID.values())]
    sampler = optuna.samplers.TPESampler(seed=seed, n_startup_trials=len(grid))
    study = optuna.create_study(direction="minimize", sampler=sampler)
    for params in grid:
        study.enqueue_trial(params)
    rows = []

    def objective(trial):
        params = {k: trial.suggest_float(k, *SPACE[k]) for k in SPACE}
        result = play(num_joints, **params)
        target = 10.0  # the paper preset's target distance; the constraint is reaching it
        trial.set_constraint(
            "missed_m", 0.0 if result["reached"] else target - result["distance_m"]
        )
        phase = "grid" if trial.number < len(grid) else "tpe"
        rows.append(
            {"num_joints": num_joints, "trial": trial.number, "phase": phase, **params, **result}
        )
        return result["energy_per_m_j"]

    study.optimize(objective, n_trials=len(grid) + trials)
    return rows


def run_count(num_joints: int, trials: int, seed: int, out: Path) -> Path:
    rows = optimize(num_joints, trials, seed)
    path = out / f"trials_n{num_joints:02d}.csv"
    write_csv_atomic(rows, path)
    return path


def read_trials(path: Path) -> list[dict]:
    with path.open() as f:
        rows = list(csv.DictReader(f))
    for r in rows:
        r["reached"] = r["reached"] == "True"
        for k in r:
            if k not in ("reached", "phase"):
                r[k] = float(r[k]) if k not in ("num_joints", "trial") else int(r[k])
    return rows


def main(argv: list[str] | None = None):
    from snake_trl.infra.grid import parse_ints
    from snake_trl.infra.pool import process_pool

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--joints", type=parse_ints, default=[17], help="e.g. 5-18")
    parser.add_argument("--trials", type=int, default=32, help="TPE trials after the grid")
    parser.add_argument("--top", type=int, default=4, help="candidates per pick, re-scored")
    parser.add_argument("--seed", type=int, default=0, help="TPE's seed")
    parser.add_argument("--jobs", type=int, default=os.cpu_count(), help="joint counts at once")
    parser.add_argument("--out", type=dir_arg, default=ROOT / "artifacts/serpenoid/optimized")
    parser.add_argument("--data", type=file_arg, default=ROOT / "envs/optimized_serpenoid.json")
    args = parse_args(parser, argv)
    if args.trials < 0 or args.jobs < 1 or not 1 <= args.top <= 100:
        parser.error(
            f"--trials={args.trials} --jobs={args.jobs} --top={args.top}; accepted: trials >= 0, "
            "jobs >= 1, top 1 to 100"
        )
    args.out.mkdir(parents=True, exist_ok=True)
    todo = [n for n in args.joints if not (args.out / f"trials_n{n:02d}.csv").is_file()]
    print(f"{len(args.joints) - len(todo)} joint counts already done; optimizing {todo}")
    with process_pool(args.jobs) as pool:
        futures = {n: pool.submit(run_count, n, args.trials, args.seed, args.out) for n in todo}
        for n, future in futures.items():
            try:
                print(f"n={n}: {future.result()}")
            except Exception as err:  # one joint count failing costs only that count
                print(f"n={n}: failed: {err!r}")

    data = json.loads(args.data.read_text()) if args.data.is_file() else {}
    data["_made_by"] = "python recipes/optimize_serpenoid.py " + " ".join(
        f"--{k} {v}" for k, v in (("trials", args.trials), ("top", args.top), ("seed", args.seed))
    )
    paths = sorted(args.out.glob("trials_n*.csv"))
    counts = [read_trials(path) for path in paths]
    with process_pool(args.jobs) as pool:
        cache = args.out / "starts"
        futures = [
            pool.submit(choose_optimized, r[0]["num_joints"], r, args.top, cache) for r in counts
        ]
        for rows, future in zip(counts, futures, strict=True):
            n = rows[0]["num_joints"]
            try:
                data[str(n)] = future.result()
            except Exception as err:  # one joint count failing costs only that count
                print(
                    f"n={n}: choosing failed; its earlier choice, which says how it was made, "
                    f"is kept: {err!r}"
                )
    write_text_atomic(json.dumps(data, indent=2, sort_keys=True) + "\n", args.data)
    for n in args.joints:
        best = data.get(str(n), {}).get("efficient")
        if best:
            print(
                f"n={n:2d} efficient: A={best['amplitude']:.3f} omega={best['omega']:.3f} "
                f"phi={best['phase_offset']:.3f} -> reached {best['reach_rate']:.0%}, "
                f"{best['time_to_target_s']:.2f} s, {best['mean_abs_power_w']:.2f} W abs, "
                f"CoT {best['cost_of_transport']:.3f}"
            )


if __name__ == "__main__":
    sys.exit(run_recipe(main, sys.argv[1:]))

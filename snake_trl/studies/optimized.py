"""The optimized serpenoid of each joint count: a grid, then optuna's TPE, then a choice over
perturbed starts (``recipes/baselines.py --optimize`` is its command).

The fair baseline for a learned gait is the best equation controller, not a hand-tuned one. For
each joint count the search ranges over A, omega and phi (`SPACE`: omega within the agent's own
[0, 2] rad/s) for the gait that uses the least absolute energy per metre while still reaching
the target within the time limit, and records the fastest gait it met. A coarse grid runs
first, then TPE starts from it, a gait that misses the target marked infeasible
(``trial.set_constraint``). Each trial is one deterministic episode in omega mode from a
straight start, as the paper preset plays it. One lucky episode does not choose a gait: the
``top`` best trials of each kind, and the speed-CoT frontier's cheapest and fastest gaits where
the count has a frontier, are played from the perturbed starts 20-24, and the pick is the one
that reached from the most of them, then the cheapest (or fastest) on their mean
(`snake_trl.studies.frontier.choose_optimized`).
"""

from __future__ import annotations

import csv
import itertools
import json
import math
from pathlib import Path

from snake_trl.infra.files import write_csv_atomic, write_text_atomic
from snake_trl.infra.pool import process_pool
from snake_trl.studies.frontier import SPACE, choose_optimized

GRID = {
    "amplitude": [0.15, 0.3, 0.5, 0.75],
    "omega": [0.3, 0.7, 1.2, 2.0],
    "phase_offset": [0.3, 0.7, 1.2],
}
TRIAL_METRICS = ("reached", "time_to_target_s", "speed_mps", "mean_power_w", "mean_abs_power_w")


def play_trial(num_joints: int, amplitude: float, omega: float, phase_offset: float) -> dict:
    """One deterministic episode of the serpenoid on the paper's body with `num_joints`."""
    from snake_trl.sim.config import SnakeConfig
    from snake_trl.sim.serpenoid import play_gait

    gait = {"amplitude": amplitude, "omega": omega, "phase_offset": phase_offset}
    config = SnakeConfig.from_preset("paper", num_joints=num_joints, **gait)
    m = play_gait(config)
    distance = m["speed_mps"] * m["episode_steps"] * config.control_dt
    return {
        **{k: m[k] for k in TRIAL_METRICS},
        "cost_of_transport": m["cost_of_transport"],
        "energy_per_m_j": m["energy_j"] / distance if distance > 0 else math.inf,
        "distance_m": distance,
    }


def search(num_joints: int, trials: int, seed: int) -> list[dict]:
    """The grid, then `trials` TPE trials: one row per trial."""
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
        result = play_trial(num_joints, **params)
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


def search_count(num_joints: int, trials: int, seed: int, out: Path) -> Path:
    rows = search(num_joints, trials, seed)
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


def optimize(joints, trials: int, top: int, seed: int, jobs: int, out: Path, data: Path, command):
    """Search each joint count of `joints` whose ``out/trials_nXX.csv`` is missing (so an
    interrupted run resumes where it stopped; one failing costs only that count), then choose
    every searched count's two gaits and write them to `data` (``envs/optimized_serpenoid.json``,
    which `snake_trl.optimized_gait` reads), made by `command`. Returns the data."""
    out.mkdir(parents=True, exist_ok=True)
    todo = [n for n in joints if not (out / f"trials_n{n:02d}.csv").is_file()]
    print(f"{len(joints) - len(todo)} joint counts already searched; searching {todo}")
    with process_pool(jobs) as pool:
        futures = {n: pool.submit(search_count, n, trials, seed, out) for n in todo}
        for n, future in futures.items():
            try:
                print(f"n={n}: {future.result()}")
            except Exception as err:  # one joint count failing costs only that count
                print(f"n={n}: failed: {err!r}")
    chosen = json.loads(data.read_text()) if data.is_file() else {}
    chosen["_made_by"] = command
    counts = [read_trials(path) for path in sorted(out.glob("trials_n*.csv"))]
    with process_pool(jobs) as pool:
        futures = [
            pool.submit(choose_optimized, r[0]["num_joints"], r, top, out / "starts")
            for r in counts
        ]
        for rows, future in zip(counts, futures, strict=True):
            n = rows[0]["num_joints"]
            try:
                chosen[str(n)] = future.result()
            except Exception as err:  # one joint count failing costs only that count
                print(f"n={n}: choosing failed; its earlier choice is kept: {err!r}")
    write_text_atomic(json.dumps(chosen, indent=2, sort_keys=True) + "\n", data)
    return chosen

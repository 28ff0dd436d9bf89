"""The speed-cost-of-transport frontier of serpenoid gaits, over perturbed starts.

    python recipes/frontier.py --joints 10,17 --trials 300 --jobs 2

For each joint count, a multi-objective search (optuna's TPE, multivariate, with the
constraint that the gait reaches the target from every start) over A, omega and phi on the
paper's body: maximize the mean speed and minimize the mean cost of transport (absolute work
per weight and distance), each gait scored over 5 perturbed starts (reset noise 0.05 rad,
`snake_trl.studies.frontier.score_serpenoid`). The first trials are the earlier search's 48-point
grid (``artifacts/serpenoid/optimized/``), the hand-tuned gait and the efficient gaits that search
found; TPE goes on from them.

Every trial is kept in an optuna journal, ``artifacts/serpenoid/frontier/study_nXX.log``, so a
killed search resumes where it stopped (its remaining trials are drawn afresh). Writes
``artifacts/serpenoid/frontier/trials_nXX.csv`` (every trial), ``frontier.png`` and the front
of each joint count into ``envs/serpenoid_frontier.json``
(`snake_trl.studies.frontier.load_frontier`).
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

from snake_trl.cli import parse_args, run_recipe
from snake_trl.studies.frontier import SPACE, hand_tuned_gait

OUT = Path("artifacts/serpenoid/frontier")
DATA = Path("envs/serpenoid_frontier.json")
EARLIER = Path("artifacts/serpenoid/optimized")
NAMED = [  # beside the hand-tuned gait, the efficient gaits the earlier search found
    {"amplitude": 0.12, "omega": 0.7, "phase_offset": 0.6},
    {"amplitude": 0.12, "omega": 0.8, "phase_offset": 0.55},
    {"amplitude": 0.15, "omega": 0.7, "phase_offset": 0.7},
]
STARTS = range(5)


def first_trials(num_joints: int) -> list[dict]:
    """The earlier search's grid for this joint count, then the named gaits."""
    path = EARLIER / f"trials_n{num_joints:02d}.csv"
    grid = []
    if path.is_file():
        with path.open() as f:
            grid = [
                {k: float(r[k]) for k in SPACE} for r in csv.DictReader(f) if r["phase"] == "grid"
            ]
    return [*grid, hand_tuned_gait(), *NAMED]


def search(num_joints: int, trials: int, seed: int, out: Path) -> list[dict]:
    """Run (or resume) the study of one joint count to `trials` finished trials."""
    import optuna
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    from snake_trl.sim.config import SnakeConfig
    from snake_trl.studies.frontier import score_serpenoid

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    config = SnakeConfig.from_preset("paper", num_joints=num_joints)
    storage = JournalStorage(JournalFileBackend(str(out / f"study_n{num_joints:02d}.log")))
    sampler = optuna.samplers.TPESampler(
        seed=seed,
        multivariate=True,
        n_startup_trials=len(first_trials(num_joints)),
    )
    study = optuna.create_study(
        study_name=f"frontier_n{num_joints:02d}",
        storage=storage,
        directions=["maximize", "minimize"],
        sampler=sampler,
        load_if_exists=True,
    )
    if not study.trials:
        for params in first_trials(num_joints):
            study.enqueue_trial(params)

    def objective(trial):
        params = {k: trial.suggest_float(k, *SPACE[k]) for k in SPACE}
        score = score_serpenoid(config, **params, seeds=STARTS)
        for key, value in score.items():
            trial.set_user_attr(key, value)
        trial.set_constraint("missed_starts", 1.0 - score["reach_rate"])  # feasible: <= 0
        return score["speed_mps"], score["cost_of_transport"]

    done = sum(t.state == optuna.trial.TrialState.COMPLETE for t in study.trials)
    if done < trials:
        study.optimize(objective, n_trials=trials - done)
    return [
        {"num_joints": num_joints, "trial": t.number, **t.params, **t.user_attrs}
        for t in study.trials
        if t.state == optuna.trial.TrialState.COMPLETE
    ]


def write_outputs(rows_by_count: dict[int, list[dict]], command: str, out: Path, path: Path):
    from snake_trl.infra.files import write_json_atomic, write_text_atomic
    from snake_trl.sim.metrics import RESET_NOISE
    from snake_trl.studies.frontier import pareto_front
    from snake_trl.studies.plots import serpenoid_frontier_figure

    data = json.loads(path.read_text()) if path.is_file() else {}
    data["_made_by"] = command
    data["_scored_over"] = f"{len(STARTS)} perturbed starts, reset noise {RESET_NOISE} rad"
    for n, rows in sorted(rows_by_count.items()):
        lines = [",".join(rows[0])] + [",".join(str(r[k]) for k in rows[0]) for r in rows]
        write_text_atomic("\n".join(lines) + "\n", out / f"trials_n{n:02d}.csv")
        feasible = [r for r in rows if r["reach_rate"] == 1.0]
        front = pareto_front(feasible)
        data[str(n)] = {"trials": len(rows), "feasible": len(feasible), "front": front}
    write_json_atomic(data, path)
    serpenoid_frontier_figure(data, out, out / "frontier.png")


def main(argv: list[str] | None = None) -> int:
    from snake_trl.infra.grid import parse_ints
    from snake_trl.infra.pool import process_pool

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--joints", default="10,17", help="e.g. 10,17")
    parser.add_argument("--trials", type=int, default=300, help="finished trials per count")
    parser.add_argument("--seed", type=int, default=0, help="TPE's seed")
    parser.add_argument("--jobs", type=int, default=2, help="joint counts at once")
    parser.add_argument("--out", type=Path, default=OUT, help="journals, trials, figure")
    parser.add_argument("--data", type=Path, default=DATA, help="the frontier file to write")
    args = parse_args(parser, argv)
    try:
        joints = parse_ints(args.joints, 2, 64)
    except ValueError as err:
        parser.error(f"--joints: {err}")
    if args.trials < 1 or args.jobs < 1:
        parser.error(f"--trials={args.trials} --jobs={args.jobs}; accepted: both >= 1")
    args.out.mkdir(parents=True, exist_ok=True)
    rows, failed = {}, []
    with process_pool(args.jobs) as pool:
        futures = {n: pool.submit(search, n, args.trials, args.seed, args.out) for n in joints}
        for n, future in futures.items():
            try:
                rows[n] = future.result()
            except Exception as err:  # one joint count failing costs only that count
                failed.append(n)
                print(f"n={n}: failed: {err!r}", file=sys.stderr)
    if rows:
        command = f"python recipes/frontier.py --joints {args.joints} --trials {args.trials}"
        write_outputs(rows, command + f" --seed {args.seed}", args.out, args.data)
        for n, r in sorted(rows.items()):
            front = json.loads(args.data.read_text())[str(n)]["front"]
            speeds = ", ".join(f"{p['speed_mps']:.2f}" for p in front)
            print(f"n={n}: {len(r)} trials, {len(front)} on the front (speeds {speeds} m/s)")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(run_recipe(main, sys.argv[1:]))

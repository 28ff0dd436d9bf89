"""The speed-cost-of-transport frontier of serpenoid gaits, over perturbed starts.

    python recipes/frontier.py --joints 10,17 --trials 600 --jobs 2

For each joint count, a multi-objective search (optuna's TPE, multivariate, with the
constraint that the gait reaches the target from every start) over A, omega and phi
(`snake_trl.studies.frontier.FRONTIER_SPACE`: omega up to 3 rad/s) on the paper's body:
maximize the mean speed and minimize the mean cost of transport (absolute work per weight and
distance), each gait scored over 5 perturbed starts (reset noise 0.05 rad,
`snake_trl.studies.scores.score_serpenoid`). The first trials are the earlier search's 48-point
grid (``artifacts/serpenoid/optimized/``), the hand-tuned gait and the efficient gaits that search
found; TPE goes on from them. The search runs in rounds of 25 trials until the stopping rule
of `snake_trl.studies.frontier` holds (the front stopped moving) or ``--trials`` have finished;
``--trials`` at or below the finished count writes the outputs of what is there.

The first search (study ``frontier_nXX``, 300 trials) ranged omega up to 2 rad/s, where its
fastest gaits sat; the widened study (``frontier_nXX_wide``) starts from its trials, copied into
the wider space and not replayed.

Every trial is kept in an optuna journal, ``artifacts/serpenoid/frontier/study_nXX.log``, so a
killed search resumes where it stopped (its remaining trials are drawn afresh). Writes
``artifacts/serpenoid/frontier/trials_nXX.csv`` (every trial), ``frontier.png``, ``README.md``
(each count's search and front) and, per joint count, the front, the trials near it
(`snake_trl.studies.frontier.near_front`) and the search's rounds into
``envs/serpenoid_frontier.json``
(`snake_trl.studies.frontier.load_frontier`).
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

from snake_trl.cli import parse_args, run_recipe
from snake_trl.sim.presets import hand_tuned_gait
from snake_trl.studies.frontier import FRONTIER_SPACE, ROUND, SPACE, earlier_trials
from snake_trl.studies.tables import frontier_readme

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


def search(num_joints: int, max_trials: int, seed: int, out: Path) -> dict:
    """Run (or resume) the search of one joint count in rounds of `ROUND` trials until the
    stopping rule holds or `max_trials` trials (failed ones included) have run."""
    import optuna
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    from snake_trl.sim.config import SnakeConfig
    from snake_trl.studies.frontier import WINDOW, round_moves, search_converged
    from snake_trl.studies.scores import score_serpenoid

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    config = SnakeConfig.from_preset("paper", num_joints=num_joints)
    storage = JournalStorage(JournalFileBackend(str(out / f"study_n{num_joints:02d}.log")))
    sampler = optuna.samplers.TPESampler(
        seed=seed,
        multivariate=True,
        n_startup_trials=len(first_trials(num_joints)),
    )
    name = f"frontier_n{num_joints:02d}_wide"
    if name in {s.study_name for s in storage.get_all_studies()}:  # adds nothing to the journal
        study = optuna.load_study(study_name=name, storage=storage, sampler=sampler)
    else:
        study = optuna.create_study(
            study_name=name, storage=storage, directions=["maximize", "minimize"], sampler=sampler
        )
    # The study starts from the first search's trials, or else from the earlier grid and the
    # named gaits; the stopping rule counts only the rounds after them. Each is one journal
    # entry, so a kill while they are written is finished on the next start.
    earlier = earlier_trials(storage, f"frontier_n{num_joints:02d}")
    start = earlier or first_trials(num_joints)
    if "first" not in study.user_attrs:
        complete = sum(t.state.name == "COMPLETE" for t in earlier) if earlier else len(start)
        study.set_user_attr("first", complete)
    for trial in start[len(study.trials) :]:
        if earlier:
            study.add_trial(trial)
        else:
            study.enqueue_trial(trial)

    def objective(trial):
        params = {k: trial.suggest_float(k, *FRONTIER_SPACE[k]) for k in FRONTIER_SPACE}
        score = score_serpenoid(config, **params, seeds=STARTS)
        for key, value in score.items():
            trial.set_user_attr(key, value)
        trial.set_constraint("missed_starts", 1.0 - score["reach_rate"])  # feasible: <= 0
        return score["speed_mps"], score["cost_of_transport"]

    def finished() -> list[dict]:
        return [
            {"num_joints": num_joints, "trial": t.number, **t.params, **t.user_attrs}
            for t in study.trials
            if t.state == optuna.trial.TrialState.COMPLETE
        ]

    first = study.user_attrs["first"]
    while True:
        rows = finished()
        moves = round_moves(rows, first, ROUND, WINDOW)
        ran = sum(t.state.is_finished() for t in study.trials)  # failed ones too
        if search_converged(moves) or ran >= max_trials:
            break
        left = ROUND - (len(rows) - first) % ROUND  # to the end of this round
        study.optimize(objective, n_trials=min(left, max_trials - ran))
        print(f"n={num_joints}: {len(finished())} trials", flush=True)
    return {"rows": rows, "moves": moves, "converged": search_converged(moves)}


def write_outputs(searches: dict[int, dict], command: str, out: Path, path: Path):
    from snake_trl.infra.files import write_json_atomic, write_text_atomic
    from snake_trl.sim.starts import RESET_NOISE
    from snake_trl.studies.frontier import frontier_entry
    from snake_trl.studies.plots import serpenoid_frontier_figure

    data = json.loads(path.read_text()) if path.is_file() else {}
    data["_made_by"] = command
    for old in ("_space", "_near", "_stopping_rule"):  # now each joint count's own
        data.pop(old, None)
    data["_scored_over"] = f"{len(STARTS)} perturbed starts, reset noise {RESET_NOISE} rad"
    for n, result in sorted(searches.items()):
        rows = result["rows"]
        lines = [",".join(rows[0])] + [",".join(str(r[k]) for k in rows[0]) for r in rows]
        write_text_atomic("\n".join(lines) + "\n", out / f"trials_n{n:02d}.csv")
        data[str(n)] = frontier_entry(rows, result["moves"])
    write_json_atomic(data, path)
    serpenoid_frontier_figure(data, out, out / "frontier.png")
    write_text_atomic(frontier_readme(data, command), out / "README.md")


def main(argv: list[str] | None = None) -> int:
    from snake_trl.infra.grid import parse_ints
    from snake_trl.infra.pool import process_pool

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--joints", default="10,17", help="e.g. 10,17")
    parser.add_argument(
        "--trials", type=int, default=600, help="at most this many trials per count"
    )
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
    searches, failed = {}, []
    with process_pool(args.jobs) as pool:
        futures = {n: pool.submit(search, n, args.trials, args.seed, args.out) for n in joints}
        for n, future in futures.items():
            try:
                searches[n] = future.result()
            except Exception as err:  # one joint count failing costs only that count
                failed.append(n)
                print(f"n={n}: failed: {err!r}", file=sys.stderr)
    if searches:
        command = f"python recipes/frontier.py --joints {args.joints} --trials {args.trials}"
        write_outputs(searches, command + f" --seed {args.seed}", args.out, args.data)
        data = json.loads(args.data.read_text())
        for n in sorted(searches):
            e = data[str(n)]
            rule = "the stopping rule holds" if e["converged"] else "the stopping rule has not held"
            print(f"n={n}: {e['trials']} trials, {len(e['front'])} on the front; {rule}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(run_recipe(main, sys.argv[1:]))

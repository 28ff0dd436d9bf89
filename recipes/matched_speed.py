"""Learned gaits against the serpenoid and wave frontiers at matched speed, on held-out starts.

    python recipes/matched_speed.py artifacts/wave_learning/residual_v035 \\
        --out artifacts/wave_learning --best-out artifacts/energy_saving/best

Every finished run in the sweep directories is a seed of its configuration. Each seed's final
deterministic policy, the equation gait a residual configuration corrects (zero correction:
where its learning started), the hand-tuned gait (``recipes/baselines.py``'s pick, chosen on
starts 0-19), the serpenoid frontier's gaits near the learned speeds
(``envs/serpenoid_frontier.json``) and the wave frontier's (``--wave-frontier``) are
played from the selection starts 0-19 and the held-out starts 1000-1019
(`snake_trl.studies.matched.run_study`). The best configuration and its best seed are chosen on
the selection starts (lowest CoT ratio to the wave frontier, among the configurations of at
least `MIN_SEEDS` seeds); every number claimed is from the held-out starts, with
paired-bootstrap 95% intervals (`snake_trl.studies.compare`).

Writes to --out: ``summary.json`` (both start sets, every configuration), ``table.md``,
``matched_speed.png`` and ``learning_curves.png``; episodes are cached in ``--out/scores/``.
--best-out gets the chosen seed's files and its held-out scores.
"""

from __future__ import annotations

from snake_trl.cli import quiet_start

quiet_start(__name__)  # a Ctrl-C while torch loads: "interrupted", exit 130, no traceback

import argparse
import json
import sys
from pathlib import Path

from snake_trl.cli import dir_arg, parse_args, run_recipe
from snake_trl.infra.files import write_json_atomic, write_text_atomic
from snake_trl.infra.pool import process_pool
from snake_trl.infra.rundir import copy_run, not_a_copy, run_holding
from snake_trl.studies.compare import compare
from snake_trl.studies.matched import (
    BASELINES,
    SELECTION_STARTS,
    SETS,
    START_SETS,
    configurations,
    matched_speed_table,
    run_study,
)
from snake_trl.studies.plots import learning_curves, matched_speed_figure
from snake_trl.studies.records import baseline_start_counts
from snake_trl.studies.scores import policy_starts
from snake_trl.studies.stats import fmt_ci


def main(argv):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sweeps", type=Path, nargs="+", help="sweep directories")
    parser.add_argument("--out", type=dir_arg, required=True)
    parser.add_argument("--best-out", type=dir_arg, help="copy the chosen seed here")
    parser.add_argument("--jobs", type=int, default=2, help="runs or gaits scored at once")
    parser.add_argument(
        "--against",
        type=Path,
        help="a run (a policy a configuration started from): every seed's CoT over its, by start",
    )
    parser.add_argument(
        "--open-loop",
        action="store_true",
        help="each residual seed beside its open-loop equivalent (snake_trl.studies.openloop)",
    )
    parser.add_argument(
        "--baselines", type=Path, default=BASELINES, help="recipes/baselines.py's output"
    )
    parser.add_argument(
        "--wave-frontier", type=Path, help="the wave frontier's file (envs/wave_frontier.json)"
    )
    args = parse_args(parser, argv)
    if args.wave_frontier is not None:
        if not args.wave_frontier.is_file():
            parser.error(f"--wave-frontier {str(args.wave_frontier)!r} is not a file")
        from snake_trl.studies.wave import load_wave_frontier

        try:
            load_wave_frontier(17, args.wave_frontier)
        except ValueError as err:
            parser.error(f"--wave-frontier: {err}")
    if not (args.baselines / "gaits").is_dir():
        parser.error(
            f"--baselines {str(args.baselines)!r} holds no gaits/ folder; accepted: the output of "
            "recipes/baselines.py (the default is relative to the checkout: run from there)"
        )
    counts = baseline_start_counts(args.baselines / "gaits", "hand", 17)
    if len(SELECTION_STARTS) not in counts:  # every ratio's reference: before any run is scored
        parser.error(
            f"--baselines {str(args.baselines)!r} has no 17-joint hand-tuned gait played from "
            f"{len(SELECTION_STARTS)} starts (it has: {counts or 'none'}); accepted: the output "
            f"of recipes/baselines.py --starts {len(SELECTION_STARTS)}"
        )
    if args.against is not None and not (args.against / "last.pt").is_file():
        parser.error(f"--against {str(args.against)!r} is not a run directory (no last.pt)")
    if args.jobs < 1:
        parser.error(f"--jobs={args.jobs}; accepted: an integer >= 1")
    for k, sweep in enumerate(args.sweeps):
        if not sweep.is_dir():
            parser.error(f"sweep {str(sweep)!r} is not a directory")
        if sweep.resolve() in [s.resolve() for s in args.sweeps[:k]]:  # its seeds counted twice
            parser.error(f"sweep {str(sweep)!r} is named twice; accepted: each sweep once")
    if args.out.exists() and not args.out.is_dir():
        parser.error(f"--out {str(args.out)!r} is a file; accepted: a directory")
    if run_holding(args.out) is not None:  # its scores/ would land in a run's files
        parser.error(f"--out {str(args.out)!r} lies inside a run's directory; accepted: another")
    if args.best_out is not None and args.best_out.resolve() == args.out.resolve():
        parser.error(f"--best-out {str(args.best_out)!r} is --out; accepted: another directory")
    problem = None if args.best_out is None else not_a_copy(args.best_out)
    if problem is not None:  # copy_run would refuse it only after the whole study
        parser.error(f"--best-out {problem}; accepted: a new directory, or an earlier run copy")
    if not configurations(args.sweeps):
        parser.error(f"no finished runs in {', '.join(map(str, args.sweeps))}")
    cache = args.out / "scores"
    summary, configs, learned, refs = run_study(
        args.sweeps, args.out, args.jobs, args.baselines, args.wave_frontier
    )
    summary = {"command": "python recipes/matched_speed.py " + " ".join(argv), **summary}
    for name in configs:
        print(name, json.dumps(summary["configurations"][name]["held_out"]["cot_ratio_wave"]))
    if args.open_loop:
        open_loop(configs, learned, refs, summary, cache, args.jobs)
    if args.against is not None:
        from snake_trl.studies.openloop import paired_cot_ratio

        for which, starts in SETS.items():
            reference = policy_starts(args.against, starts, cache)
            for name, sets in learned.items():
                ratio = paired_cot_ratio(sets[which], [reference] * len(sets[which]))
                summary["configurations"][name][which]["over_start"] = ratio
        summary["against"] = str(args.against)
    chosen, best_run = summary["chosen"]["configuration"], Path(summary["chosen"]["run"])
    per_seed = summary["configurations"][chosen]["selection"]["cot_ratio_wave"]["per_seed"]
    write_json_atomic(summary, args.out / "summary.json")
    text = matched_speed_table(summary)
    if args.against is not None:
        rows = [
            f"| {name} | {fmt_ci(both['held_out']['over_start'], 3)} |"
            for name, both in summary["configurations"].items()
            if "over_start" in both["held_out"]
        ]
        text += (
            f"\nEach seed's CoT over the policy of {args.against} (--against), start by start, "
            "held-out starts (below 1: cheaper per metre than that policy):\n\n"
            "| configuration | CoT / --against's |\n|---|---|\n" + "\n".join(rows) + "\n"
        )
    if args.open_loop:
        from snake_trl.studies.matched import gain_table

        text += gain_table(summary)
    write_text_atomic(text, args.out / "table.md")
    matched_speed_figure(summary, refs["held_out"], args.out / "matched_speed.png")
    learning_curves(configs, args.out / "learning_curves.png")
    if args.best_out is not None:
        index = configs[chosen].index(best_run)
        scores = {
            "configuration": chosen,
            "run": str(best_run),
            "selection_cot_ratio_wave": per_seed[index],
            "held_out_episodes": learned[chosen]["held_out"][index],
        }
        copy_run(best_run, args.best_out, scores)
        print(f"chosen on the selection starts: {chosen}, {best_run.name} -> {args.best_out}")
    print(text)


def open_loop(configs, learned, refs, summary, cache, jobs):
    """Each residual configuration's seeds beside their open-loop equivalents: the equivalents
    against the references, and the policy over its equivalent, start by start."""
    # torch loads here, once the arguments are known to be good
    from snake_trl.studies.openloop import PHASE_MODES, open_loop_starts, paired_cot_ratio
    from snake_trl.train.checkpoints import load_checkpoint

    residual = {
        name: runs
        for name, runs in configs.items()
        if load_checkpoint(runs[0] / "last.pt")["env_kwargs"]["action_mode"] in PHASE_MODES
    }
    tasks = [(run, starts) for runs in residual.values() for run in runs for starts in START_SETS]
    with process_pool(jobs) as pool:
        list(pool.map(open_loop_starts, *zip(*tasks, strict=True), [cache] * len(tasks)))
    for name, runs in residual.items():
        for which, starts in SETS.items():
            equivalent = [open_loop_starts(run, starts, cache) for run in runs]
            fronts = {k: refs[which][k] for k in ("serpenoid", "wave")}
            entry = summary["configurations"][name][which]
            error = {"wave": summary["wave_search_error"]}
            entry["open_loop"] = compare(
                equivalent, refs[which]["hand"][0], fronts, search_error=error
            )
            entry["paired_cot_ratio"] = paired_cot_ratio(learned[name][which], equivalent)


if __name__ == "__main__":
    sys.exit(run_recipe(main, sys.argv[1:]))

"""Write artifacts/REPORT.md, its figures and tables, from the studies' run directories.

    python recipes/report.py                 # the committed studies and baselines
    python recipes/report.py --starts 20 --out artifacts/report --report artifacts/REPORT.md

Reads the finished runs of the seed study (``--seeds-sweep``), the joint-count sweep
(``--joints-sweep``) and the action-mode sweep (``--modes-sweep``), plays each run's final policy
from ``--starts`` perturbed starts (cached in ``--out/scores/`` beside the checkpoint's hash), and
reads the equation gaits' episodes from ``--baselines`` (``recipes/baselines.py``). Writes to
``--out``: ``runs.csv`` (every run's record: its means over the starts), ``baselines.csv`` (each
equation gait over the starts), ``reward_curves.png`` (Figs. 6-7), ``trajectories_<algo>.png``
(Figs. 4-5), ``speed_cot.png``, ``held_out.json`` (the seed study on the held-out starts
1000-1019, `snake_trl.studies.matched.held_out_check`; not with ``--no-held-out``), and with
the sweeps ``joints.png`` (Fig. 8) and ``action_modes.png``; then renders ``--report`` and
rewrites the results table of ``--readme`` (between its ``README_MARKERS``). The numbers,
tests and text are `snake_trl.studies.report`'s; nothing in the report is typed in by hand.
"""

from __future__ import annotations

from snake_trl.cli import quiet_start

quiet_start(__name__)  # a Ctrl-C while torch loads: "interrupted", exit 130, no traceback

import argparse
import sys
from pathlib import Path

from snake_trl.cli import dir_arg, file_arg, parse_args, run_recipe
from snake_trl.infra.files import (
    cannot_write,
    read_json_object,
    write_csv_atomic,
    write_json_atomic,
    write_text_atomic,
)
from snake_trl.sim.config import SnakeConfig
from snake_trl.sim.keys import GAIT_METRICS
from snake_trl.sim.metrics import summarize_starts
from snake_trl.studies import plots
from snake_trl.studies.matched import held_out_check, held_out_omega
from snake_trl.studies.plots import trajectory_figure
from snake_trl.studies.records import baseline_start_counts, joint_rows, load_study, seed_intervals
from snake_trl.studies.report import render
from snake_trl.studies.scores import provenance_section
from snake_trl.studies.tables import results_table, with_results

STUDIES = Path("artifacts/studies")


def commands(args) -> list[str]:
    """The commands that made the report's inputs, as the report lists them."""
    return [
        f"python recipes/sweep.py --out {args.seeds_sweep} --recipes ppo_snake trpo_snake "
        "--seeds 0-9",
        f"python recipes/sweep.py --out {args.joints_sweep} --joints 5-16,18 --seeds 0-2",
        f"python recipes/sweep.py --out {args.modes_sweep} --presets paper_serpenoid "
        "paper_joints energy_smooth energy_residual energy_smooth_residual --seeds 0-2",
        f"python recipes/baselines.py --joints 5-18 --starts {args.starts} --out {args.baselines}",
        f"python recipes/report.py --starts {args.starts}",
    ]


def main(argv):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds-sweep", type=Path, default=STUDIES / "paper_seeds")
    parser.add_argument("--joints-sweep", type=Path, default=STUDIES / "joints")
    parser.add_argument("--modes-sweep", type=Path, default=STUDIES / "action_modes")
    parser.add_argument("--baselines", type=Path, default=Path("artifacts/baselines"))
    parser.add_argument("--starts", type=int, default=20, help="perturbed starts per gait")
    parser.add_argument("--out", type=dir_arg, default=Path("artifacts/report"))
    parser.add_argument("--report", type=file_arg, default=Path("artifacts/REPORT.md"))
    parser.add_argument("--readme", type=Path, default=Path("README.md"))
    parser.add_argument("--no-trajectories", action="store_true", help="skip Figs. 4-5")
    parser.add_argument(
        "--no-held-out", action="store_true", help="skip the seed study on the held-out starts"
    )
    parser.add_argument("--jobs", type=int, default=2, help="gaits played at once")
    parser.add_argument(
        "--matched",
        type=Path,
        default=Path("artifacts/wave_learning/summary.json"),
        help="recipes/matched_speed.py's summary: the learned gait against the wave frontier",
    )
    args = parse_args(parser, argv)
    if not 2 <= args.starts <= 1000:
        parser.error(f"--starts {args.starts} is out of range; accepted: 2 to 1000")
    if args.jobs < 1:
        parser.error(f"--jobs={args.jobs}; accepted: an integer >= 1")
    try:
        with_results(args.readme.read_text(), "")
    except (OSError, ValueError) as err:
        parser.error(f"--readme {args.readme}: {err}")
    matched = read_json_object(args.matched) if args.matched.exists() else {}
    if matched is None:  # absent: the report has no matched-speed paragraph
        parser.error(f"--matched {args.matched} is torn or no JSON object; accepted: a summary")
    if not args.seeds_sweep.is_dir():  # its runs are read after the baselines are
        parser.error(f"--seeds-sweep {str(args.seeds_sweep)!r} is not a directory")
    for flag in ("joints_sweep", "modes_sweep"):  # their sections are left out if absent
        given = getattr(args, flag)
        if given != parser.get_default(flag) and not given.is_dir():
            parser.error(f"--{flag.replace('_', '-')} {str(given)!r} is not a directory")
    args.report.parent.mkdir(parents=True, exist_ok=True)  # as --out is made: inside it, say
    for flag in ("report", "readme"):  # written after the work
        if reason := cannot_write(getattr(args, flag)):
            parser.error(f"--{flag} {str(getattr(args, flag))!r}: {reason}")
    if not (args.baselines / "gaits").is_dir():
        parser.error(f"--baselines {args.baselines}: no gaits/ (python recipes/baselines.py)")
    found = baseline_start_counts(args.baselines / "gaits", "hand", 17)
    if args.starts not in found:  # before any run is scored on those starts
        has = f"it has one for {', '.join(map(str, found))} starts" if found else "it has none"
        parser.error(
            f"--baselines {args.baselines} has no 17-joint hand-tuned gait played from "
            f"--starts {args.starts} starts ({has}); make it with python recipes/baselines.py "
            f"--starts {args.starts} --out {args.baselines}"
        )
    study = load_study(
        args.seeds_sweep,
        args.baselines,
        args.out / "scores",
        args.starts,
        joints=args.joints_sweep if args.joints_sweep.is_dir() else None,
        modes=args.modes_sweep if args.modes_sweep.is_dir() else None,
    )
    if not any(study.records.values()):
        parser.error(f"no finished runs under {args.seeds_sweep}")
    study.commands, study.trajectories = commands(args), not args.no_trajectories
    study.matched = matched or None
    cache = args.out / "scores"
    if not args.no_held_out:
        paper = SnakeConfig.from_preset("paper")  # the seed study's body
        runs, hand, front = study.runs, study.hand, study.front
        study.held_out = held_out_check(runs, hand, front, paper, cache, args.jobs)
        study.omega_held_out = held_out_omega(study, paper, cache)

    args.out.mkdir(parents=True, exist_ok=True)
    records = [r for recs in study.records.values() for r in recs]
    records += [r for n, recs in study.joints.items() if n != 17 for r in recs]
    records += [r for m, recs in study.modes.items() if m != "omega" for r in recs]
    means = [{k: v for k, v in r.items() if k != "episodes"} for r in records]  # not per start
    write_csv_atomic(means, args.out / "runs.csv")
    write_csv_atomic(
        [
            {k: g[k] for k in ("kind", "num_joints", "amplitude", "omega", "phase_offset")}
            | summarize_starts(g["episodes"])
            for gaits in study.baselines.values()
            for g in gaits
        ],
        args.out / "baselines.csv",
    )
    plots.reward_curves(study.runs, args.out / "reward_curves.png")
    points = {label: recs for label, recs in study.records.items() if recs}
    points["hand-tuned"] = [summarize_starts(study.hand["episodes"])]
    wave = [p["report"] for p in study.wave_front]
    plots.speed_cot_figure(points, study.front, args.out / "speed_cot.png", wave)
    if not args.no_trajectories:
        for label, runs in study.runs.items():
            if runs:
                trajectory_figure(
                    runs[0], study.hand, args.out / f"trajectories_{label.lower()}.png"
                )
    rows = joint_rows(study)
    if len(rows) > 1:
        plots.joint_figure(rows, args.out / "joints.png")
    if len(study.modes) > 1:
        stats = {m: seed_intervals(recs) for m, recs in study.modes.items()}
        keys = {k: GAIT_METRICS[k] for k in ("speed_mps", "cost_of_transport")}
        plots.bar_figure(stats, keys, args.out / "action_modes.png")
    if study.held_out:
        write_json_atomic(study.held_out, args.out / "held_out.json")
    where = provenance_section(cache, args.out / "replay_check.json")
    write_text_atomic(render(study).rstrip("\n") + "\n\n" + "\n".join(where), args.report)
    write_text_atomic(with_results(args.readme.read_text(), results_table(study)), args.readme)
    print(f"wrote {args.report}, {args.out}/ and the results table of {args.readme}")


if __name__ == "__main__":
    sys.exit(run_recipe(main, sys.argv[1:]))

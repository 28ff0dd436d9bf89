"""Learned gaits against the equation-gait frontier, at matched speed, over perturbed starts.

    python recipes/energy_saving.py artifacts/energy_saving/residual_v040 \\
        artifacts/energy_saving/smooth_v040 artifacts/studies/paper_seeds \\
        --out artifacts/energy_saving

`snake_trl.studies.energy.run_study` does the work: each finished run of the sweeps is a seed of
its configuration, played from the perturbed starts the baselines' equation gaits were played
from (``recipes/baselines.py``), set against the hand-tuned gait and, at its own speed, against
the re-scored 17-joint frontier. Writes to --out ``scores.csv``, ``summary.json``, ``table.md``,
``frontier_comparison.png`` and ``learning_curves.png``; a run's scores are kept in ``scores/``
beside its checkpoint's SHA-256, so adding a sweep re-plays only its runs.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from snake_trl.cli import dir_arg, parse_args, run_recipe
from snake_trl.studies.energy import run_study


def main(argv):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sweeps", type=Path, nargs="+", help="sweep directories")
    parser.add_argument("--out", type=dir_arg, required=True)
    parser.add_argument("--starts", type=int, default=20, help="perturbed starts per gait")
    parser.add_argument(
        "--baselines",
        type=Path,
        default=Path("artifacts/baselines"),
        help="recipes/baselines.py's output: the hand-tuned gait and the re-scored frontier",
    )
    parser.add_argument(
        "--best-out", type=Path, help="copy the best seed within the bounds (and its scores) here"
    )
    args = parse_args(parser, argv)
    if not 2 <= args.starts <= 1000:
        parser.error(
            f"--starts {args.starts} is out of range; accepted: 2 to 1000 (an interval needs two)"
        )
    for sweep in args.sweeps:
        if not sweep.is_dir():
            parser.error(f"sweep {str(sweep)!r} is not a directory")
    if not args.baselines.is_dir():
        parser.error(
            f"--baselines {str(args.baselines)!r} is not a directory; accepted: the output of "
            "recipes/baselines.py (the default is relative to the checkout: run from there)"
        )

    command = "python recipes/energy_saving.py " + " ".join(argv)
    print(run_study(args.sweeps, args.out, args.starts, args.baselines, args.best_out, command))


if __name__ == "__main__":
    sys.exit(run_recipe(main, sys.argv[1:]))

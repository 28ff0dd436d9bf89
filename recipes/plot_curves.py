"""Plot training curves from run directories: mean ± std across runs, against frames.

    python recipes/plot_curves.py artifacts/ppo_paper/run --out artifacts/ppo_paper/reward.png
    python recipes/plot_curves.py artifacts/runs/ppo_snake__paper__* --metric train/mean_abs_power_w

Each run's per-episode values (the torchrl CSV logger's ``logs/scalars/<metric>.csv``, or the
TensorBoard logger's event files in ``logs/`` for a run with ``logger.backend=tensorboard``) are
averaged in frame bins; with several runs the line is their mean and the band their std.
"""

from __future__ import annotations

from snake_trl.cli import quiet_start

quiet_start(__name__)  # a Ctrl-C while torch loads: "interrupted", exit 130, no traceback

import argparse
import shutil
import sys
from pathlib import Path

from snake_trl.cli import file_arg, parse_args, run_recipe
from snake_trl.infra.rundir import read_scalar
from snake_trl.studies.plots import plot_curves

DEFAULT_METRIC, FALLBACK_METRIC = "train/episode_return", "eval/episode_return"


def logged(run: Path, metric: str) -> bool:
    try:
        read_scalar(run, metric)
    except FileNotFoundError:
        return False
    return True


def main(argv: list[str] | None = None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, nargs="+")
    parser.add_argument(
        "--metric",
        help=f"default: {DEFAULT_METRIC}, or {FALLBACK_METRIC} for runs too short to end a "
        "training episode",
    )
    parser.add_argument("--out", type=file_arg, help="default: <first run>/<metric>.png")
    parser.add_argument("--bins", type=int, default=30)
    parser.add_argument("--title")
    args = parse_args(parser, argv)
    if not 1 <= args.bins <= 10_000:
        parser.error(f"--bins {args.bins} is out of range; accepted: an integer in [1, 10000]")
    resolved = [r.resolve() for r in args.runs]  # runs/a and ./runs/../runs/a are one run
    twice = [str(r) for k, r in enumerate(args.runs) if resolved[k] in resolved[:k]]
    if twice:  # its episodes would count as another seed's
        parser.error(f"run {twice[0]!r} is given twice; accepted: each run once")
    for run in args.runs:  # before any note on what is plotted
        if not (run / "config.json").is_file():
            parser.exit(2, f"error: {run} is not a run directory (it has no config.json)\n")
    if args.metric is None:
        args.metric = DEFAULT_METRIC
        if not all(logged(run, DEFAULT_METRIC) for run in args.runs):
            args.metric = FALLBACK_METRIC  # each evaluation is logged, short runs included
            print(f"note: a run has no finished training episode; plotting {FALLBACK_METRIC}")
    if args.out is None:
        args.out = args.runs[0] / f"{args.metric.replace('/', '_')}.png"
    import matplotlib
    from matplotlib.backend_bases import FigureCanvasBase

    formats = FigureCanvasBase.get_supported_filetypes()
    if args.out.suffix.lstrip(".").lower() not in formats:
        parser.error(
            f"--out {str(args.out)!r} has no image suffix matplotlib writes; accepted: "
            f"{', '.join('.' + f for f in sorted(formats))}"
        )
    tex = matplotlib.rcParams["pgf.texsystem"]  # a .pgf figure measures its text with it
    if args.out.suffix.lower() == ".pgf" and shutil.which(tex) is None:
        parser.error(f"--out {str(args.out)!r} needs {tex}, not found; accepted: another suffix")
    try:
        plot_curves(args.runs, args.metric, args.out, args.bins, args.title)
    except (FileNotFoundError, ValueError) as err:
        if isinstance(err, OSError) and err.filename is not None:  # the write's: exit 1
            raise
        parser.exit(2, f"error: {err}\n")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    sys.exit(run_recipe(main, sys.argv[1:]))

"""Plot training curves from run directories: mean ± std across runs, against frames.

    python recipes/plot_curves.py artifacts/ppo_paper/run --out artifacts/ppo_paper/reward.png
    python recipes/plot_curves.py artifacts/runs/ppo_snake__paper__* --metric train/mean_abs_power_w

Each run's per-episode values (the torchrl CSV logger's ``logs/scalars/<metric>.csv``) are
averaged in frame bins; with several runs the line is their mean and the band their std.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import matplotlib
import numpy as np

from snake_trl.rundir import read_scalar, save_figure

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def binned(rows: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Mean value of `rows` in each frame bin; NaN where a bin is empty."""
    index = np.digitize(rows[:, 0], edges[1:-1], right=True)
    return np.array(
        [
            rows[index == b, 1].mean() if (index == b).any() else np.nan
            for b in range(len(edges) - 1)
        ]
    )


def plot(run_dirs: list[Path], metric: str, out: Path, bins: int = 30, title: str | None = None):
    runs = [read_scalar(d, metric) for d in run_dirs]
    top = max(r[:, 0].max() for r in runs)
    edges = np.linspace(0, top, bins + 1)
    curves = np.stack([binned(r, edges) for r in runs])
    centers = (edges[:-1] + edges[1:]) / 2
    mean = np.nanmean(curves, axis=0)
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(centers, mean, color="tab:red", label=f"mean of {len(runs)} run(s)")
    if len(runs) > 1:
        std = np.nanstd(curves, axis=0)
        ax.fill_between(
            centers, mean - std, mean + std, color="tab:blue", alpha=0.3, label="± std across runs"
        )
    ax.set_xlabel("frames")
    ax.set_ylabel(metric)
    ax.set_title(title or metric)
    ax.legend()
    fig.tight_layout()
    save_figure(fig, out, dpi=120)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", type=Path, nargs="+")
    parser.add_argument("--metric", default="train/episode_return")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--bins", type=int, default=30)
    parser.add_argument("--title")
    args = parser.parse_args()
    try:
        plot(args.runs, args.metric, args.out, args.bins, args.title)
    except FileNotFoundError as err:
        parser.exit(2, f"error: {err}\n")


if __name__ == "__main__":
    main()

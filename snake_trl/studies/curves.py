"""A run's training curve, read from its logged training return: its late mean and rise, how
much it falls back, and the frames it takes to reach a return, which the report's claims on
convergence, consistency and training speed read."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from snake_trl.infra.rundir import read_scalar
from snake_trl.studies.stats import binned

RETURN = "train/episode_return"
LATE = 0.2
"""The last fifth of training is "late": the convergence and approach claims read it."""


def late_mean(run: Path, metric: str = RETURN, late: float = LATE) -> float:
    """The run's mean logged `metric` over the last `late` of its frames."""
    rows = read_scalar(run, metric)
    end = rows[:, 0].max()
    return float(rows[rows[:, 0] > (1 - late) * end, 1].mean())


def late_rise(run: Path, late: float = LATE) -> float:
    """The rise of the training return at the end: its mean over the last `late` of the
    frames minus its mean over the `late` before."""
    rows = read_scalar(run, RETURN)
    end = rows[:, 0].max()
    last = rows[rows[:, 0] > (1 - late) * end, 1]
    before = rows[(rows[:, 0] > (1 - 2 * late) * end) & (rows[:, 0] <= (1 - late) * end), 1]
    return float(last.mean() - before.mean()) if len(last) and len(before) else math.nan


def binned_return(run: Path, bins: int) -> np.ndarray:
    """The run's training return averaged in `bins` equal frame bins (NaN where one is empty)."""
    rows = read_scalar(run, RETURN)
    return binned(rows, np.linspace(0, rows[:, 0].max(), bins + 1))


def return_drops(run: Path, bins: int = 20) -> float:
    """How much the training return falls back during training: the mean over consecutive
    frame bins of ``max(0, previous - next)`` of the binned return ("TRPO can get results worse
    than the previous episode"); 0 for a curve that never falls."""
    curve = binned_return(run, bins)
    curve = curve[np.isfinite(curve)]
    return float(np.maximum(0.0, -np.diff(curve)).mean()) if len(curve) > 1 else math.nan


def frames_to_return(run: Path, threshold: float, bins: int = 20) -> float:
    """The frames at the end of the first frame bin whose mean training return reaches
    `threshold`; the run's last frame if none does."""
    rows = read_scalar(run, RETURN)
    edges = np.linspace(0, rows[:, 0].max(), bins + 1)
    reached = np.flatnonzero(binned(rows, edges) >= threshold)
    return float(edges[reached[0] + 1] if len(reached) else edges[-1])


def return_threshold(runs: list[Path], share: float = 0.9, bins: int = 20) -> float:
    """`share` of the way from the first bin of the runs' mean binned training return to its
    highest bin: the return every run is timed to by `frames_to_return`."""
    curves = np.stack([binned_return(run, bins) for run in runs])
    mean = np.nanmean(curves[:, np.isfinite(curves).any(axis=0)], axis=0)
    return float(mean[0] + share * (mean.max() - mean[0]))


def return_range(runs: list[Path], bins: int = 20) -> float:
    """The span of the mean binned training return over runs: the scale a convergence margin
    is a fraction of."""
    curves = np.stack([binned_return(run, bins) for run in runs])
    mean = np.nanmean(curves[:, np.isfinite(curves).any(axis=0)], axis=0)  # bins some run fills
    return float(mean.max() - mean.min())

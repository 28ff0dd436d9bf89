"""The figures of the recipes and the report (matplotlib, written atomically).

Training curves are a run's logged per-episode values (the torchrl CSV logger's
``logs/scalars/<metric>.csv``) averaged in frame bins; over several runs the line is their mean
and the band their standard deviation, like the paper's Figs. 6-7.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib
import numpy as np

from snake_trl.infra.files import save_figure
from snake_trl.infra.rundir import read_scalar

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def binned(rows: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Mean value of `rows` (frames, value) in each frame bin; NaN where a bin is empty."""
    index = np.digitize(rows[:, 0], edges[1:-1], right=True)
    return np.array(
        [
            rows[index == b, 1].mean() if (index == b).any() else np.nan
            for b in range(len(edges) - 1)
        ]
    )


def curve_band(ax, run_dirs: Sequence[Path], metric: str, bins: int, goal: float | None = None):
    """Draw the runs' binned `metric` on `ax`: the mean over runs and, with two or more, ± std."""
    series = [read_scalar(d, metric) for d in run_dirs]
    edges = np.linspace(0, max(s[:, 0].max() for s in series), bins + 1)
    curves = np.stack([binned(s, edges) for s in series])
    centers = (edges[:-1] + edges[1:]) / 2
    finite = np.isfinite(curves).any(axis=0)  # sparse metrics leave bins empty
    mean = np.nanmean(curves[:, finite], axis=0)
    ax.plot(centers[finite], mean, color="tab:red", label=f"mean of {len(series)} run(s)")
    if len(series) > 1:
        std = np.nanstd(curves[:, finite], axis=0)
        x = centers[finite]
        ax.fill_between(x, mean - std, mean + std, color="tab:blue", alpha=0.3, label="± std")
    if goal is not None:
        ax.axhline(goal, color="gray", lw=0.8, ls="--")
    ax.set_xlabel("frames")


def plot_curves(run_dirs: Sequence[Path], metric: str, out: Path, bins: int = 30, title=None):
    """One figure of `metric` over `run_dirs` (``recipes/plot_curves.py``)."""
    fig, ax = plt.subplots(figsize=(7, 4))
    curve_band(ax, run_dirs, metric, bins)
    ax.set_ylabel(metric)
    ax.set_title(title or metric)
    ax.legend()
    fig.tight_layout()
    save_figure(fig, out, dpi=120)


def reward_curves(groups: Mapping[str, Sequence[Path]], path: Path, bins: int = 25, goal=100.0):
    """The training return of each group of runs side by side (Figs. 6-7: mean ± std)."""
    fig, axes = plt.subplots(1, len(groups), figsize=(11, 4), sharey=True, squeeze=False)
    for ax, (name, dirs) in zip(axes[0], groups.items(), strict=True):
        ax.set_title(f"{name}: {len(dirs)} seed{'' if len(dirs) == 1 else 's'}")
        if dirs:
            curve_band(ax, dirs, "train/episode_return", bins, goal)
            ax.legend(loc="lower right")
    axes[0][0].set_ylabel("training episode return")
    fig.tight_layout()
    save_figure(fig, path)


def interval_plot(ax, x, cis: Sequence[dict], label: str, **style):
    """Means with their 95% intervals (`mean_ci` dicts) as error bars."""
    mean = [c["mean"] for c in cis]
    half = [np.nan_to_num(c["half_width"]) for c in cis]
    ax.errorbar(x, mean, yerr=half, capsize=3, label=label, **style)


def joint_figure(rows: Sequence[dict], path: Path):
    """Fig. 8: power per joint and cost of transport against joint count, PPO and baselines;
    each row has ``num_joints`` and `mean_ci` dicts under ``ppo_<key>``, ``hand_<key>``,
    ``efficient_<key>`` for key in q_average_w and cost_of_transport."""
    n = [r["num_joints"] for r in rows]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for ax, key, label in (
        (axes[0], "q_average_w", "signed power per joint, q_average (W)"),
        (axes[1], "cost_of_transport", "cost of transport"),
    ):
        interval_plot(ax, n, [r[f"ppo_{key}"] for r in rows], "PPO", color="tab:red", marker="o")
        for who, color, marker in (("hand", "tab:blue", "s"), ("efficient", "tab:green", "^")):
            cis = [r[f"{who}_{key}"] for r in rows]
            interval_plot(ax, n, cis, who, color=color, marker=marker, ls="--")
        ax.set_xlabel("joints")
        ax.set_ylabel(label)
        ax.legend()
    fig.suptitle("mean and 95% interval (PPO: over seeds; equation gaits: over perturbed starts)")
    fig.tight_layout()
    save_figure(fig, path)


def bar_figure(stats: Mapping[str, Mapping[str, dict]], keys: Mapping[str, str], path: Path):
    """One bar per group for each of `keys` (key -> axis label), with its 95% interval."""
    fig, axes = plt.subplots(1, len(keys), figsize=(4.5 * len(keys), 3.5), squeeze=False)
    names = list(stats)
    for ax, (key, label) in zip(axes[0], keys.items(), strict=True):
        mean = [stats[m][key]["mean"] for m in names]
        half = [np.nan_to_num(stats[m][key]["half_width"]) for m in names]
        ax.bar(names, mean, yerr=half, capsize=4, color="tab:red", alpha=0.7)
        ax.set_ylabel(label)
    fig.suptitle("mean and 95% interval over seeds")
    fig.tight_layout()
    save_figure(fig, path)


def frontier_line(ax, front: Sequence[dict], label: str, style: str = "k-"):
    """The speed-CoT frontier (dicts with ``speed_mps`` and ``cost_of_transport``) as a line."""
    speeds = [p["speed_mps"] for p in front]
    ax.plot(speeds, [p["cost_of_transport"] for p in front], style, lw=1, label=label)


def speed_cot_figure(points: Mapping[str, Sequence[dict]], front: Sequence[dict], path: Path):
    """Speed against cost of transport: the equation-gait frontier as a line, and each named
    set of gaits (dicts with ``speed_mps`` and ``cost_of_transport``) as points."""
    fig, ax = plt.subplots(figsize=(7, 4.5))
    frontier_line(ax, front, "equation-gait frontier", "k-")
    for (name, pts), marker in zip(points.items(), "os^vDP*", strict=False):
        ax.plot(
            [p["speed_mps"] for p in pts],
            [p["cost_of_transport"] for p in pts],
            marker,
            ls="none",
            label=name,
        )
    ax.set_xlabel("speed (m/s)")
    ax.set_ylabel("cost of transport")
    ax.legend()
    fig.tight_layout()
    save_figure(fig, path)


def trajectories(runs: Mapping[str, object], path: Path, label: str, action_label: str):
    """Figs. 4-5: joint angles over time of each rollout (TensorDicts), and the first action."""
    first = next(iter(runs.values()))
    n = first["next", "joint_angle"].shape[-1]
    joints = sorted({0, n // 2, n - 1})
    fig, axes = plt.subplots(len(joints) + 1, 1, figsize=(8, 2.2 * (len(joints) + 1)), sharex=True)
    for name, td in runs.items():
        t = td["next", "sim_time_s"].squeeze(-1).numpy()
        for ax, j in zip(axes, joints, strict=False):
            ax.plot(t, td["next", "joint_angle"][:, j].numpy(), label=name, lw=1)
            ax.set_ylabel(f"joint {j + 1} (rad)")
        axes[-1].plot(t, td["action"][:, 0].numpy(), label=name, lw=1)
    axes[-1].set_ylabel(action_label)
    axes[-1].set_xlabel("time (s)")
    axes[0].legend(loc="upper right")
    axes[0].set_title(f"Joint angles: {label} vs the equation controller")
    fig.tight_layout()
    save_figure(fig, path, dpi=120)

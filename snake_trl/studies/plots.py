"""The figures of the recipes and the report (matplotlib, written atomically).

Training curves are a run's logged per-episode values (the torchrl CSV logger's
``logs/scalars/<metric>.csv``) averaged in frame bins; over several runs the line is their mean
and the band their standard deviation, like the paper's Figs. 6-7.
"""

from __future__ import annotations

import csv
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path

import matplotlib
import numpy as np

from snake_trl.infra.files import save_figure
from snake_trl.infra.rundir import read_scalar
from snake_trl.sim.keys import GAIT_PARAMETERS
from snake_trl.sim.starts import RESET_NOISE
from snake_trl.studies.stats import binned

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def curve_band(ax, run_dirs: Sequence[Path], metric: str, bins: int, goal: float | None = None):
    """Draw the runs' binned `metric` on `ax`: the mean over runs and, with two or more, ± std."""
    series = [read_scalar(d, metric) for d in run_dirs]
    edges = np.linspace(0, max(s[:, 0].max() for s in series), bins + 1)
    curves = np.stack([binned(s, edges) for s in series])
    centers = (edges[:-1] + edges[1:]) / 2
    finite = np.isfinite(curves).any(axis=0)  # sparse metrics leave bins empty
    if not finite.any():
        raise ValueError(
            f"{metric} has no finite value in {len(series)} run(s) (a time never reached is NaN): "
            "nothing to plot"
        )
    mean = np.nanmean(curves[:, finite], axis=0)
    marker = "o" if finite.sum() == 1 else None  # one point is drawn, not an empty line
    label = f"mean of {len(series)} run(s)"
    ax.plot(centers[finite], mean, color="tab:red", marker=marker, label=label)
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
    ax.set_ylabel(metric, parse_math=False)  # a "$" in a title is text, not TeX
    ax.set_title(title or metric, parse_math=False)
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


def speed_cot_figure(
    points: Mapping[str, Sequence[dict]], front: Sequence[dict], path: Path, wave=()
):
    """Speed against cost of transport: the serpenoid frontier and, if given, the wave
    frontier (`wave`: dicts with ``speed_mps`` and ``cost_of_transport``) as lines, and each
    named set of gaits as points."""
    fig, ax = plt.subplots(figsize=(7, 4.5))
    frontier_line(ax, front, "serpenoid frontier", "k-")
    if wave:
        frontier_line(ax, wave, "travelling-wave frontier", "b.--")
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


def gait_shape_figure(runs: Mapping[str, object], path: Path, title: str):
    """Each rollout's (TensorDicts) gait along the body, fitted by one travelling sinusoid
    (`snake_trl.studies.gaitfit.serpenoid_fit`): its joint amplitudes and its lag behind the
    first joint, with the fitted omega and its r2."""
    from snake_trl.studies.gaitfit import serpenoid_fit

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
    for name, td in runs.items():
        t = td["next", "sim_time_s"].squeeze(-1).numpy()
        fit = serpenoid_fit(t, td["next", "joint_angle"].numpy())
        joints = np.arange(1, len(fit["amplitudes"]) + 1)
        label = f"{name} (omega {fit['omega']:.2f} rad/s, r2 {fit['r2']:.2f})"
        axes[0].plot(joints, fit["amplitudes"], "o-", ms=3, label=label)
        axes[1].plot(joints, fit["lags"], "o-", ms=3, label=label)
    axes[0].set_ylabel("fitted amplitude (rad)")
    axes[1].set_ylabel("lag behind joint 1 (rad)")
    for ax in axes:
        ax.set_xlabel("joint")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    save_figure(fig, path, dpi=120)


def trajectory_figure(run: Path, hand: dict, path: Path):
    """Figs. 4-5: a run's deterministic episode from start 0 against the hand-tuned gait's."""
    from snake_trl.sim.actions import ACTION_MODES
    from snake_trl.sim.metrics import rollouts
    from snake_trl.sim.serpenoid import serpenoid_policy
    from snake_trl.studies.plots import trajectories
    from snake_trl.train.checkpoints import load_checkpoint, load_env, load_policy, run_label

    checkpoint = run / "last.pt"
    gait = {k: hand[k] for k in GAIT_PARAMETERS}
    env = load_env(checkpoint, reset_noise=RESET_NOISE, seed=0, **gait)
    try:
        label = run_label(load_checkpoint(checkpoint))
        out = {}
        for name, policy in ((label, load_policy(checkpoint)), ("serpenoid", None)):
            env.set_seed(0)  # both gaits meet start 0
            (out[name],) = rollouts(env, policy or serpenoid_policy(env), 1)
        trajectories(out, path, label, ACTION_MODES[env.action_mode].label)
    finally:
        env.close()


CURVES = {
    "train/mean_abs_power_w": "absolute power, training episodes (W)",
    "eval/speed_mps": "speed, deterministic evaluation (m/s)",
    "eval/cost_of_transport": "CoT, deterministic evaluation",
    "losses/multiplier": "Lagrange multiplier",
}


def learning_curves(configs: dict[str, list[Path]], path: Path, bins: int = 20):
    """Per configuration, the mean over seeds of each of `CURVES` against frames."""
    fig, axes = plt.subplots(2, 2, figsize=(11, 7), sharex=True)
    for name, runs in configs.items():
        for ax, metric in zip(axes.flat, CURVES, strict=True):
            logged = [run for run in runs if (run / "logs/scalars" / f"{metric}.csv").is_file()]
            series = [read_scalar(run, metric) for run in logged]  # the paper's logs no multiplier
            if not series:
                continue
            edges = np.linspace(0, max(r[:, 0].max() for r in series), bins + 1)
            with warnings.catch_warnings():  # a bin no seed logged an episode in stays NaN
                warnings.simplefilter("ignore", RuntimeWarning)
                mean = np.nanmean(np.stack([binned(r, edges) for r in series]), axis=0)
            centre, seen = (edges[:-1] + edges[1:]) / 2, np.isfinite(mean)  # eval logs sparsely
            ax.plot(centre[seen], mean[seen], label=f"{name} ({len(series)})")
    for ax, title in zip(axes.flat, CURVES.values(), strict=True):
        ax.set_title(title, fontsize=9)
        ax.grid(alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel("frames")
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    save_figure(fig, path)


def matched_speed_figure(summary: dict, fronts: dict, path: Path) -> None:
    """`snake_trl.studies.matched`'s configurations on the held-out starts, against both
    frontiers there, in speed and cost of transport."""
    from snake_trl.studies.scores import metric_array

    fig, ax = plt.subplots(figsize=(7.5, 5))
    for name, style in (("serpenoid", "k.-"), ("wave", "b.--")):
        points = sorted(
            (metric_array(e, "speed_mps").mean(), metric_array(e, "cost_of_transport").mean())
            for e in fronts[name]
        )
        ax.plot(*zip(*points, strict=True), style, label=f"{name} frontier (held-out starts)")
    for name, both in summary["configurations"].items():
        s = both["held_out"]
        x, y = s["speed_mps"], s["cost_of_transport"]
        ax.errorbar(
            x["mean"],
            y["mean"],
            xerr=[[x["mean"] - x["low"]], [x["high"] - x["mean"]]],
            yerr=[[y["mean"] - y["low"]], [y["high"] - y["mean"]]],
            fmt="o",
            capsize=3,
            label=name,
        )
    ax.set(xlabel="speed (m/s)", ylabel="cost of transport", title="held-out starts 1000-1019")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path)


def serpenoid_frontier_figure(data: dict, trials: Path, path: Path):
    """Per joint count of `data` (``envs/serpenoid_frontier.json``), every trial that always
    reached (``trials/trials_nXX.csv``), the front and the hand-tuned gait."""
    from snake_trl.sim.presets import hand_tuned_gait

    hand_gait = tuple(hand_tuned_gait().values())
    counts = sorted(int(k) for k in data if k.isdigit())
    fig, axes = plt.subplots(1, len(counts), figsize=(5 * len(counts), 4), squeeze=False)
    for ax, n in zip(axes[0], counts, strict=True):
        with (trials / f"trials_n{n:02d}.csv").open() as f:
            rows = [{k: float(v) for k, v in r.items()} for r in csv.DictReader(f)]
        ok = [r for r in rows if r["reach_rate"] == 1.0]
        ax.scatter(
            [r["speed_mps"] for r in ok],
            [r["cost_of_transport"] for r in ok],
            s=8,
            c="0.7",
            label="gaits that always reached",
        )
        front = data[str(n)]["front"]
        ax.errorbar(
            [p["speed_mps"] for p in front],
            [p["cost_of_transport"] for p in front],
            xerr=[p["speed_mps_std"] for p in front],
            yerr=[p["cost_of_transport_std"] for p in front],
            fmt="o-",
            ms=3,
            lw=1,
            capsize=2,
            label="frontier (mean ± std over starts)",
        )
        hand = next(
            (r for r in rows if tuple(r[k] for k in GAIT_PARAMETERS) == hand_gait),
            None,
        )
        if hand:
            ax.plot(hand["speed_mps"], hand["cost_of_transport"], "r*", ms=10, label="hand-tuned")
        ax.set(xlabel="speed (m/s)", ylabel="cost of transport", title=f"{n} joints")
        if front:  # a search of a few trials may have no gait that always reached
            ax.set_ylim(0, max(p["cost_of_transport"] for p in front) * 1.5)
        else:
            ax.text(
                0.5,
                0.5,
                "no gait reached from every start yet",
                ha="center",
                transform=ax.transAxes,
            )
        ax.legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, path, dpi=120)


def wave_frontier_figure(data: dict, fronts: dict[int, list[dict]], path: Path):
    """Per joint count of `data` (``envs/wave_frontier.json``), the serpenoid frontier of
    `fronts` and the wave frontier's points on each start set they were re-scored on."""
    counts = sorted(int(k) for k in data if k.isdigit())
    fig, axes = plt.subplots(1, len(counts), figsize=(5 * len(counts), 4), squeeze=False)
    for ax, n in zip(axes[0], counts, strict=True):
        front = fronts[n]
        ax.plot(
            [p["speed_mps"] for p in front],
            [p["cost_of_transport"] for p in front],
            "o-",
            ms=3,
            label="serpenoid frontier (5 search starts)",
        )
        points = sorted(
            (p for p in data[str(n)].values() if p.get("gait")), key=lambda p: p["target_speed"]
        )
        for key, style in (("report", "s-"), ("held_out", "^--")):
            ax.plot(
                [p[key]["speed_mps"] for p in points if key in p],
                [p[key]["cost_of_transport"] for p in points if key in p],
                style,
                ms=4,
                label=f"wave frontier, {data.get('_' + key, key)}",
            )
        ax.set(xlabel="speed (m/s)", ylabel="cost of transport", title=f"{n} joints")
        ax.legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, path)

"""Write artifacts/REPORT.md, its figures and tables, from the run directories.

    python recipes/report.py                     # reads artifacts/sweeps/paper_seeds
    python recipes/report.py --sweep DIR --out artifacts/report --report artifacts/REPORT.md

Reads every finished run of the seed sweep (``status.json`` ok, ``eval.json``, the CSV logs),
the hand-tuned serpenoid (played here, one episode) and the optimized one
(``envs/optimized_serpenoid.json``). Writes to ``--out``: ``final_metrics.csv`` (every run's
final deterministic episode), ``final_metrics_ci.csv`` (mean and 95% CI per algorithm),
``reward_curves.png`` (mean ± std over seeds, like the paper's Figs. 6-7),
``trajectories_<algo>.png`` (joint angles of seed 0 against the equation controller, like
Figs. 4-5), and, when the joint-count sweep (``--joints-sweep``) has finished runs,
``joints.png`` and its table (PPO's q_average, the paper's Eq. 7, against both baselines per
joint count); then renders ``--report`` from them. Nothing in the report is typed in by hand.
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import matplotlib
import numpy as np

from snake_trl import SnakeConfig, SnakeEnv, optimized_gait
from snake_trl.checkpoints import run_label
from snake_trl.core import GRAVITY
from snake_trl.keys import GAIT_METRICS
from snake_trl.paper import PAPER_RESULTS
from snake_trl.presets import load_preset
from snake_trl.rundir import read_eval, save_figure, write_csv_atomic, write_text_atomic
from snake_trl.serpenoid import optimized_gait_counts, play_gait
from snake_trl.stats import (
    fmt_ci,
    holm,
    linear_trend,
    mean_ci,
    proportion_ci,
    spread_p,
    welch_p,
)
from snake_trl.sweep import read_status

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "recipes"))
from optimize_serpenoid import GRID  # noqa: E402
from plot_curves import binned, read_scalar  # noqa: E402

GRID_POINTS = math.prod(len(v) for v in GRID.values())  # the trials before TPE

ALGOS = ("PPO", "TRPO")
"""The labels of the algorithms the paper compares (their recipes declare them)."""
METRICS = GAIT_METRICS
FEW = "too few seeds yet"
# undefined or not comparable for a run that missed the target: averaged over those that reached
REACHED_ONLY = ("time_to_target_s", "cost_of_transport")
PAPER_JOINTS = 17
MODES = {  # preset -> the action mode PPO learns in
    "paper": "omega",
    "paper_serpenoid": "serpenoid",
    "paper_joints": "joints",
}
PAPER = PAPER_RESULTS


# -- reading ----------------------------------------------------------------------------------
def finished_runs(sweep: Path) -> dict[str, list[Path]]:
    """Run directories of the paper's algorithms (`ALGOS`, by the label their recipe gave
    them) whose status is ok, in seed order."""
    runs = {name: [] for name in ALGOS}
    for d in by_seed(Path(sweep).glob("*__s*")):
        status, record = read_status(d), read_eval(d)
        if status and status["status"] == "ok" and record:
            label = run_label({"recipe": status["spec"]["recipe"], **record})
            if label in runs:
                runs[label].append(d)
    return runs


def by_seed(dirs) -> list[Path]:
    return sorted(dirs, key=lambda p: int(p.name.rsplit("__s", 1)[1]))


@functools.cache  # the seed study's PPO runs are read for three sections
def run_record(run_dir: Path) -> dict:
    summary = json.loads((run_dir / "eval.json").read_text())["summary"]
    status = read_status(run_dir)
    seconds = sum(
        read_scalar(run_dir, f"charts/{k}")[:, 1].sum() for k in ("collect_s", "update_s")
    )
    return {
        "run": run_dir.name,
        "seed": status["spec"]["seed"],
        "reached": summary["reach_rate"] == 1.0,
        **{k: summary[k] for k in METRICS},
        "train_s": float(seconds),
        "wall_s": status["seconds"],
    }


# -- statistics -------------------------------------------------------------------------------
def pooled(records: list[dict], key: str) -> list[float]:
    """`key` of every run, or of the runs that reached the target for a REACHED_ONLY key."""
    return [r[key] for r in records if r["reached"] or key not in REACHED_ONLY]


def summarize_algo(records: list[dict]) -> dict:
    reached = sum(r["reached"] for r in records)
    out = {"reach_rate": proportion_ci(reached, len(records))}
    for key in METRICS:
        out[key] = mean_ci(pooled(records, key))
    return out


# -- figures ----------------------------------------------------------------------------------
def reward_curves(runs: dict[str, list[Path]], path: Path, bins: int = 25):
    fig, axes = plt.subplots(1, len(runs), figsize=(11, 4), sharey=True, squeeze=False)
    for ax, (algo, dirs) in zip(axes[0], runs.items(), strict=True):
        ax.set_title(f"{algo}: {len(dirs)} seed{'' if len(dirs) == 1 else 's'}")
        ax.set_xlabel("frames")
        if not dirs:
            continue
        series = [read_scalar(d, "train/episode_return") for d in dirs]
        edges = np.linspace(0, max(s[:, 0].max() for s in series), bins + 1)
        curves = np.stack([binned(s, edges) for s in series])
        centers = (edges[:-1] + edges[1:]) / 2
        mean, std = np.nanmean(curves, axis=0), np.nanstd(curves, axis=0)
        ax.plot(centers, mean, color="tab:red", label="mean over seeds")
        ax.fill_between(centers, mean - std, mean + std, color="tab:blue", alpha=0.3, label="± std")
        ax.axhline(100, color="gray", lw=0.8, ls="--")
        ax.legend(loc="lower right")
    axes[0][0].set_ylabel("training episode return")
    fig.tight_layout()
    save_figure(fig, path)


# -- the joint-count sweep --------------------------------------------------------------------
def joint_sweep(sweep: Path, paper_runs: list[Path]) -> dict[int, list[dict]]:
    """Finished PPO runs of the joint-count sweep, by joint count, as final-episode records.
    The seed study's PPO runs are the paper's 17-joint setting, so they are the sweep's point at
    17 joints unless the sweep ran that count itself."""
    dirs: dict[int, list[Path]] = {}
    for d in by_seed(Path(sweep).glob("ppo_snake__*__n*__s*")):
        status = read_status(d)
        if status and status["status"] == "ok":
            dirs.setdefault(status["spec"]["num_joints"], []).append(d)
    if dirs and paper_runs:
        dirs.setdefault(PAPER_JOINTS, paper_runs)
    by_count = {}
    for n, runs in sorted(dirs.items()):
        by_count[n] = [{"num_joints": n, **run_record(d)} for d in runs]
        for rec in by_count[n]:
            rec["q_average_w"] = rec["mean_power_w"] / n  # the paper's Eq. 7
            rec["abs_power_per_joint_w"] = rec["mean_abs_power_w"] / n
    return by_count


def mode_runs(sweep: Path, paper_runs: list[Path]) -> dict[str, list[Path]]:
    """PPO's finished runs per action mode: the seed study's for omega, the sweep's for the
    others, in seed order."""
    runs = {mode: [] for mode in MODES.values()}
    runs[MODES["paper"]] = list(paper_runs)
    for d in by_seed(Path(sweep).glob("ppo_snake__*__s*")):
        status = read_status(d)
        preset = status["spec"]["preset"] if status else None
        if status and status["status"] == "ok" and preset in MODES and preset != "paper":
            runs[MODES[preset]].append(d)
    return runs


def hand_tuned(num_joints: int = 17) -> dict:
    """One deterministic episode of the hand-tuned serpenoid on the paper's body."""
    return play_gait(SnakeConfig(**{**load_preset("paper"), "num_joints": num_joints}))


def joint_rows(by_count: dict[int, list[dict]]) -> list[dict]:
    """One row per joint count: PPO's q_average, absolute power per joint and cost of transport
    with CIs, beside the hand-tuned and the optimized serpenoid on the same body."""
    rows = []
    for n, recs in by_count.items():
        hand = hand_tuned(n)
        try:
            opt = optimized_gait(n)
        except ValueError:
            opt = None
        row = {"num_joints": n, "seeds": len(recs), "q_values": [r["q_average_w"] for r in recs]}
        for key in ("q_average_w", "mean_power_w", "abs_power_per_joint_w", "cost_of_transport"):
            row[key] = mean_ci([r[key] for r in recs])
        row["hand_q_average_w"] = hand["mean_power_w"] / n
        row["hand_cost_of_transport"] = hand["cost_of_transport"]
        row["opt_q_average_w"] = opt["mean_power_w"] / n if opt else math.nan
        row["opt_cost_of_transport"] = opt["cost_of_transport"] if opt else math.nan
        rows.append(row)
    return rows


def joint_figure(rows: list[dict], path: Path):
    n = [r["num_joints"] for r in rows]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    for ax, key, label in (
        (axes[0], "q_average_w", "signed power per joint, q_average (W)"),
        (axes[1], "cost_of_transport", "cost of transport"),
    ):
        mean = [r[key]["mean"] for r in rows]
        half = [r[key]["half_width"] for r in rows]
        ax.errorbar(
            n, mean, yerr=half, color="tab:red", marker="o", capsize=3, label="PPO (95% CI)"
        )
        ax.plot(n, [r[f"hand_{key}"] for r in rows], "s--", color="tab:blue", label="hand-tuned")
        ax.plot(n, [r[f"opt_{key}"] for r in rows], "^:", color="tab:green", label="optimized")
        ax.set_xlabel("joints")
        ax.set_ylabel(label)
        ax.legend()
    fig.tight_layout()
    save_figure(fig, path)


def joint_claim(rows: list[dict]) -> str:
    """The claims-table row for "10 joints is the most efficient" (lowest q_average).

    Picking the lowest of 14 means and testing it alone against 10 would overstate the evidence,
    so every other count is tested against 10 (Welch) with Holm's correction for that family, and
    the linear trend of q_average in the joint count over every run is tested beside it.
    """
    claim = "| 10 joints is the most efficient | Fig. 8 |"
    if not rows:
        return (
            f"{claim} not run yet | – | the 5-18 joint PPO sweep has no finished run yet; the "
            "optimized serpenoid per joint count is in [`serpenoid/optimized/`]"
            "(serpenoid/optimized) |"
        )
    best = min(rows, key=lambda r: r["q_average_w"]["mean"])
    counts = ", ".join(str(r["num_joints"]) for r in rows)
    ours = (
        f"lowest PPO q_average at {best['num_joints']} joints "
        f"({fmt_ci(best['q_average_w'], 3)} W), of {counts} joints"
    )
    ten = next((r for r in rows if r["num_joints"] == 10), None)
    if ten is None or min(r["seeds"] for r in rows) < 2:
        return f"{claim} {ours} | {FEW} | significance at 0.05 over seeds |"
    others = [r for r in rows if r is not ten]
    adjusted = holm([welch_p(r["q_values"], ten["q_values"]) for r in others])
    lower = [
        (p, r)
        for p, r in zip(adjusted, others, strict=True)
        if r["q_average_w"]["mean"] < ten["q_average_w"]["mean"]
    ]
    trend = linear_trend(
        [r["num_joints"] for r in rows for _ in r["q_values"]],
        [q for r in rows for q in r["q_values"]],
    )
    ours += (
        f"; q_average changes by {trend['slope']:+.3f} [{trend['low']:+.3f}, "
        f"{trend['high']:+.3f}] W per added joint (linear trend over {trend['n']} runs, "
        f"p = {trend['p']:.1g})"
    )
    note = f"{len(lower)} of {len(others)} other counts have a lower mean than 10"
    if lower:
        p, r = min(lower, key=lambda pr: pr[0])
        note += (
            f"; the strongest, {r['num_joints']} joints, has Holm-adjusted Welch p = {p:.2f} "
            f"against 10 ({len(others)} tests)"
        )
    if best is ten:
        verdict = "yes"
    else:  # another count is lower on average: more than noise, pairwise or as a trend?
        verdict = "no" if min(p for p, _ in lower) < 0.05 or trend["p"] < 0.05 else "not shown"
    note += (
        "; the verdict is no if a count beats 10 after the correction or a significant linear "
        "trend puts the lowest power at an end of the range; significance at 0.05 over seeds"
    )
    return f"{claim} {ours} | {verdict} | {note} |"


def joint_section(rows: list[dict]) -> list[str]:
    if not rows:
        return []
    best_q = min(rows, key=lambda r: r["q_average_w"]["mean"])
    best_cot = min(rows, key=lambda r: r["cost_of_transport"]["mean"])
    lines = [
        f"## Joint count, {rows[0]['num_joints']} to {rows[-1]['num_joints']} (PPO against both "
        "baselines)",
        "",
        "| joints | PPO seeds | PPO q_average (W) | PPO total q (W) | PPO abs. power per joint "
        "(W) | PPO cost of transport | hand-tuned q_average | hand-tuned CoT | optimized "
        "q_average | optimized CoT |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['num_joints']} | {r['seeds']} | {fmt_ci(r['q_average_w'], 3)} | "
            f"{fmt_ci(r['mean_power_w'])} | {fmt_ci(r['abs_power_per_joint_w'], 3)} | "
            f"{fmt_ci(r['cost_of_transport'], 3)} | "
            f"{r['hand_q_average_w']:.3f} | {r['hand_cost_of_transport']:.3f} | "
            f"{r['opt_q_average_w']:.3f} | {r['opt_cost_of_transport']:.3f} |"
        )
    lines += [
        "",
        f"PPO's lowest mean q_average is at {best_q['num_joints']} joints, its lowest cost of "
        f"transport at {best_cot['num_joints']} joints. Per-run values: "
        "[`report/joint_runs.csv`](report/joint_runs.csv).",
        "",
        "![power per joint against joint count](report/joints.png)",
        "",
    ]
    return lines


def mode_figure(stats: dict, path: Path):
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.5))
    names = list(stats)
    for ax, key in zip(axes, ("speed_mps", "cost_of_transport"), strict=True):
        mean = [stats[m][key]["mean"] for m in names]
        half = [np.nan_to_num(stats[m][key]["half_width"]) for m in names]
        ax.bar(names, mean, yerr=half, capsize=4, color="tab:red", alpha=0.7)
        ax.set_xlabel("action mode")
        ax.set_ylabel(METRICS[key])
    fig.suptitle("PPO per action mode, mean and 95% CI over seeds")
    fig.tight_layout()
    save_figure(fig, path)


def mode_section(stats: dict, records: dict) -> list[str]:
    """PPO in each action mode on the paper's body: speed and cost of transport with CIs, and
    Welch's p against omega, the paper's mode."""
    if len(stats) < 2 or MODES["paper"] not in records:
        return []
    omega = records[MODES["paper"]]
    lines = [
        "## Action modes (PPO on the paper's body)",
        "",
        "`omega` is the paper's mode (the agent picks the frequency; A and phi fixed), "
        "`serpenoid` lets the agent pick (A, omega, phi) every step, `joints` every joint's "
        "target angle. Same budget, network and hyperparameters for all three.",
        "",
        "| action mode | seeds | reach rate | time to target (s) | speed (m/s) | absolute "
        "power (W) | cost of transport | CoT against omega, Welch p |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for mode, st in stats.items():
        rr = st["reach_rate"]
        p = welch_p(*(pooled(rs, "cost_of_transport") for rs in (records[mode], omega)))
        lines.append(
            f"| {mode} | {rr['n']} | {rr['mean']:.0%} [{rr['low']:.0%}, {rr['high']:.0%}] | "
            f"{fmt_ci(st['time_to_target_s'])} | {fmt_ci(st['speed_mps'], 3)} | "
            f"{fmt_ci(st['mean_abs_power_w'])} | {fmt_ci(st['cost_of_transport'], 3)} | "
            + ("–" if mode == MODES["paper"] or math.isnan(p) else f"{p:.2g}")
            + " |"
        )

    def mean(mode: str, key: str, missing: float) -> float:  # a mode that never reached: NaN
        value = stats[mode][key]["mean"]
        return missing if math.isnan(value) else value

    cheapest = min(stats, key=lambda m: mean(m, "cost_of_transport", math.inf))
    fastest = max(stats, key=lambda m: mean(m, "speed_mps", -math.inf))
    lines += [
        "",
        f"Lowest mean cost of transport: `{cheapest}`; highest mean speed: `{fastest}`. "
        "Reward curves per mode: [`report/action_mode_curves.png`](report/action_mode_curves.png);"
        " per-run values: [`report/action_mode_runs.csv`](report/action_mode_runs.csv).",
        "",
        "![speed and cost of transport per action mode](report/action_modes.png)",
        "",
    ]
    return lines


# -- the report -------------------------------------------------------------------------------
def claims(stats: dict, hand: dict, records: dict) -> list[tuple[str, str, str, str, str]]:
    """(claim, paper, ours, reproduced, note) rows, each decided from the data."""
    ppo, trpo = stats.get("PPO"), stats.get("TRPO")
    rows = []
    paper_speedup = PAPER["PPO"]["speed_mps"] / PAPER["serpenoid"]["speed_mps"] - 1
    paper_time = PAPER["serpenoid"]["time_to_target_s"] / PAPER["PPO"]["time_to_target_s"] - 1
    if ppo and ppo["speed_mps"]["n"]:
        ours = ppo["speed_mps"]["mean"] / hand["speed_mps"] - 1
        low = ppo["speed_mps"]["low"] / hand["speed_mps"] - 1
        rows.append(
            (
                "PPO is 7.5% faster than the equation controller",
                f"7.5%; but its own 0.35 vs 0.30 m/s is {paper_speedup:+.1%}, and 28.2 vs 33 s "
                f"is {paper_time:+.1%}",
                f"{ours:+.0%} (95% CI lower end {low:+.0%})",
                FEW if math.isnan(low) else "faster: yes; 7.5%: no" if low > 0 else "no",
                "the paper's three numbers disagree with each other; ours is far faster still",
            )
        )
    if ppo:
        ratio = ppo["mean_power_w"]["mean"] / hand["mean_power_w"] - 1
        abs_ratio = ppo["mean_abs_power_w"]["mean"] / hand["mean_abs_power_w"] - 1
        rows.append(
            (
                "PPO uses 38% less energy (signed power per joint)",
                "-38% (0.152 vs 0.247 W)",
                f"signed {ratio:+.0%}, absolute {abs_ratio:+.0%}",
                FEW
                if math.isnan(ppo["mean_power_w"]["high"])
                else "yes"
                if ppo["mean_power_w"]["high"] < hand["mean_power_w"] * 0.62
                else "no",
                "the paper's reward has no energy term; the agent buys speed with frequency",
            )
        )
    if ppo and trpo:
        t_p, t_t = ppo["time_to_target_s"], trpo["time_to_target_s"]
        w_p, w_t = ppo["mean_abs_power_w"], trpo["mean_abs_power_w"]
        p_time = welch_p(*(pooled(records[a], "time_to_target_s") for a in ("TRPO", "PPO")))
        p_pow = welch_p(*(pooled(records[a], "mean_abs_power_w") for a in ("TRPO", "PPO")))
        sooner = t_t["mean"] < t_p["mean"] and p_time < 0.05
        more = w_t["mean"] > w_p["mean"] and p_pow < 0.05
        rows.append(
            (
                "TRPO arrives sooner but uses more power than PPO",
                "26 s at 0.201 W vs 28.2 s at 0.152 W",
                f"TRPO {t_t['mean']:.1f} s at {w_t['mean']:.1f} W vs PPO {t_p['mean']:.1f} s at "
                f"{w_p['mean']:.1f} W (Welch p = {p_time:.2f} for time, {p_pow:.2f} for power)",
                FEW
                if math.isnan(p_time) or math.isnan(p_pow)
                else "yes"
                if sooner and more
                else "no"
                if not (t_t["mean"] < t_p["mean"])
                else "not shown",
                "significance at 0.05 over seeds",
            )
        )
        sd_p, sd_t = ppo["time_to_target_s"]["std"], trpo["time_to_target_s"]["std"]
        r_p, r_t = ppo["reach_rate"]["mean"], trpo["reach_rate"]["mean"]
        times = [pooled(records[a], "time_to_target_s") for a in ("PPO", "TRPO")]
        p = spread_p(*times)
        if math.isnan(p):
            verdict = FEW
        elif p < 0.05:
            verdict = "yes" if sd_p < sd_t and r_p >= r_t else "no"
        else:
            verdict = "not shown"
        rows.append(
            (
                "PPO is more consistent than TRPO",
                "stated, no numbers",
                f"std of time to target over seeds: PPO {sd_p:.2f} s, TRPO {sd_t:.2f} s "
                f"(Brown-Forsythe p = {p:.2g}); reach rate PPO {r_p:.0%}, TRPO {r_t:.0%}",
                verdict,
                "spread of the final deterministic episode across seeds; significance at 0.05",
            )
        )
    return rows


def convergence(runs: list[Path], frames: int = 100_000) -> dict:
    """Mean training return over seeds in the last 20% of training and the 20% before it."""
    late, before = [], []
    for d in runs:
        rows = read_scalar(d, "train/episode_return")
        late.append(rows[rows[:, 0] > 0.8 * frames, 1].mean())
        before.append(rows[(rows[:, 0] > 0.6 * frames) & (rows[:, 0] <= 0.8 * frames), 1].mean())
    diff = mean_ci(np.array(late) - np.array(before))
    return diff


def render(stats, records, hand, opt, opt_fast, runs, joints, modes, compute, args) -> str:
    lines = [
        "# Report: the paper's experiments, re-tested",
        "",
        "Made by `python recipes/report.py` from the run directories of the seed study, the "
        "joint-count sweep and the action-mode sweep; every number below is computed there. "
        "The runs come from:",
        "",
        "```bash",
        f"python recipes/sweep.py --out {args.sweep.as_posix()} --recipes ppo_snake trpo_snake "
        "--seeds 0-9",
        "python recipes/optimize_serpenoid.py --joints 5-18",
        f"python recipes/sweep.py --out {args.joints_sweep.as_posix()} --joints 5-16,18 "
        "--seeds 0-2",
        f"python recipes/sweep.py --out {args.modes_sweep.as_posix()} --presets paper_serpenoid "
        "paper_joints --seeds 0-2",
        "```",
        "",
        f"Optimized serpenoid for {', '.join(map(str, optimized_gait_counts()))} joints; "
        f"joint-count sweep: {sum(r['seeds'] for r in joints)} finished runs over "
        f"{len(joints)} joint counts (the 17-joint point is the seed study's PPO runs, the "
        "same setting); action modes: "
        + ", ".join(f"{m} {len(modes[1].get(m, []))}" for m in MODES.values())
        + " finished runs.",
        "",
        "Each run is the recipe's default (the paper's setting: 17 joints, omega mode, 100k "
        "frames, batches of 2000) with one env worker (`env.num_workers=1`, the sweep's "
        "default, two runs at a time on 2 cores). Its result is one deterministic episode from "
        "the paper's fixed starting pose after training. CIs are 95% Student-t intervals over "
        "seeds (Wilson intervals for the reach rate).",
        "",
        f"Finished runs: PPO {len(runs['PPO'])}, TRPO {len(runs['TRPO'])} (of 10 each"
        + (
            ""
            if min(map(len, runs.values())) >= 10
            else "; a re-run of the sweep finishes the rest"
        )
        + "). Time to target and cost of transport are averaged over the runs that reached the "
        "target; a run that missed it counts in the reach rate.",
        "",
        "## Final metrics, mean [95% CI] over seeds",
        "",
        "| gait | seeds | reach rate | " + " | ".join(METRICS.values()) + " |",
        "|---|---|---|" + "---|" * len(METRICS),
    ]
    for algo, s in stats.items():
        rr = s["reach_rate"]
        lines.append(
            f"| {algo} | {rr['n']} | {rr['mean']:.0%} [{rr['low']:.0%}, {rr['high']:.0%}] | "
            + " | ".join(fmt_ci(s[k], 3 if k == "cost_of_transport" else 2) for k in METRICS)
            + " |"
        )
    for name, g in (
        ("hand-tuned serpenoid", hand),
        ("optimized serpenoid, efficient", opt),
        ("optimized serpenoid, fastest", opt_fast),
    ):
        lines.append(
            f"| {name} | – | {'100%' if g['reached'] else '0%'} | "
            + " | ".join(f"{g[k]:.{3 if k == 'cost_of_transport' else 2}f}" for k in METRICS)
            + " |"
        )
    for algo in ("PPO", "TRPO", "serpenoid"):
        p = PAPER[algo]
        lines.append(
            f"| paper: {algo} | – | – | "
            + " | ".join(str(p[k]) if k in p else "–" for k in METRICS)
            + " |"
        )
    lines += [
        "",
        "Per-run values: [`report/final_metrics.csv`](report/final_metrics.csv); the table "
        "above as data: [`report/final_metrics_ci.csv`](report/final_metrics_ci.csv).",
        "",
        "## Claims",
        "",
        "| claim | paper | ours (95% CI) | reproduced | note |",
        "|---|---|---|---|---|",
    ]
    lines += ["| " + " | ".join(row) + " |" for row in claims(stats, hand, records)]
    for algo in ("PPO", "TRPO"):
        if len(runs[algo]) >= 2:
            d = convergence(runs[algo])
            verdict = "yes" if d["low"] <= 0 <= d["high"] or d["high"] < 0 else "no"
            lines.append(
                f"| {algo} converges after 100k steps | stated (Figs. 6-7) | training return, "
                f"last 20k frames minus the 20k before: {fmt_ci(d, 1)} | {verdict} | "
                "converged means no significant rise at the end |"
            )
    lines.append(joint_claim(joints))
    lines += ["", *joint_section(joints), *mode_section(*modes)]
    lines += ["## The gap to the optimized baseline", ""]
    ppo = stats.get("PPO")
    if ppo:
        weight = SnakeEnv.from_preset("paper").total_mass * GRAVITY  # CoT * m g = J per metre
        e_ppo, e_opt = ppo["cost_of_transport"]["mean"] * weight, opt["energy_per_m_j"]
        e_hand = hand["cost_of_transport"] * weight
        t_ppo, t_fast = ppo["time_to_target_s"]["mean"], opt_fast["time_to_target_s"]
        lines += [
            f"The efficient optimized serpenoid (A = {opt['amplitude']:.3f}, omega = "
            f"{opt['omega']:.3f} rad/s, phi = {opt['phase_offset']:.3f}) reaches the target in "
            f"{opt['time_to_target_s']:.1f} s on {e_opt:.1f} J of absolute work per metre, "
            f"against {e_hand:.1f} J/m for the hand-tuned one and {e_ppo:.1f} J/m for PPO "
            f"(mean cost of transport times m g): PPO spends {e_ppo / e_opt:.1f}x the "
            "optimized baseline's energy per metre. The fastest optimized serpenoid (A = "
            f"{opt_fast['amplitude']:.3f}, omega = {opt_fast['omega']:.3f}, phi = "
            f"{opt_fast['phase_offset']:.3f}) arrives in {t_fast:.1f} s, "
            + (
                f"{t_ppo - t_fast:.1f} s sooner than PPO's mean of {t_ppo:.1f} s: a constant "
                "gait beats the learned one on time as well."
                if t_fast < t_ppo
                else f"{t_fast - t_ppo:.1f} s later than PPO's mean of {t_ppo:.1f} s."
            ),
            "",
        ]
        if opt["trial"] < GRID_POINTS:
            lines += [
                f"The efficient gait is grid point {opt['trial']} of the search: none of the "
                "TPE trials after the grid beat it, so a larger search "
                "(`--trials`, wider bounds) may find a cheaper gait still; the gap above is a "
                "lower bound on PPO's excess.",
                "",
            ]
    lines += [
        "## Energy metrics",
        "",
        "- **Signed power** (the paper's Eq. 6-7): `q_k = 1/T ∫ tau_k phidot_k dt`, summed over "
        "joints. Braking work counts as negative, as if every motor regenerated perfectly, so "
        "a gait can look cheap by braking a lot.",
        "- **Absolute power**: `1/T ∫ sum_k |tau_k phidot_k| dt`, the work a motor without "
        "regeneration must supply. This is the honest basis for efficiency.",
        "- **Cost of transport**: absolute work / (m g d), dimensionless, comparable across "
        "speeds and body sizes. A faster gait may draw more power yet spend less energy per "
        "metre; cost of transport is the measure that settles it.",
        "",
        "## Figures",
        "",
        "![reward curves](report/reward_curves.png)",
        "",
    ]
    for algo in ("ppo", "trpo"):
        if (args.out / f"trajectories_{algo}.png").is_file():
            lines += [f"![{algo} joint angles](report/trajectories_{algo}.png)", ""]
    total = sum(r["wall_s"] for r in compute)
    train = sum(r["train_s"] for r in compute)
    lines += [
        "## Compute",
        "",
        f"{len(compute)} runs of 100k frames: {total / 3600:.2f} h of "
        f"run wall-clock in all ({train / 3600:.2f} h in the training loops), two runs at a time "
        "on the 2 cores of this machine, so about half that in elapsed time.",
        "",
    ]
    return "\n".join(lines) + "\n"


def trajectories(run_dir: Path, out: Path, name: str):
    """recipes/evaluate.py on a run's final checkpoint: joint angles against the serpenoid."""
    with tempfile.TemporaryDirectory() as tmp:
        subprocess.run(
            [
                sys.executable,
                str(ROOT / "recipes" / "evaluate.py"),
                str(run_dir / "last.pt"),
                "--out",
                tmp,
                "--no-gif",
            ],
            check=True,
            cwd=ROOT,
            stdout=subprocess.DEVNULL,
        )
        shutil.move(Path(tmp) / "trajectories.png", out / f"trajectories_{name}.png")


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sweep", type=Path, default=Path("artifacts/sweeps/paper_seeds"))
    parser.add_argument("--joints-sweep", type=Path, default=Path("artifacts/sweeps/joints"))
    parser.add_argument("--modes-sweep", type=Path, default=Path("artifacts/sweeps/action_modes"))
    parser.add_argument("--out", type=Path, default=Path("artifacts/report"))
    parser.add_argument("--report", type=Path, default=Path("artifacts/REPORT.md"))
    parser.add_argument("--no-trajectories", action="store_true", help="skip the evaluations")
    args = parser.parse_args()
    runs = finished_runs(args.sweep)
    if not any(runs.values()):
        parser.exit(2, f"error: no finished runs under {args.sweep}\n")
    args.out.mkdir(parents=True, exist_ok=True)
    records = {algo: [run_record(d) for d in dirs] for algo, dirs in runs.items()}
    write_csv_atomic(
        [{"algo": a, **r} for a, rs in records.items() for r in rs], args.out / "final_metrics.csv"
    )
    stats = {a: summarize_algo(rs) for a, rs in records.items() if rs}
    write_csv_atomic(
        [{"algo": a, "metric": k, **v} for a, s in stats.items() for k, v in s.items()],
        args.out / "final_metrics_ci.csv",
    )
    reward_curves(runs, args.out / "reward_curves.png")
    if not args.no_trajectories:
        for algo, dirs in runs.items():
            if dirs:
                trajectories(dirs[0], args.out, algo.lower())
    hand = hand_tuned()
    opt, fast = optimized_gait(17, "efficient"), optimized_gait(17, "fastest")
    by_count = joint_sweep(args.joints_sweep, runs["PPO"])
    joints = joint_rows(by_count)
    if joints:
        joint_figure(joints, args.out / "joints.png")
        write_csv_atomic(
            [r for recs in by_count.values() for r in recs], args.out / "joint_runs.csv"
        )
    by_mode = {m: dirs for m, dirs in mode_runs(args.modes_sweep, runs["PPO"]).items() if dirs}
    mode_records = {m: [run_record(d) for d in dirs] for m, dirs in by_mode.items()}
    mode_stats = {m: summarize_algo(rs) for m, rs in mode_records.items()}
    if len(mode_stats) > 1:
        mode_figure(mode_stats, args.out / "action_modes.png")
        rows = [{"action_mode": m, **r} for m, rs in mode_records.items() for r in rs]
        write_csv_atomic(rows, args.out / "action_mode_runs.csv")
        reward_curves(by_mode, args.out / "action_mode_curves.png")
    every_run = [
        r for rs in (*records.values(), *by_count.values(), *mode_records.values()) for r in rs
    ]
    compute = list({r["run"]: r for r in every_run}.values())
    modes = (mode_stats, mode_records)
    text = render(stats, records, hand, opt, fast, runs, joints, modes, compute, args)
    write_text_atomic(text, args.report)
    print(f"wrote {args.report} and {args.out}/")


if __name__ == "__main__":
    main()

"""The studies' runs as records: what the report pools and tests.

A run is a sweep's run directory (``status.json`` ok, a valid ``eval.json`` and ``last.pt``).
Its record is its final policy's mean over the perturbed starts (`snake_trl.studies.scores`), what
it was trained on (label, seed, joints, action mode) and what it cost (every attempt's seconds).
Intervals are then over seeds: one value per seed, each a mean over the same starts.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from snake_trl.infra.rundir import finished_run, read_eval, read_scalar
from snake_trl.infra.sweep import read_status
from snake_trl.sim.keys import GAIT_METRICS
from snake_trl.studies.scores import mean_over_starts, run_scores
from snake_trl.studies.stats import mean_ci, proportion_ci

RETURN = "train/episode_return"
LATE = 0.2
"""The last fifth of training is "late": the convergence and approach claims read it."""


def seed_of(run: Path) -> int:
    return int(Path(run).name.rsplit("__s", 1)[1])


def finished_runs(sweep: Path) -> list[Path]:
    """The finished runs under a sweep directory (status ok, evaluation and checkpoint), in
    seed order then name."""
    runs = []
    for d in Path(sweep).glob("*__s*"):
        status = read_status(d)
        if status and status["status"] == "ok" and finished_run(d):
            runs.append(d)
    return sorted(runs, key=lambda d: (seed_of(d), d.name))


def run_record(run: Path, cache: Path, starts: int) -> dict:
    """One run: its means over `starts` perturbed starts and its training facts."""
    from snake_trl.train.checkpoints import load_checkpoint, run_label

    checkpoint = load_checkpoint(run / "last.pt")
    env, status = checkpoint["env_kwargs"], read_status(run)
    means = mean_over_starts(run_scores(run, cache, starts)["episodes"])
    n = int(env.get("num_joints", 17))
    attempts = status.get("attempts") or [{"seconds": status["seconds"]}]
    record = {
        "run": run.name,
        "label": run_label(checkpoint),
        "seed": seed_of(run),
        "num_joints": n,
        "action_mode": env.get("action_mode", "omega"),
        "frames": read_eval(run)["frames"],
        "starts": means["starts"],
        "reach_rate": means["reach_rate"],
        **{k: means[k] for k in GAIT_METRICS},
        "q_average_w": means["mean_power_w"] / n,  # the paper's Eq. 7
        "abs_power_per_joint_w": means["mean_abs_power_w"] / n,
        "attempts": len(attempts),
        "compute_s": float(sum(a["seconds"] for a in attempts)),
        "train_s": float(
            sum(read_scalar(run, f"charts/{k}")[:, 1].sum() for k in ("collect_s", "update_s"))
        ),
    }
    if "action_early" in means:
        record["action_early"], record["action_late"] = means["action_early"], means["action_late"]
    return record


def summarize(records: list[dict], keys=tuple(GAIT_METRICS)) -> dict:
    """Mean and 95% interval over seeds of each key, and the share of seeds that reached the
    target from every start (Wilson interval)."""
    everywhere = sum(r["reach_rate"] == 1.0 for r in records)
    out = {"reach_rate": proportion_ci(everywhere, len(records)), "seeds": len(records)}
    out.update({k: mean_ci([r[k] for r in records]) for k in keys})
    return out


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
    from snake_trl.studies.plots import binned

    rows = read_scalar(run, RETURN)
    return binned(rows, np.linspace(0, rows[:, 0].max(), bins + 1))


def return_drops(run: Path, bins: int = 20) -> float:
    """How much the training return falls back during training: the mean over consecutive
    frame bins of ``max(0, previous - next)`` of the binned return ("TRPO can get results worse
    than the previous episode"); 0 for a curve that never falls."""
    curve = binned_return(run, bins)
    curve = curve[np.isfinite(curve)]
    return float(np.maximum(0.0, -np.diff(curve)).mean()) if len(curve) > 1 else math.nan


def return_range(runs: list[Path], bins: int = 20) -> float:
    """The span of the mean binned training return over runs: the scale a convergence margin
    is a fraction of."""
    curves = np.stack([binned_return(run, bins) for run in runs])
    mean = np.nanmean(curves[:, np.isfinite(curves).any(axis=0)], axis=0)  # bins some run fills
    return float(mean.max() - mean.min())


def baseline_episodes(folder: Path, starts: int) -> dict[tuple[str, int], list[dict]]:
    """``recipes/baselines.py``'s gaits played from `starts` starts (at the report's reset
    noise): {(kind, joints): [gait dict with its episodes]}, each kind's gaits by omega. Files of
    another start count or noise are left out; two hand-tuned gaits for one body (a pick that
    changed) are an error naming them."""
    from snake_trl.sim.metrics import RESET_NOISE

    out: dict[tuple[str, int], list[dict]] = {}
    for path in sorted(Path(folder).glob("*.json")):
        data = json.loads(path.read_text())
        if data["starts"] == starts and data["reset_noise"] == RESET_NOISE:
            data["file"] = path.name
            out.setdefault((data["kind"], data["num_joints"]), []).append(data)
    for (kind, n), gaits in out.items():
        gaits.sort(key=lambda g: g["omega"])
        if kind == "hand" and len(gaits) > 1:
            names = ", ".join(g["file"] for g in gaits)
            raise ValueError(
                f"{folder} holds {len(gaits)} hand-tuned gaits for {n} joints ({names}); "
                "accepted: one (remove the files of the earlier pick)"
            )
    return out

"""Gaits compared at matched speed over the same starts, with paired-bootstrap intervals.

A seed's value is its mean over the starts. A ratio to a frontier sets a seed's cost of
transport against the frontier's, interpolated at the seed's own speed between the frontier's
gaits as scored over the same starts; a seed just outside the frontier's speeds, within the 3%
its points were searched to, is set against the end point (and counted).

Intervals are a paired bootstrap (`compare`): each replicate draws the seeds and the starts
with replacement, the same starts for the learned gaits and for the references, and recomputes
every mean and every frontier point. So an interval carries the spread over seeds, over starts
and the references' own sampling error. Each end is widened to the Student-t interval over the
seeds where that is wider, since a bootstrap over 3 to 5 seeds understates their spread.
"""

from __future__ import annotations

import math

import numpy as np

from snake_trl.sim.keys import GAIT_METRICS
from snake_trl.sim.metrics import SPEED_TOLERANCE  # a seed this near a frontier's end takes it
from snake_trl.studies.scores import metric_array
from snake_trl.studies.stats import mean_ci

BOOTSTRAP = 2000


def _mean(values: np.ndarray, axis: int = -1) -> np.ndarray:
    """Means over starts that ignore NaNs (a miss has no time); all-NaN gives NaN."""
    with np.errstate(invalid="ignore"):
        count = np.isfinite(values).sum(axis)
        total = np.where(np.isfinite(values), values, 0.0).sum(axis)
        return np.where(count > 0, total / np.maximum(count, 1), np.nan)


def _interp(
    speed: np.ndarray, front_speed: np.ndarray, front_cot: np.ndarray, tolerance: float
) -> tuple[np.ndarray, np.ndarray]:
    """Each row's frontier CoT at `speed` (..., seeds), linear between the points sorted by
    speed; a speed outside them but within `tolerance` (relative) of the nearest end takes
    that end's CoT, the tolerance a frontier point was searched with; NaN beyond. Also returns
    where the end was taken. `front_*` are (..., points)."""
    out, ends = np.full(speed.shape, np.nan), np.zeros(speed.shape, dtype=bool)
    for index in np.ndindex(speed.shape[:-1]):
        order = np.argsort(front_speed[index])
        xs, ys = front_speed[index][order], front_cot[index][order]
        v = speed[index]
        inside = (v >= xs[0]) & (v <= xs[-1])
        near = ~inside & (np.abs(v / np.where(v < xs[0], xs[0], xs[-1]) - 1) <= tolerance)
        out[index] = np.where(inside | near, np.interp(v, xs, ys), np.nan)
        ends[index] = near
    return out, ends


def compare(
    learned: list[list[dict]],
    hand: list[dict] | None,
    fronts: dict[str, list[list[dict]]],
    replicates: int = BOOTSTRAP,
    seed: int = 0,
    tolerance: float = SPEED_TOLERANCE,
    search_error: dict[str, float | None] | None = None,
) -> dict:
    """A configuration's seeds (`learned`: per seed, its episodes over the starts) against the
    hand-tuned gait's episodes over the same starts and each frontier of `fronts` (per gait, its
    episodes over the same starts): the mean over seeds of each metric, the time and power
    ratios to the hand-tuned gait, and the CoT ratio to each frontier at each seed's speed, each
    with its paired-bootstrap 95% interval (``mean``, ``low``, ``high``), ``outside``, the
    seeds whose speed lies outside that frontier's (beyond `tolerance`), and ``at_end``, those
    set against an end point within `tolerance` of their speed. Without `hand` there are no
    ratios to it. `search_error` gives a frontier's relative optimisation error (its search's
    restarts' spread): its true optimum may be that much lower, so the ratio's upper end is
    divided by ``1 - error`` (kept as ``search_error``; None: not measured, no widening)."""
    starts = len(learned[0])
    if any(len(e) != starts for e in [*learned, *([hand] if hand else [])]) or any(
        len(e) != starts for f in fronts.values() for e in f
    ):
        raise ValueError("every gait must be scored over the same starts")
    rng = np.random.default_rng(seed)
    seeds = len(learned)
    seed_draws = np.vstack([np.arange(seeds), rng.integers(0, seeds, (replicates, seeds))])
    start_draws = np.vstack([np.arange(starts), rng.integers(0, starts, (replicates, starts))])

    def per_start(episodes, key):  # (..., starts) -> (replicates + 1, ..., starts) resampled
        values = np.array([metric_array(e, key) for e in episodes])
        return values[:, start_draws].swapaxes(0, 1)

    def seed_mean(key):  # (replicates + 1, seeds): each seed's mean over the drawn starts
        return _mean(per_start(learned, key))

    out = {"seeds": seeds, "starts": starts}
    rows = np.arange(replicates + 1)[:, None]
    means = {key: seed_mean(key) for key in (*GAIT_METRICS, "reached")}
    # a start that went backwards has an infinite CoT, and so has its seed (as `frontier_ratios`
    # and `summarize_starts` say): the mean over its other starts would flatter it
    backwards = np.isinf(per_start(learned, "cost_of_transport")).any(-1)
    means["cost_of_transport"] = np.where(backwards, np.inf, means["cost_of_transport"])
    for key, values in means.items():
        out[key] = interval(_mean(values[rows, seed_draws]), values[0])
    if hand:
        hand_mean = {k: _mean(per_start([hand], k))[:, 0] for k in GAIT_METRICS}
        for name, key in (("time_ratio", "time_to_target_s"), ("power_ratio", "mean_abs_power_w")):
            drawn = _mean(means[key][rows, seed_draws]) / hand_mean[key]
            out[name] = interval(drawn, means[key][0] / hand_mean[key][0])
        out["hand"] = {k: float(v[0]) for k, v in hand_mean.items()}
    for name, front in fronts.items():
        front_speed = _mean(per_start(front, "speed_mps"))
        front_cot = _mean(per_start(front, "cost_of_transport"))
        reference, ends = _interp(means["speed_mps"], front_speed, front_cot, tolerance)
        ratio = means["cost_of_transport"] / reference
        drawn = ratio[rows, seed_draws]
        error = (search_error or {}).get(name)
        bounds = interval(_mean(drawn), ratio[0])
        if error is not None:
            bounds["high"] /= 1.0 - error
        out[f"cot_ratio_{name}"] = {
            **bounds,
            "search_error": error,
            "outside": int(np.isnan(ratio[0]).sum()),
            "at_end": int(ends[0].sum()),
            "per_seed": [float(v) for v in ratio[0]],
        }
    return out


def front_ratio(items: list[dict], front: list[dict]) -> dict | None:
    """The cost of transport of `items` over the frontier's at the same speed, with `compare`'s
    paired-bootstrap interval, which carries the frontier's own sampling error: `items` are a
    learned gait's seed records (each with its ``episodes``) or an equation gait's episodes
    (one gait, its starts), `front` the frontier's points, each with its ``episodes`` over the
    same starts. None when either lacks its episodes or the starts differ (the caller falls
    back to the interval over seeds alone)."""
    if not items or not front:
        return None
    if all("episodes" in r for r in items):  # seed records
        learned = [r["episodes"] for r in items]
    elif all("reached" in e for e in items):  # one gait's episodes
        learned = [items]
    else:
        return None
    episodes = [p.get("episodes") for p in front]
    if any(e is None for e in episodes):
        return None
    if any(len(e) != len(learned[0]) for e in [*learned, *episodes]):
        return None
    return compare(learned, None, {"front": episodes})["cot_ratio_front"]


def interval(values: np.ndarray, per_seed: np.ndarray | None = None) -> dict:
    """The first value (the data's own) and the 2.5 and 97.5 percentiles of the replicates,
    widened to the Student-t interval over the seeds' own values (`per_seed`) where that is
    wider: with few seeds a bootstrap understates the spread between them (it draws only the
    seeds there are), while the t-interval treats the references as exact, so the report
    takes whichever is wider at each end."""
    rest = values[1:][np.isfinite(values[1:])]
    low, high = np.percentile(rest, [2.5, 97.5]) if len(rest) else (math.nan, math.nan)
    if per_seed is not None:
        t = mean_ci(per_seed)
        if math.isfinite(t["low"]):
            low, high = min(low, t["low"]), max(high, t["high"])
    return {"mean": float(values[0]), "low": float(low), "high": float(high)}

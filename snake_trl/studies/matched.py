"""Learned gaits against the equation gaits at matched speed, chosen on one set of starts and
claimed on another.

Every gait, learned or equation, is played from the same perturbed starts (start ``k`` is the
first reset of ``SnakeEnv(seed=k, reset_noise=0.05)``): the selection starts
(`SELECTION_STARTS`, on which configurations and seeds are chosen) and the held-out starts
(`HELD_OUT_STARTS`, which no choice saw and on which every claim rests). A seed's value is its
mean over the starts. A ratio to a frontier sets a seed's cost of transport against the
frontier's, interpolated at the seed's own speed between the frontier's gaits as scored over the
same starts; a seed just outside the frontier's speeds, within the 3% its points were searched
to, is set against the end point (and counted).

Intervals are a paired bootstrap (`compare`): each replicate draws the seeds and the starts
with replacement, the same starts for the learned gaits and for the references, and recomputes
every mean and every frontier point. So an interval carries the spread over seeds, over starts
and the references' own sampling error. Each end is widened to the Student-t interval over the
seeds where that is wider, since a bootstrap over 3 to 5 seeds understates their spread.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from snake_trl.errors import ConfigError
from snake_trl.infra.grid import TRAINING_RECIPES
from snake_trl.infra.pool import process_pool
from snake_trl.infra.rundir import finished_seeds
from snake_trl.sim.keys import GAIT_METRICS, GAIT_PARAMETERS
from snake_trl.sim.metrics import (
    SPEED_TOLERANCE,  # a seed this near a frontier's end takes that end
)
from snake_trl.studies.paper import HEADLINE_POWER, HEADLINE_TIME
from snake_trl.studies.records import (
    baseline_episodes,
    beats,
    gait_stats,
    reference_front,
    seed_intervals,
)
from snake_trl.studies.scores import (
    GAIT_KEYS,
    gait_starts,
    metric_array,
    policy_starts,
)
from snake_trl.studies.stats import fmt_ci, mean_ci
from snake_trl.studies.wave import load_wave_frontier
from snake_trl.train.evolution import EIGHT_GAINS

SELECTION_STARTS = range(20)
HELD_OUT_STARTS = range(1000, 1020)
BOOTSTRAP = 2000
MIN_SEEDS = 5
"""A claim rests on at least 5 seeds; a configuration of fewer is shown but never chosen."""


def configurations(sweeps: Sequence[Path]) -> dict[str, list[Path]]:
    """Finished runs by configuration (``<sweep>/<run name without __s<seed>>``), seed order;
    a `ConfigError` if the seeds of one configuration were trained with different settings."""
    out: dict[str, list[Path]] = {}
    for sweep in sweeps:
        for run in finished_seeds(sweep):
            out.setdefault(f"{Path(sweep).name}/{run.name.rsplit('__s', 1)[0]}", []).append(run)
    for name, runs in out.items():
        settings = {json.dumps(_settings(run), sort_keys=True) for run in runs}
        if len(settings) > 1:
            raise ConfigError(
                f"the seeds of {name} were trained with different settings; "
                "accepted: one configuration per sweep directory and preset"
            )
    return out


def _settings(run: Path) -> dict:
    """A run's config without what may differ between seeds of one configuration: its seed,
    and of a warm start (``init``) the seed's own run, of which the sweep it lies in stays."""
    config = json.loads((run / "config.json").read_text())
    if config.get("recipe") == "es_snake":  # runs made before the policy had a shape
        config.setdefault("feedback", EIGHT_GAINS)
    recipe = run.name.split("__")[0]
    if recipe in TRAINING_RECIPES:  # read by today's schema: a field added since is its default
        import importlib

        from snake_trl.train.parsing import parse_config, to_dict

        schema = importlib.import_module(f"snake_trl.recipes.{recipe}").Config
        base = {k: v for k, v in config.items() if k != "logger"}  # dropped below anyway
        config = to_dict(parse_config(schema, [], base=base))
    if isinstance(config.get("init"), dict) and "checkpoint" in config["init"]:
        config["init"] = str(Path(config["init"]["checkpoint"]).parent.parent)
    return {k: v for k, v in config.items() if k not in ("seed", "resume", "logger")}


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
) -> dict:
    """A configuration's seeds (`learned`: per seed, its episodes over the starts) against the
    hand-tuned gait's episodes over the same starts and each frontier of `fronts` (per gait, its
    episodes over the same starts): the mean over seeds of each metric, the time and power
    ratios to the hand-tuned gait, and the CoT ratio to each frontier at each seed's speed, each
    with its paired-bootstrap 95% interval (``mean``, ``low``, ``high``), ``outside``, the
    seeds whose speed lies outside that frontier's (beyond `tolerance`), and ``at_end``, those
    set against an end point within `tolerance` of their speed. Without `hand` there are no
    ratios to it."""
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
        out[key] = _interval(_mean(values[rows, seed_draws]), values[0])
    if hand:
        hand_mean = {k: _mean(per_start([hand], k))[:, 0] for k in GAIT_METRICS}
        for name, key in (("time_ratio", "time_to_target_s"), ("power_ratio", "mean_abs_power_w")):
            drawn = _mean(means[key][rows, seed_draws]) / hand_mean[key]
            out[name] = _interval(drawn, means[key][0] / hand_mean[key][0])
        out["hand"] = {k: float(v[0]) for k, v in hand_mean.items()}
    for name, front in fronts.items():
        front_speed = _mean(per_start(front, "speed_mps"))
        front_cot = _mean(per_start(front, "cost_of_transport"))
        reference, ends = _interp(means["speed_mps"], front_speed, front_cot, tolerance)
        ratio = means["cost_of_transport"] / reference
        drawn = ratio[rows, seed_draws]
        out[f"cot_ratio_{name}"] = {
            **_interval(_mean(drawn), ratio[0]),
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


def _interval(values: np.ndarray, per_seed: np.ndarray | None = None) -> dict:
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


START_SETS = (SELECTION_STARTS, HELD_OUT_STARTS)


def bracket(front: list[dict], speeds: list[float], margin: float = 0.05) -> list[dict]:
    """The frontier's gaits (sorted by speed) that span `speeds` with `margin` to spare: from the
    last one below the slowest to the first one above the fastest."""
    front = sorted(front, key=lambda p: p["speed_mps"])
    low, high = (1 - margin) * min(speeds), (1 + margin) * max(speeds)
    first = max([i for i, p in enumerate(front) if p["speed_mps"] <= low], default=0)
    last = min([i for i, p in enumerate(front) if p["speed_mps"] >= high], default=len(front) - 1)
    return front[first : last + 1]


def play_gaits(config, tasks: list[tuple[dict, Sequence[int]]], cache, jobs: int = 1):
    """`gait_starts` of each (gait, starts) of `tasks`, `jobs` processes at a time; each is
    cached where `gait_starts` caches it, so another call reads them back."""
    if jobs > 1 and len(tasks) > 1:
        gaits, starts = zip(*tasks, strict=True)
        with process_pool(jobs) as pool:
            configs, caches = [config] * len(tasks), [cache] * len(tasks)
            return list(pool.map(gait_starts, configs, gaits, starts, caches))
    return [gait_starts(config, gait, starts, cache) for gait, starts in tasks]


BASELINES = Path("artifacts/baselines")
"""``recipes/baselines.py``'s output, relative to the checkout."""


def references(config, speeds, cache, jobs: int = 1, baselines: Path = BASELINES):
    """The hand-tuned gait and the frontiers' gaits that span `speeds`, over both start sets,
    those not yet cached played `jobs` at a time. On the selection starts,
    ``recipes/baselines.py``'s episodes serve where it played a gait; where it re-scored the
    serpenoid frontier and the trials near it, the front is found again on those starts
    (`rescored_front`), so that no 5-start luck chooses a reference."""
    played = baseline_episodes(Path(baselines) / "gaits", len(SELECTION_STARTS))
    hand = played[("hand", config.num_joints)][0]
    known = {
        tuple(g[k] for k in GAIT_PARAMETERS): g["episodes"]
        for g in [hand, *played.get(("frontier", config.num_joints), [])]
    }
    serpenoid = bracket(reference_front(played, config.num_joints)[0], speeds)
    wave = [p["gait"] for p in load_wave_frontier(config.num_joints)]
    gaits = {"hand": [{k: hand[k] for k in GAIT_PARAMETERS}], "serpenoid": serpenoid, "wave": wave}

    sets = {"selection": SELECTION_STARTS, "held_out": HELD_OUT_STARTS}
    slots = [(which, name, g) for which in sets for name, group in gaits.items() for g in group]

    def task(which, gait):  # what gait_starts plays; None where baselines.py's episodes serve
        key = tuple(gait[k] for k in GAIT_PARAMETERS)
        if which == "selection" and not gait.get("amplitude_shape") and key in known:
            return None
        return {k: gait[k] for k in GAIT_KEYS if k in gait}, sets[which]

    tasks = [task(which, g) for which, _, g in slots]
    fresh = iter(play_gaits(config, [t for t in tasks if t is not None], cache, jobs))
    out = {which: {name: [] for name in gaits} for which in sets}
    for (which, name, g), t in zip(slots, tasks, strict=True):
        key = tuple(g[k] for k in GAIT_PARAMETERS)
        out[which][name].append(known[key] if t is None else next(fresh))
    return out


def held_out_check(
    runs: dict[str, list[Path]], hand: dict, front: list[dict], config, cache, jobs: int = 1
):
    """The seed study on the held-out starts: per label, its runs' final policies, the
    hand-tuned gait `hand` and the serpenoid frontier's gaits of `front` that span their
    episodes' speeds (`bracket`, as `references` takes them), each played from
    `HELD_OUT_STARTS` (cached in `cache`; the gaits `jobs` at a time), compared as `compare`
    does (no frontier ratio without a front). The report's own starts chose the hand-tuned
    omega and found the front again; these did not."""
    learned = {k: [policy_starts(r, HELD_OUT_STARTS, cache) for r in v] for k, v in runs.items()}
    learned = {k: v for k, v in learned.items() if v}
    speeds = [e["speed_mps"] for v in learned.values() for s in v for e in s]
    if not speeds:
        return {}

    gaits = [hand, *bracket(front, speeds)] if front else [hand]
    tasks = [({k: g[k] for k in GAIT_PARAMETERS}, HELD_OUT_STARTS) for g in gaits]
    reference, *bracketed = play_gaits(config, tasks, cache, jobs)
    fronts = {"serpenoid": bracketed} if front else {}
    return {k: compare(v, reference, fronts) for k, v in learned.items()}


def held_out_omega(study, config, cache) -> dict | None:
    """The paper's action space held constant, chosen on the report's starts and tested on the
    held-out ones: of the constant omegas whose intervals beat PPO's on the report's starts
    (`records.beats`), the one of least cost of transport, played from `HELD_OUT_STARTS` and
    set against PPO's seeds there (``study.held_out["PPO"]``). None when none beat PPO."""
    gaits = study.baselines.get(("omega", config.num_joints), [])
    learned = seed_intervals(study.records.get("PPO", []))
    won = [g for g in gaits if beats(gait_stats(g["episodes"]), learned)]
    if not won or "PPO" not in study.held_out:
        return None
    best = min(won, key=lambda g: gait_stats(g["episodes"])["cost_of_transport"]["mean"])
    gait = {k: best[k] for k in GAIT_PARAMETERS}
    (episodes,) = play_gaits(config, [(gait, HELD_OUT_STARTS)], cache)
    stats = gait_stats(episodes)
    return {
        "omega": best["omega"],
        "candidates": len(gaits),
        "beating": [g["omega"] for g in won],
        "held_out": stats,
        "beats": beats(stats, study.held_out["PPO"]),
    }


def meets(s: dict) -> bool:
    """The paper's headline on intervals: every start reached and both upper ends in bounds."""
    return (
        s["reached"]["low"] == 1.0
        and s["time_ratio"]["high"] <= HEADLINE_TIME
        and s["power_ratio"]["high"] <= HEADLINE_POWER
    )


def table(summary: dict) -> str:
    lines = [
        "Held-out starts 1000-1019 (no choice saw them); mean [95% interval: a paired bootstrap "
        "over seeds and starts, widened to the Student-t interval over the seeds where that is "
        f"wider]. Bounds: time <= {HEADLINE_TIME:.3f}x and absolute power <= "
        f"{HEADLINE_POWER:.3f}x the hand-tuned gait's, met when the interval's upper end is "
        "within.",
        "",
        "| configuration | seeds | speed (m/s) | CoT | CoT / serpenoid frontier "
        "| CoT / wave frontier | time / hand-tuned | abs power / hand-tuned | meets bounds |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name, both in summary["configurations"].items():
        s = both["held_out"]
        cells = [fmt_ci(s["speed_mps"], 3), fmt_ci(s["cost_of_transport"], 3)]
        for front in ("serpenoid", "wave"):
            ratio = s[f"cot_ratio_{front}"]
            notes = [f"{ratio['outside']} outside its speeds"] * bool(ratio["outside"])
            notes += [f"{ratio['at_end']} at its end point, within 3%"] * bool(ratio["at_end"])
            note = f" ({'; '.join(notes)})" if notes else ""
            cells.append(fmt_ci(ratio, 3) + note)
        cells += [
            fmt_ci(s["time_ratio"], 3),
            fmt_ci(s["power_ratio"], 3),
            "yes" if meets(s) else "no",
        ]
        lines.append(f"| {name} | {s['seeds']} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"

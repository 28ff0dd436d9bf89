"""Equation gaits scored over perturbed starts, and their speed-cost-of-transport frontier.

A serpenoid gait ``(A, omega, phi)`` is played open-loop on `SnakeCore` (float64 parameters,
no policy, no TorchRL) from a set of perturbed starts. Start ``k`` of reset noise ``r`` is the
pose the first ``reset()`` of ``SnakeEnv(seed=k, reset_noise=r)`` draws (`perturbed_start`),
so an equation gait and a learned gait evaluated with ``seed=k`` meet the same starts.

The frontier is the Pareto front of the gaits that reached the target from every start:
faster, or cheaper per metre, than any other. `frontier_cot` interpolates its cost of transport
at a given speed, the matched-speed baseline for a learned gait. ``recipes/frontier.py`` finds
it and writes ``envs/serpenoid_frontier.json``.

Stopping rule (`round_moves`, `search_converged`): the search runs in rounds of `ROUND` trials
and stops once `PATIENCE` rounds in a row have each moved the front by less than `TOLERANCE`:
its cost of transport fell nowhere by that much (relative), neither the least cost of a gait
at least as fast at every multiple of `RULE_STEP` m/s nor the interpolated front at the speed
of any of its gaits, and its fastest speed rose by less than that.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
from collections.abc import Iterable, Sequence

import numpy as np

from snake_trl.sim.config import SnakeConfig
from snake_trl.sim.keys import GAIT_PARAMETERS
from snake_trl.sim.metrics import RESET_NOISE, perturbed_start, summarize_starts
from snake_trl.sim.single import SnakeCore

SPACE = {"amplitude": (0.05, 1.0), "omega": (0.1, 2.0), "phase_offset": (0.05, 1.5)}
"""The serpenoid gaits the baseline search ranges over (``recipes/optimize_serpenoid.py``): A,
omega and phi in rad, rad/s and rad; omega within the agent's own [0, 2] rad/s."""
FRONTIER_SPACE = {**SPACE, "omega": (0.1, 3.0)}
"""The frontier's search space: `SPACE` with omega widened to 3 rad/s. The frontier is the
best the equation can do, whatever the agent's action bounds; the first 300 trials, searched
with omega up to 2 rad/s, put the fastest gaits at that edge."""
ROUND, PATIENCE, TOLERANCE, RULE_STEP = 25, 2, 0.02, 0.05
NEAR = 0.05
"""A feasible trial is near the front when its cost of transport is within this fraction of
the least of the front's gaits at least as fast: on 5 starts it could be on the front of more."""


def hand_tuned_gait() -> dict:
    """The hand-tuned equation controller's A, omega and phi: the paper preset's."""
    from snake_trl.sim.presets import load_preset

    config = SnakeConfig(**load_preset("paper"))
    return {k: getattr(config, k) for k in GAIT_PARAMETERS}


def play_serpenoid(
    config: SnakeConfig, amplitude: float, omega: float, phase_offset: float, start=None
) -> dict:
    """One episode of the serpenoid from joint angles `start` (None: straight): its metrics, as
    `snake_trl.sim.metrics.episode_metrics` defines them."""
    from snake_trl.sim.metrics import episode_metrics

    cfg = dataclasses.replace(config, action_mode="serpenoid")
    core = SnakeCore(cfg)
    action = np.array([amplitude, omega, phase_offset], dtype=np.float64)
    try:
        core.reset(start)
        signed, absolute, progress, steps = np.zeros(cfg.num_joints), 0.0, 0.0, 0
        while True:
            out = core.step(action)
            steps += 1
            signed += out["joint_power"] * cfg.control_dt
            absolute += float(out["joint_abs_power"].sum()) * cfg.control_dt
            progress += out["progress_m"]
            if out["terminated"] or out["truncated"]:
                break
    finally:
        core.close()
    return episode_metrics(
        reached=bool(out["terminated"] and not out["physics_fault"]),
        steps=steps,
        dt=cfg.control_dt,
        progress_m=progress,
        joint_energy_j=signed,
        abs_energy_j=absolute,
        total_mass_kg=cfg.total_mass,
        episode_return=math.nan,
    )


def score_serpenoid(
    config: SnakeConfig,
    amplitude: float,
    omega: float,
    phase_offset: float,
    seeds: Iterable[int] = range(5),
    reset_noise: float = RESET_NOISE,
) -> dict:
    """The gait over the perturbed starts `seeds`: `summarize_starts` of its episodes."""
    return summarize_starts(
        serpenoid_starts(config, amplitude, omega, phase_offset, seeds, reset_noise)
    )


def serpenoid_starts(
    config: SnakeConfig,
    amplitude: float,
    omega: float,
    phase_offset: float,
    seeds: Iterable[int] = range(5),
    reset_noise: float = RESET_NOISE,
) -> list[dict]:
    """The gait's episode from each of the perturbed starts `seeds` (`play_serpenoid`)."""
    start = functools.partial(perturbed_start, config.num_joints, reset_noise)
    return [play_serpenoid(config, amplitude, omega, phase_offset, start(k)) for k in seeds]


def pareto_front(points: Sequence[dict], x: str = "speed_mps", y: str = "cost_of_transport"):
    """The points no other point beats on both: higher `x` and lower `y`; sorted by `x`."""
    ordered = sorted(points, key=lambda p: (-p[x], p[y]))
    front, best = [], math.inf
    for p in ordered:
        if p[y] < best:
            front.append(p)
            best = p[y]
    return front[::-1]


def _least_cost(front: Sequence[dict], speed: float) -> float:
    """The front's staircase: the least cost of transport of its gaits at least `speed` fast."""
    return min((p["cost_of_transport"] for p in front if p["speed_mps"] >= speed), default=math.inf)


def near_front(points: Sequence[dict], within: float = NEAR) -> list[dict]:
    """The `points` whose cost of transport is within `within` (relative) of the front of
    `points` at their speed, the front's own points included; sorted by speed."""
    front = pareto_front(points)
    near = [
        p
        for p in points
        if p["cost_of_transport"] <= (1 + within) * _least_cost(front, p["speed_mps"])
    ]
    return sorted(near, key=lambda p: p["speed_mps"])


def round_moves(rows: Sequence[dict], first: int = 0, size: int = ROUND) -> list[float]:
    """How far each round of `size` trials after the first `first` moved the front of the
    feasible trials before it (`rows` in trial order, each with its ``reach_rate``, speed and
    cost of transport): the largest relative fall of the front's cost of transport, read two
    ways (the cheapest gait at least as fast, at every multiple of `RULE_STEP` m/s up to the
    earlier front's fastest speed; and `frontier_cot`'s interpolation, the matched-speed
    baseline, at every speed of either front's gaits that both span), or the relative rise of
    the fastest speed, whichever is largest. A round before any feasible trial, or one whose
    move is not a number, moved it infinitely far."""
    moves = []
    for end in range(first + size, len(rows) + 1, size):
        before = pareto_front([r for r in rows[: end - size] if r["reach_rate"] == 1.0])
        after = pareto_front([r for r in rows[:end] if r["reach_rate"] == 1.0])
        if not before:
            moves.append(math.inf)
            continue
        fastest = before[-1]["speed_mps"]
        steps = np.arange(1, math.floor(fastest / RULE_STEP) + 1) * RULE_STEP
        falls = [
            (_least_cost(before, v) - _least_cost(after, v)) / _least_cost(before, v)
            for v in steps[steps <= fastest]
        ]
        for v in {p["speed_mps"] for p in [*before, *after]}:
            old, new = frontier_cot(v, before), frontier_cot(v, after)
            if math.isfinite(old) and math.isfinite(new):
                falls.append((old - new) / old)
        move = max([*falls, after[-1]["speed_mps"] / fastest - 1.0])
        moves.append(move if math.isfinite(move) else math.inf)
    return moves


def search_converged(moves: Sequence[float]) -> bool:
    """The stopping rule: the last `PATIENCE` rounds each moved the front by under `TOLERANCE`."""
    return len(moves) >= PATIENCE and all(m < TOLERANCE for m in moves[-PATIENCE:])


def frontier_data() -> dict:
    """``envs/serpenoid_frontier.json``: per joint count its search (trials, whether the stopping
    rule held, each round's move), front and near trials; the space and the rule."""
    from snake_trl.sim.presets import _preset_folder

    return json.loads(_preset_folder().joinpath("serpenoid_frontier.json").read_text())


def _count(num_joints: int) -> dict:
    """The entry of `num_joints` in ``envs/serpenoid_frontier.json``."""
    data = frontier_data()
    counts = sorted(int(k) for k in data if k.isdigit())
    if num_joints not in counts:
        raise ValueError(
            f"num_joints={num_joints!r} has no frontier; accepted: {counts} "
            "(python recipes/frontier.py --joints N adds one)"
        )
    return data[str(num_joints)]


def load_frontier(num_joints: int) -> list[dict]:
    """The frontier of `num_joints` from ``envs/serpenoid_frontier.json``, sorted by speed."""
    return _count(num_joints)["front"]


def load_near_frontier(num_joints: int) -> list[dict]:
    """The frontier's gaits and the feasible trials near it (`near_front`), from
    ``envs/serpenoid_frontier.json``: the gaits to re-score on more starts. The front alone
    where the file has no such list."""
    entry = _count(num_joints)
    return entry.get("near", entry["front"])


def frontier_cot(speed: float, front: Sequence[dict]) -> float:
    """The frontier's cost of transport at `speed` (m/s), linear between its points; NaN
    outside the speeds it spans."""
    speeds = [p["speed_mps"] for p in front]
    if not speeds or not speeds[0] <= speed <= speeds[-1]:
        return math.nan
    return float(np.interp(speed, speeds, [p["cost_of_transport"] for p in front]))

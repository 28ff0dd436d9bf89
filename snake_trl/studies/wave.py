"""The travelling-wave gait family and its speed-cost-of-transport frontier.

A wave gait is the serpenoid ``(A, omega, phi)`` with a shape along the body: an amplitude
envelope and a lag profile (`snake_trl.sim.actions.wave_shape`, the config's ``amplitude_shape``
and ``phase_shape``). The searched family has the linear terms of both: five numbers in all,
the four of `SPACE` and omega; with both terms zero it is the serpenoid.

The frontier is found one target speed at a time: CMA-ES (the ``cma`` package) minimises the
mean cost of transport over the search starts, subject to a mean speed within `SPEED_TOLERANCE`
of the target and every start reached (`penalized`). It searches the shape, A and phi; omega
follows from the speed (`tuned_omega`): each candidate is probed from the first start at the
search's starting omega, its omega scaled by the target over the probe's speed, and probed and
scaled once more, which lands most candidates within the tolerance. Every evaluation is
appended to a JSONL journal; a resumed search replays it through the same seeded CMA-ES, so
it asks for the same candidates and evaluates only those the journal lacks (`search_speed`).

Stopping rule: a search stops once its best feasible cost has improved by less than
`IMPROVEMENT` (relative) over the last `PATIENCE` generations, after at least `MIN_GENERATIONS`,
or at `MAX_GENERATIONS`, or when CMA-ES itself stops (its step size collapsed).
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from snake_trl.infra.files import append_journal, read_journal
from snake_trl.sim.config import SnakeConfig
from snake_trl.sim.metrics import SPEED_TOLERANCE
from snake_trl.sim.starts import RESET_NOISE
from snake_trl.studies.scores import score_serpenoid

SPACE = {
    "amplitude": (0.05, 1.0),
    "phase_offset": (0.05, 1.5),
    "amplitude_slope": (-0.95, 0.95),
    "phase_slope": (-0.95, 0.95),
}
"""The searched parameters and their ranges: the serpenoid's A and phi, and the linear Legendre
terms of the amplitude envelope and of the lag profile (a slope of 0.5 makes the tail's
amplitude, or lag, 3x the head's). Omega is set by the speed (`tuned_omega`)."""
OMEGA_RANGE = (0.05, 4.0)
TARGET_SPEEDS = (0.30, 0.35, 0.40, 0.50, 0.60)
SEARCH_STARTS = range(5)
POPSIZE = 8
SIGMA0 = 0.1
"""CMA-ES's initial step size, in the ranges' unit cube."""
MIN_GENERATIONS, MAX_GENERATIONS, PATIENCE, IMPROVEMENT = 6, 20, 4, 0.01


def wave_gait(x, omega: float) -> dict:
    """The gait of search vector `x` (the values of `SPACE`, in order) at `omega`: the
    `SnakeEnv` keyword arguments that play it."""
    a, phi, a1, p1 = (float(v) for v in x)
    return {
        "amplitude": a,
        "omega": float(omega),
        "phase_offset": phi,
        "amplitude_shape": [a1],
        "phase_shape": [p1],
    }


def score_wave(
    config: SnakeConfig, gait: dict, seeds: Iterable[int], reset_noise: float = RESET_NOISE
) -> dict:
    """The wave gait `gait` (`wave_gait`'s keys) on the body of `config` over the perturbed
    starts `seeds` (`snake_trl.studies.scores.score_serpenoid`)."""
    shaped = dataclasses.replace(
        config,
        amplitude_shape=tuple(gait["amplitude_shape"]),
        phase_shape=tuple(gait["phase_shape"]),
    )
    return score_serpenoid(
        shaped, gait["amplitude"], gait["omega"], gait["phase_offset"], seeds, reset_noise
    )


def penalized(score: dict, target_speed: float) -> tuple[float, bool]:
    """The search's objective for a gait's `score`: its cost of transport plus the relative
    speed error beyond the tolerance plus the fraction of starts missed; and whether it is
    feasible (no penalty)."""
    excess = max(0.0, abs(score["speed_mps"] / target_speed - 1.0) - SPEED_TOLERANCE)
    missed = 1.0 - score["reach_rate"]
    cot = score["cost_of_transport"]
    cot = cot if math.isfinite(cot) else 10.0
    return cot + excess + missed, excess == 0.0 and missed == 0.0


def tuned_omega(
    config: SnakeConfig, x, omega: float, target_speed: float, probes: int = 2
) -> float:
    """Omega for the shape `x` at `target_speed`: starting at `omega`, `probes` times scaled by
    the target over the speed the gait makes from the first search start (kept where a probe did
    not move forward), within `OMEGA_RANGE`."""
    for _ in range(probes):
        probe = score_wave(config, wave_gait(x, omega), SEARCH_STARTS[:1])
        speed = probe["speed_mps"]
        if not (math.isfinite(speed) and speed > 0):
            break
        omega = float(np.clip(omega * target_speed / speed, *OMEGA_RANGE))
    return omega


def to_unit(x) -> np.ndarray:
    lows, highs = np.array(list(SPACE.values())).T
    return (np.asarray(x, dtype=float) - lows) / (highs - lows)


def from_unit(u) -> np.ndarray:
    lows, highs = np.array(list(SPACE.values())).T
    return lows + np.clip(u, 0.0, 1.0) * (highs - lows)


def search_speed(
    config: SnakeConfig,
    target_speed: float,
    x0,
    omega0: float,
    journal: Path,
    seed: int = 0,
    log=print,
) -> dict:
    """CMA-ES for the least cost of transport at `target_speed` from the shape `x0` (a search
    vector) and omega `omega0`, journaled to `journal` (resumed from it). Returns the best
    feasible gait with its search score (None if none was feasible), the generations and
    evaluations, and why it stopped."""
    import cma

    journal = Path(journal)
    journal.parent.mkdir(parents=True, exist_ok=True)
    done = read_journal(journal)
    options = {"bounds": [0, 1], "popsize": POPSIZE, "seed": seed + 1, "verbose": -9}
    es = cma.CMAEvolutionStrategy(np.clip(to_unit(x0), 0.01, 0.99), SIGMA0, options)
    best, history, evaluations, stopped = None, [], 0, f"{MAX_GENERATIONS} generations"
    for generation in range(MAX_GENERATIONS):
        candidates, values = es.ask(), []
        for index, u in enumerate(candidates):
            rec = done.get((generation, index))
            if rec is None or not np.allclose(rec["u"], u, rtol=0, atol=1e-9):
                x = from_unit(u)
                gait = wave_gait(x, tuned_omega(config, x, omega0, target_speed))
                score = score_wave(config, gait, SEARCH_STARTS)
                value, feasible = penalized(score, target_speed)
                rec = {
                    "generation": generation,
                    "index": index,
                    "u": [float(v) for v in u],
                    "gait": gait,
                    "value": value,
                    "feasible": feasible,
                    "score": score,
                }
                append_journal(journal, rec)
            evaluations += 1
            values.append(rec["value"])
            if rec["feasible"] and (best is None or rec["value"] < best["value"]):
                best = rec
        es.tell(candidates, values)
        history.append(math.inf if best is None else best["value"])
        log(
            f"v*={target_speed:.2f} gen {generation}: best feasible CoT "
            f"{history[-1]:.4f}, this generation's least {min(values):.4f}"
        )
        if generation + 1 >= MIN_GENERATIONS and len(history) > PATIENCE:
            before = history[-1 - PATIENCE]
            if math.isfinite(before) and history[-1] > before * (1 - IMPROVEMENT):
                stopped = f"improved < {IMPROVEMENT:.0%} over {PATIENCE} generations"
                break
        if es.stop():
            stopped = f"CMA-ES stopped: {', '.join(es.stop())}"
            break
    return {
        "target_speed": target_speed,
        "gait": None if best is None else best["gait"],
        "search": None if best is None else best["score"],
        "generations": len(history),
        "evaluations": evaluations,
        "stopped": stopped,
    }


def _wave_data(path=None) -> dict:
    from snake_trl.sim.config import preset_folder

    source = Path(path) if path else preset_folder().joinpath("wave_frontier.json")
    return json.loads(source.read_text())


def wave_frontier_counts(path=None) -> list[int]:
    """The joint counts ``envs/wave_frontier.json`` has a wave frontier for."""
    return sorted(int(k) for k in _wave_data(path) if k.isdigit())


def load_wave_frontier(num_joints: int, path=None) -> list[dict]:
    """The wave frontier of `num_joints` from ``envs/wave_frontier.json``: one point per target
    speed with its gait and scores, sorted by speed."""
    data = _wave_data(path)
    counts = sorted(int(k) for k in data if k.isdigit())
    if num_joints not in counts:
        raise ValueError(
            f"num_joints={num_joints!r} has no wave frontier; accepted: {counts} "
            "(python recipes/wave_frontier.py --joints N adds one)"
        )
    points = [p for p in data[str(num_joints)].values() if p.get("gait")]
    return sorted(points, key=lambda p: p["target_speed"])

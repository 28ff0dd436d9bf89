"""An evolution strategy over a policy's parameters: CMA-ES on the deterministic policy's cost
of transport, not per-step PPO.

The policy is `snake_trl.train.models.JointFeedback` on a residual env: eight gains of a feedback of
each joint's state and of the path, added to the env's wave gait. All zero plays the wave gait,
so the search starts on it. Every candidate is played deterministically, through `SnakeEnv`
and TorchRL's rollout, from the training starts (`TRAIN_STARTS`, the first of the report's
selection starts); no exploration noise reaches the joints, so what is scored is what is
paid.

The objective is the mean cost of transport over the training starts, plus the relative speed
shortfall below the wave gait's own speed on the same starts, plus the excess beyond
`SPEED_TOLERANCE` above it, plus the fraction of starts missed (`objective`). A candidate with
no penalty is feasible; the search keeps the best feasible one. Holding the speed at or above
the wave gait's own stops a saving that is only a slower gait, since a slower gait costs less.

Every evaluation is appended to a JSONL journal; a resumed search replays it through the same
seeded CMA-ES and evaluates only what the journal lacks (as `snake_trl.studies.wave.search_speed`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from snake_trl.infra.files import append_journal, read_journal
from snake_trl.sim.metrics import SPEED_TOLERANCE

TRAIN_STARTS = range(4)


def scale(terms: int = 2, quadrature: bool = False) -> np.ndarray:
    """The unit of each parameter in CMA-ES's space, in `JointFeedback`'s order: the joint
    gains (wave, angle, velocity, then the quadrature if used; each its `terms` polynomial
    terms along the body), then the two path gains (lateral offset in m, sine of the heading).
    The velocity gains' unit is small: the observed joint velocity carries the motors' chatter,
    and gains of about 0.1 s fed back through the 1/30 s control step raised the gait's cost of
    transport 28- to 75-fold in a first search."""
    rows = [0.5, 0.5, 0.02] + ([0.5] if quadrature else [])
    return np.array([unit for unit in rows for _ in range(terms)] + [0.1, 0.1])


EIGHT_GAINS = {"terms": 2, "quadrature": False}
"""The eight-gain policy's shape: runs made before the shape was recorded have it."""
SCALE = scale(**EIGHT_GAINS)
"""The eight-gain policy's units."""


def embed(parameters, shape: tuple[int, bool], into: tuple[int, bool]) -> np.ndarray:
    """A `JointFeedback`'s `parameters` of `shape` (terms, quadrature) as the same policy in
    the larger `into`: the added terms and signals zero."""
    (terms, quadrature), (terms2, quadrature2) = shape, into
    if terms2 < terms or (quadrature and not quadrature2):
        raise ValueError(f"cannot embed a feedback of {shape} into a smaller {into}")
    parameters = np.asarray(parameters, dtype=float)
    signals = 4 if quadrature else 3
    gains = parameters[: signals * terms].reshape(signals, terms)
    out = np.zeros((4 if quadrature2 else 3, terms2))
    out[:signals, :terms] = gains
    return np.concatenate([out.ravel(), parameters[signals * terms :]])


SIGMA0 = 0.1
POPSIZE = 6
GENERATIONS = 10


def objective(score: dict, reference_speed: float) -> tuple[float, bool]:
    """The search's value of a policy's `score` (`snake_trl.sim.metrics.summarize_starts`) and
    whether it is feasible: at least `reference_speed`, at most `SPEED_TOLERANCE` above it,
    every start reached."""
    ratio = score["speed_mps"] / reference_speed if math.isfinite(score["speed_mps"]) else 0.0
    shortfall = max(0.0, 1.0 - ratio) + max(0.0, ratio - 1.0 - SPEED_TOLERANCE)
    missed = 1.0 - score["reach_rate"]
    cot = score["cost_of_transport"]
    cot = cot if math.isfinite(cot) else 10.0
    return cot + shortfall + missed, shortfall == 0.0 and missed == 0.0


def evolve(
    evaluate: Callable[[np.ndarray], dict],
    journal: Path,
    seed: int,
    generations: int = GENERATIONS,
    popsize: int = POPSIZE,
    sigma0: float = SIGMA0,
    log=print,
    units: np.ndarray = SCALE,
    start: np.ndarray | None = None,
) -> dict:
    """CMA-ES over the parameters (in `units`, `SCALE` by default) from `start` (parameters;
    zero, the wave gait, by default), `evaluate(parameters)` giving a candidate's score over
    the training starts; journaled to `journal` and resumed from it. The reference is always
    the wave gait (zero), whose speed a feasible candidate keeps.

    Returns the reference (zero) score, the best feasible candidate's parameters and
    score (the reference's if none beat it), the best value per generation, the evaluations
    and the control steps they played."""
    import cma

    journal = Path(journal)
    journal.parent.mkdir(parents=True, exist_ok=True)
    done = read_journal(journal)

    def scored(generation: int, index: int, u) -> dict:
        rec = done.get((generation, index))
        if rec is None or not np.allclose(rec["u"], u, rtol=0, atol=1e-9):
            rec = {"generation": generation, "index": index, "u": [float(v) for v in u]}
            rec["parameters"] = (np.asarray(u) * units).tolist()
            rec["score"] = evaluate(np.asarray(rec["parameters"]))
            append_journal(journal, rec)
        return rec

    reference = scored(-1, 0, np.zeros(len(units)))
    speed = reference["score"]["speed_mps"]
    best = {**reference, "value": objective(reference["score"], speed)[0]}
    options = {"popsize": popsize, "seed": seed + 1, "verbose": -9}
    x0 = np.zeros(len(units)) if start is None else np.asarray(start, dtype=float) / units
    es = cma.CMAEvolutionStrategy(x0, sigma0, options)
    history, evaluations, frames = [], 1, reference["score"]["frames"]
    if start is not None:  # the start is a candidate too: the search keeps it if none beats it
        rec = scored(-1, 1, x0)
        value, feasible = objective(rec["score"], speed)
        evaluations, frames = 2, frames + rec["score"]["frames"]
        if feasible and value < best["value"]:
            best = {**rec, "value": value}
    for generation in range(generations):
        candidates, values = es.ask(), []
        for index, u in enumerate(candidates):
            rec = scored(generation, index, u)
            value, feasible = objective(rec["score"], speed)
            values.append(value)
            evaluations += 1
            frames += rec["score"]["frames"]
            if feasible and value < best["value"]:
                best = {**rec, "value": value}
        es.tell(candidates, values)
        history.append(best["value"])
        log(
            f"gen {generation}: best feasible {best['value']:.4f} (the wave gait's "
            f"{reference['score']['cost_of_transport']:.4f}), this generation's least "
            f"{min(values):.4f}"
        )
    return {
        "reference": reference["score"],
        "parameters": best["parameters"],
        "score": best["score"],
        "found_at": [best["generation"], best["index"]],
        "history": history,
        "evaluations": evaluations,
        "frames": frames,
    }


def policy_score(
    env_kwargs: dict, starts: Sequence[int], terms: int = 2, quadrature: bool = False
) -> Callable[[np.ndarray], dict]:
    """`evolve`'s `evaluate`: a `JointFeedback` policy (of `terms` and `quadrature`) of the
    given parameters on ``SnakeEnv(**env_kwargs)`` from each of `starts`, summarized over
    them."""
    from snake_trl.sim.config import SnakeConfig
    from snake_trl.sim.metrics import play_policy, summarize_starts
    from snake_trl.sim.starts import RESET_NOISE
    from snake_trl.train.models import make_feedback_policy

    cfg = SnakeConfig(**env_kwargs)

    def evaluate(parameters: np.ndarray) -> dict:
        policy = make_feedback_policy(cfg, parameters, terms, quadrature)
        episodes = play_policy(policy, env_kwargs, starts, RESET_NOISE)
        frames = int(sum(e["episode_steps"] for e in episodes))
        return {**summarize_starts(episodes), "frames": frames}

    return evaluate

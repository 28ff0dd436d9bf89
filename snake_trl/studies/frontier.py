"""Equation gaits scored over perturbed starts, and their speed-cost-of-transport frontier.

A serpenoid gait ``(A, omega, phi)`` is played open-loop on `SnakeCore` (float64 parameters,
no policy, no TorchRL) from a set of perturbed starts. Start ``k`` of reset noise ``r`` is the
pose the first ``reset()`` of ``SnakeEnv(seed=k, reset_noise=r)`` draws (`perturbed_start`),
so an equation gait and a learned gait evaluated with ``seed=k`` meet the same starts.

The frontier is the Pareto front of the gaits that reached the target from every start:
faster, or cheaper per metre, than any other. `frontier_cot` interpolates its cost of transport
at a given speed, the matched-speed baseline for a learned gait. ``recipes/frontier.py`` finds
it and writes ``envs/serpenoid_frontier.json``.

The optimized serpenoid of each joint count (`snake_trl.studies.optimized`) is chosen here
too, by its mean over perturbed starts no other choice uses (`choose_optimized`).

Stopping rule (`front_move`, `round_moves`, `search_converged`): the search runs in rounds of
`ROUND` trials and stops once the last `WINDOW` trials together moved the front by less than
`TOLERANCE`: averaged over every `BAND` m/s band of the speeds the earlier front spans (read every
`READ_STEP` m/s), its interpolated cost of transport fell by less than that (relative), and its
fastest speed rose by less than that. The band, because one new gait's fall at its own speed
is of the order of its noise (a front gait's cost of transport has a median standard error of
about 1% on 10 joints and 2% on 17 over its 5 starts), and the earlier rule, which read single
speeds, never held in the 10-joint search's 24 rounds (3 were under 2%, never two in a row).
The window, because on 10 joints a 100-trial window would have stopped the search at 625
trials, and the front then still fell by 3.3% in a band (the 200-trial window held at 875).
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from snake_trl.sim.config import SnakeConfig
from snake_trl.sim.keys import GAIT_PARAMETERS
from snake_trl.sim.metrics import summarize_starts
from snake_trl.sim.presets import hand_tuned_gait
from snake_trl.sim.starts import RESET_NOISE
from snake_trl.studies.scores import gait_starts

SPACE = {"amplitude": (0.05, 1.0), "omega": (0.1, 2.0), "phase_offset": (0.05, 1.5)}
"""The serpenoid gaits the baseline search ranges over (`snake_trl.studies.optimized`): A,
omega and phi in rad, rad/s and rad; omega within the agent's own [0, 2] rad/s."""
FRONTIER_SPACE = {**SPACE, "omega": (0.1, 3.0)}
"""The frontier's search space: `SPACE` with omega widened to 3 rad/s. The frontier is the
best the equation can do, whatever the agent's action bounds; the first 300 trials, searched
with omega up to 2 rad/s, put the fastest gaits at that edge. (The committed search's trials
above 2 rad/s were played at 2: ``_omega_played`` in ``envs/serpenoid_frontier.json``.)"""
ROUND, WINDOW, TOLERANCE, BAND, READ_STEP = 25, 200, 0.02, 0.1, 0.01
STOPPING_RULE = (
    f"rounds of {ROUND} trials; stop once the last {WINDOW} trials lowered the front's "
    f"interpolated cost of transport by under {TOLERANCE:.0%} on average over every {BAND} m/s "
    f"band of the speeds it spans (read every {READ_STEP} m/s) and raised its fastest speed by "
    f"under {TOLERANCE:.0%}"
)
NEAR = 0.05
"""A feasible trial is near the front when its cost of transport is within this fraction of
the least of the front's gaits at least as fast: on 5 starts it could be on the front of more."""


def pareto_front(points: Sequence[dict], x: str = "speed_mps", y: str = "cost_of_transport"):
    """The points no other point beats on both: higher `x` and lower `y`; sorted by `x`."""
    ordered = sorted(points, key=lambda p: (-p[x], p[y]))
    front, best = [], math.inf
    for p in ordered:
        if p[y] < best:
            front.append(p)
            best = p[y]
    return front[::-1]


CHOICE_STARTS = range(20, 25)
"""The perturbed starts the gaits are chosen on: none of the frontier search's (0-4), so that
the frontier's gaits are not judged on the starts they were found on, and none of the report's
(0-19), on which the report plays the chosen ones."""
CHOSEN_OVER = (
    f"the mean over the perturbed starts {CHOICE_STARTS[0]}-{CHOICE_STARTS[-1]} (reset noise "
    f"{RESET_NOISE} rad) of the best trials by one straight-start episode, and of the "
    "speed-CoT frontier's cheapest and fastest gaits where the count has one"
)


def choose_optimized(num_joints: int, rows: list[dict], top: int, cache) -> dict:
    """`snake_trl.studies.optimized`'s two gaits of a joint count, from its trials `rows`
    (one straight-start episode each, with ``reached``, ``energy_per_m_j`` and the time), chosen
    by their mean over the perturbed starts `CHOICE_STARTS`, not by that one episode: of the
    `top` trials that reached with the least energy per metre, the one that reached from the
    most starts, then with the least mean cost of transport (``efficient``); of the `top`
    fastest, the one that reached from the most starts, then in the least mean time
    (``fastest``). Where the joint count has a speed-CoT frontier, its cheapest and its fastest
    gait inside `SPACE` are candidates too. Episodes are cached in `cache`."""
    config = SnakeConfig.from_preset("paper", num_joints=num_joints)
    reached = [r for r in rows if r["reached"]]
    front = frontier_gaits(num_joints)
    out = {}
    for name, rank, metric, extra in (
        ("efficient", "energy_per_m_j", "cost_of_transport", front[:1]),
        ("fastest", "time_to_target_s", "time_to_target_s", front[-1:]),
    ):
        scored = []
        for r in [*sorted(reached, key=lambda r: r[rank])[:top], *extra]:
            gait = {k: r[k] for k in GAIT_PARAMETERS}
            score = summarize_starts(gait_starts(config, gait, CHOICE_STARTS, cache))
            scored.append(
                {**gait, **score, "trial": r["trial"], "source": r.get("source", "search")}
            )
        if scored:
            best = min(scored, key=lambda g: (-g["reach_rate"], g[metric]))
            out[name] = best | {"candidates": len(scored), "chosen_over": CHOSEN_OVER}
            if best["reach_rate"] < 1.0:
                print(
                    f"n={num_joints} {name}: no candidate reached from every choice start; "
                    f"the pick reached from {best['reach_rate']:.0%}",
                    flush=True,
                )
    return out


def frontier_gaits(num_joints: int) -> list[dict]:
    """The speed-CoT frontier's gaits of `num_joints` inside `SPACE` (omega within the agent's
    2 rad/s), sorted by speed; none where it has no frontier. Its cheapest and its fastest are
    candidates beside the search's own trials."""
    try:
        front = load_frontier(num_joints)
    except ValueError:
        return []
    inside = [p for p in front if all(lo <= p[k] <= hi for k, (lo, hi) in SPACE.items())]
    return [p | {"source": "frontier"} for p in inside]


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


def front_move(before: Sequence[dict], after: Sequence[dict]) -> float:
    """How far the front `after` moved the front `before` (each sorted by speed): the largest
    relative fall of the interpolated cost of transport averaged over a `BAND` m/s band of the
    speeds `before` spans (over all of them if they span less), read every `READ_STEP` m/s,
    or the relative rise of the fastest speed, whichever is larger. Only falls count: a new gait
    above the line between two front gaits raises the interpolation there, which must not hide a
    fall beside it. Below its slowest gait `after` reads as its cheapest, which is at least as
    fast. Infinite when either front is empty or the move is not a number."""
    if not before or not after:
        return math.inf
    slowest, fastest = before[0]["speed_mps"], before[-1]["speed_mps"]
    speeds = np.linspace(slowest, fastest, max(2, round((fastest - slowest) / READ_STEP) + 1))
    old = np.array([frontier_cot(v, before) for v in speeds])
    new = np.array([frontier_cot(v, after) for v in speeds])
    new = np.where(speeds < after[0]["speed_mps"], after[0]["cost_of_transport"], new)
    falls = np.maximum((old - new) / old, 0.0)
    width = min(len(falls), round(BAND / READ_STEP) + 1)  # readings spanning BAND m/s
    banded = np.convolve(falls, np.ones(width) / width, mode="valid")
    moves = [float(banded.max()), after[-1]["speed_mps"] / fastest - 1.0]
    return max(moves) if all(math.isfinite(m) for m in moves) else math.inf


def round_moves(
    rows: Sequence[dict], first: int = 0, size: int = ROUND, window: int = WINDOW
) -> list[float]:
    """At the end of each round of `size` trials after the first `first` (`rows` in trial
    order, each with its ``reach_rate``, speed and cost of transport), how far the last
    `window` trials moved the front of the feasible trials (`front_move`); infinite while
    fewer than `window` trials follow the first `first`."""
    moves = []
    for end in range(first + size, len(rows) + 1, size):
        if end - window < first:
            moves.append(math.inf)
            continue
        before = pareto_front([r for r in rows[: end - window] if r["reach_rate"] == 1.0])
        after = pareto_front([r for r in rows[:end] if r["reach_rate"] == 1.0])
        moves.append(front_move(before, after))
    return moves


def frontier_entry(rows: Sequence[dict], moves: Sequence[float]) -> dict:
    """A joint count's entry in ``envs/serpenoid_frontier.json`` from its finished trials
    `rows` and its rounds' `moves`: the search (space, rule, whether it held), the front of the
    feasible trials and the trials near it."""
    feasible = [r for r in rows if r["reach_rate"] == 1.0]
    return {
        "trials": len(rows),
        "feasible": len(feasible),
        "space": FRONTIER_SPACE,
        "stopping_rule": STOPPING_RULE,
        "converged": search_converged(moves),
        "round_moves": [round(m, 4) if math.isfinite(m) else None for m in moves],
        "front": pareto_front(feasible),
        "near": near_front(feasible),
        "near_rule": f"feasible trials within {NEAR:.0%} of the front's least cost at their speed",
    }


def search_converged(moves: Sequence[float]) -> bool:
    """The stopping rule: the last `WINDOW` trials moved the front by under `TOLERANCE`, read at
    the end of the last whole round (a search capped mid-round has that round's verdict)."""
    return bool(moves) and moves[-1] < TOLERANCE


def frontier_data() -> dict:
    """``envs/serpenoid_frontier.json``: per joint count its search (space, rule, trials,
    whether the rule held, each round's move), its front and the trials near it."""
    from snake_trl.sim.config import preset_folder

    return json.loads(preset_folder().joinpath("serpenoid_frontier.json").read_text())


def _joint_count_entry(num_joints: int) -> dict:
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
    return _joint_count_entry(num_joints)["front"]


def load_near_frontier(num_joints: int) -> list[dict]:
    """The frontier's gaits and the feasible trials near it (`near_front`), from
    ``envs/serpenoid_frontier.json``: the gaits to re-score on more starts. The front alone
    where the file has no such list."""
    entry = _joint_count_entry(num_joints)
    return entry.get("near", entry["front"])


def frontier_cot(speed: float, front: Sequence[dict]) -> float:
    """The frontier's cost of transport at `speed` (m/s), linear between its points; NaN
    outside the speeds it spans."""
    speeds = [p["speed_mps"] for p in front]
    if not speeds or not speeds[0] <= speed <= speeds[-1]:
        return math.nan
    return float(np.interp(speed, speeds, [p["cost_of_transport"] for p in front]))


def earlier_trials(storage, name: str) -> list:
    """The trials of the optuna study `name` in `storage` (``recipes/frontier.py``'s first
    search, ``frontier_nXX``, omega up to 2 rad/s) under `FRONTIER_SPACE`, each keeping its
    number (one a kill left unfinished becomes a failed one): they lie inside it, so the
    widened search goes on from them and replays none. Empty if there is no such study."""
    import optuna
    from optuna.distributions import FloatDistribution
    from optuna.trial import TrialState

    if name not in {s.study_name for s in storage.get_all_studies()}:
        return []
    space = {k: FloatDistribution(*FRONTIER_SPACE[k]) for k in FRONTIER_SPACE}
    return [
        optuna.trial.create_trial(
            params=t.params,
            distributions={k: space[k] for k in t.params},
            state=t.state if t.state.is_finished() else TrialState.FAIL,
            values=t.values if t.state == TrialState.COMPLETE else None,
            user_attrs=t.user_attrs,
            constraints=t.constraints,
        )
        for t in optuna.load_study(study_name=name, storage=storage).trials
    ]


EARLIER = Path("artifacts/serpenoid/optimized")
NAMED = [  # beside the hand-tuned gait, the efficient gaits the earlier search found
    {"amplitude": 0.12, "omega": 0.7, "phase_offset": 0.6},
    {"amplitude": 0.12, "omega": 0.8, "phase_offset": 0.55},
    {"amplitude": 0.15, "omega": 0.7, "phase_offset": 0.7},
]
SEARCH_STARTS = range(5)
"""The starts every trial of the search is scored over."""


def first_trials(num_joints: int) -> list[dict]:
    """The earlier search's grid for this joint count, then the named gaits."""
    path = EARLIER / f"trials_n{num_joints:02d}.csv"
    grid = []
    if path.is_file():
        with path.open() as f:
            grid = [
                {k: float(r[k]) for k in SPACE} for r in csv.DictReader(f) if r["phase"] == "grid"
            ]
    return [*grid, hand_tuned_gait(), *NAMED]


def search_frontier(num_joints: int, max_trials: int, seed: int, out: Path) -> dict:
    """Run (or resume) the search of one joint count in rounds of `ROUND` trials until the
    stopping rule holds or `max_trials` trials (failed ones included) have run."""
    import optuna
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    from snake_trl.studies.scores import score_serpenoid

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    config = SnakeConfig.from_preset("paper", num_joints=num_joints)
    storage = JournalStorage(JournalFileBackend(str(out / f"study_n{num_joints:02d}.log")))
    sampler = optuna.samplers.TPESampler(
        seed=seed,
        multivariate=True,
        n_startup_trials=len(first_trials(num_joints)),
    )
    name = f"frontier_n{num_joints:02d}_wide"
    if name in {s.study_name for s in storage.get_all_studies()}:  # adds nothing to the journal
        study = optuna.load_study(study_name=name, storage=storage, sampler=sampler)
    else:
        study = optuna.create_study(
            study_name=name, storage=storage, directions=["maximize", "minimize"], sampler=sampler
        )
    # The study starts from the first search's trials, or else from the earlier grid and the
    # named gaits; the stopping rule counts only the rounds after them. Each is one journal
    # entry, so a kill while they are written is finished on the next start.
    earlier = earlier_trials(storage, f"frontier_n{num_joints:02d}")
    start = earlier or first_trials(num_joints)
    if "first" not in study.user_attrs:
        complete = sum(t.state.name == "COMPLETE" for t in earlier) if earlier else len(start)
        study.set_user_attr("first", complete)
    for trial in start[len(study.trials) :]:
        if earlier:
            study.add_trial(trial)
        else:
            study.enqueue_trial(trial)

    def objective(trial):
        params = {k: trial.suggest_float(k, *FRONTIER_SPACE[k]) for k in FRONTIER_SPACE}
        score = score_serpenoid(config, **params, seeds=SEARCH_STARTS)
        for key, value in score.items():
            trial.set_user_attr(key, value)
        trial.set_constraint("missed_starts", 1.0 - score["reach_rate"])  # feasible: <= 0
        return score["speed_mps"], score["cost_of_transport"]

    def finished() -> list[dict]:
        return [
            {"num_joints": num_joints, "trial": t.number, **t.params, **t.user_attrs}
            for t in study.trials
            if t.state == optuna.trial.TrialState.COMPLETE
        ]

    first = study.user_attrs["first"]
    while True:
        rows = finished()
        moves = round_moves(rows, first, ROUND, WINDOW)
        ran = sum(t.state.is_finished() for t in study.trials)  # failed ones too
        if search_converged(moves) or ran >= max_trials:
            break
        left = ROUND - (len(rows) - first) % ROUND  # to the end of this round
        study.optimize(objective, n_trials=min(left, max_trials - ran))
        print(f"n={num_joints}: {len(finished())} trials", flush=True)
    return {"rows": rows, "moves": moves, "converged": search_converged(moves)}

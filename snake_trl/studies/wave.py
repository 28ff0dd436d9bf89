"""The travelling-wave gait family and its speed-cost-of-transport frontier.

A wave gait is the serpenoid ``(A, omega, phi)`` with a shape along the body: an amplitude
envelope and a lag profile (`snake_trl.sim.actions.wave_shape`, the config's ``amplitude_shape``
and ``phase_shape``). The searched family has the linear terms of both (`SPACE`: five numbers
in all with omega), or the linear and quadratic ones (`QUADRATIC_SPACE`, seven); with every
term zero it is the serpenoid.

The frontier is found one target speed at a time: CMA-ES (the ``cma`` package) minimises the
mean cost of transport over the search starts, subject to a mean speed within `SPEED_TOLERANCE`
of the target and every start reached (`penalized`). It searches the shape, A and phi; omega
follows from the speed (`tuned_omega`): each candidate is probed from the first start at the
search's starting omega, its omega scaled by the target over the probe's speed, and probed and
scaled once more, which lands most candidates within the tolerance. Every evaluation is
appended to a JSONL journal; a resumed search replays it through the same seeded CMA-ES, so
it asks for the same candidates and evaluates only those the journal lacks (`search_speed`).

Convergence rule (IPOP-CMA-ES): the starting gait (the serpenoid frontier's at that speed) is
scored first, so no wave point is above it; then CMA-ES runs until its own termination, its
step size below `TOLX` or its values' spread below `TOLFUN`, and restarts with twice the
population and a wider step (`RESTART_SIGMA`) from the same start. The search ends once
`MIN_RUNS` runs have ended so and it has spent at least `BUDGET` evaluations (the evolution
strategy's budget in frames), or at `MAX_EVALUATIONS`. The spread of the runs' best costs is the
reference's optimisation error.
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
QUADRATIC_SPACE = {**SPACE, "amplitude_curve": (-0.5, 0.5), "phase_curve": (-0.5, 0.5)}
"""`SPACE` and the quadratic Legendre terms of the envelope and of the lag."""
FAMILIES = {"linear": SPACE, "quadratic": QUADRATIC_SPACE}
OMEGA_RANGE = (0.05, 4.0)
TARGET_SPEEDS = (0.30, 0.35, 0.40, 0.50, 0.60)
SEARCH_STARTS = range(5)
POPSIZE = 8
SIGMA0, RESTART_SIGMA = 0.1, 0.25
"""CMA-ES's initial step size, in the ranges' unit cube: the first run's, and a restart's."""
TOLX, TOLFUN = 5e-3, 3e-4
"""A run's own termination: its step size in the unit cube (0.5% of each range), or the spread
of its values over its last generations (about 0.5% of a CoT of 0.065)."""
MIN_RUNS, BUDGET, MAX_EVALUATIONS = 2, 300, 1200
"""At least 2 runs ended by their own termination and 300 evaluations: an evaluation plays 7
episodes (2 probes and the 5 search starts), about 6,100 control steps at 0.35 m/s, so 300 are
about the 1.80M frames the evolution strategy of ``recipes/es_snake.py`` had over its 5 seeds
(the PPO residuals had 0.5-0.75M)."""


def _space(x) -> dict:
    by_size = {len(space): space for space in FAMILIES.values()}
    if len(x) not in by_size:
        raise ValueError(f"a wave search vector has {sorted(by_size)} entries, not {len(x)}")
    return by_size[len(x)]


def wave_gait(x, omega: float) -> dict:
    """The gait of search vector `x` (the values of `SPACE` or `QUADRATIC_SPACE`, in order) at
    `omega`: the `SnakeEnv` keyword arguments that play it."""
    _space(x)
    a, phi, a1, p1, *curves = (float(v) for v in x)  # curves: (a2, p2) or none
    return {
        "amplitude": a,
        "omega": float(omega),
        "phase_offset": phi,
        "amplitude_shape": [a1, *curves[:1]],
        "phase_shape": [p1, *curves[1:]],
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
    lows, highs = np.array(list(_space(x).values())).T
    return (np.asarray(x, dtype=float) - lows) / (highs - lows)


def from_unit(u) -> np.ndarray:
    lows, highs = np.array(list(_space(u).values())).T
    return lows + np.clip(u, 0.0, 1.0) * (highs - lows)


def _journal_key(rec: dict) -> tuple:
    return rec.get("run", 0), rec["generation"], rec["index"]


def search_speed(
    config: SnakeConfig,
    target_speed: float,
    x0,
    omega0: float,
    journal: Path,
    seed: int = 0,
    log=print,
) -> dict:
    """IPOP-CMA-ES for the least cost of transport at `target_speed` from the shape `x0` (a
    search vector of `SPACE` or `QUADRATIC_SPACE`) and omega `omega0`, journaled to `journal`
    (resumed from it). Returns the best feasible gait with its search score (None if none was
    feasible), each run's population, evaluations, best cost and why it stopped, the runs'
    spread, and whether the convergence rule held."""
    import cma

    journal = Path(journal)
    journal.parent.mkdir(parents=True, exist_ok=True)
    done = read_journal(journal, key=_journal_key)
    u0 = np.clip(to_unit(x0), 0.01, 0.99)
    best, evaluations, generations, runs = None, 0, 0, []

    def evaluate(key, u):
        nonlocal best, evaluations
        rec = done.get(key)
        if rec is None or not np.allclose(rec["u"], u, rtol=0, atol=1e-9):
            x = from_unit(u)
            gait = wave_gait(x, tuned_omega(config, x, omega0, target_speed))
            score = score_wave(config, gait, SEARCH_STARTS)
            value, feasible = penalized(score, target_speed)
            run, generation, index = key
            rec = {"run": run, "generation": generation, "index": index, "u": [float(v) for v in u]}
            rec.update(gait=gait, value=value, feasible=feasible, score=score)
            append_journal(journal, rec)
        evaluations += 1
        if rec["feasible"] and (best is None or rec["value"] < best["value"]):
            best = rec
        return rec

    start = evaluate((-1, 0, 0), u0)  # the starting gait itself, so no point is above it
    log(f"v*={target_speed:.2f} start: CoT {start['value']:.4f} (feasible: {start['feasible']})")
    ended = 0
    for run in range(64):
        if (ended >= MIN_RUNS and evaluations >= BUDGET) or evaluations >= MAX_EVALUATIONS:
            break
        popsize = POPSIZE * 2**run
        sigma0 = SIGMA0 if run == 0 else RESTART_SIGMA
        options = {"bounds": [0, 1], "popsize": popsize, "seed": seed + 1 + 1000 * run}
        options.update(verbose=-9, tolx=TOLX, tolfun=TOLFUN)
        options["maxfevals"] = MAX_EVALUATIONS - evaluations
        es = cma.CMAEvolutionStrategy(u0, sigma0, options)
        run_best, generation = math.inf, 0
        while not es.stop():
            candidates = es.ask()
            recs = [evaluate((run, generation, i), u) for i, u in enumerate(candidates)]
            values = [rec["value"] for rec in recs]
            es.tell(candidates, values)
            feasible = [rec["value"] for rec in recs if rec["feasible"]]
            run_best = min(run_best, *feasible) if feasible else run_best
            log(
                f"v*={target_speed:.2f} run {run} (population {popsize}) gen {generation}: "
                f"best feasible CoT {math.inf if best is None else best['value']:.4f}, this "
                f"generation's least {min(values):.4f}, step {es.sigma:.3g}"
            )
            generation += 1
        stops = sorted(es.stop())
        own = bool({"tolx", "tolfun", "tolfunhist", "tolstagnation", "tolflatfitness"} & set(stops))
        ended += own
        generations += generation
        runs.append(
            {
                "population": popsize,
                "sigma0": sigma0,
                "generations": generation,
                "evaluations": generation * popsize,
                "best": run_best if math.isfinite(run_best) else None,
                "stopped": ", ".join(stops),
            }
        )
    bests = [r["best"] for r in runs if r["best"] is not None]
    return {
        "target_speed": target_speed,
        "family": next(k for k, v in FAMILIES.items() if v is _space(u0)),
        "gait": None if best is None else best["gait"],
        "search": None if best is None else best["score"],
        "generations": generations,
        "evaluations": evaluations,
        "runs": runs,
        "spread": (max(bests) - min(bests)) if len(bests) > 1 else None,
        "converged": ended >= MIN_RUNS,
        "stopped": f"{ended} of {len(runs)} runs ended by CMA-ES's own termination, "
        f"{evaluations} evaluations",
    }


def journal_point(journal: Path, target_speed: float) -> dict | None:
    """The best feasible gait a search's journal holds so far, as a frontier point (the fields
    of `search_speed`'s result a study reads), marked not converged: a reference for studies
    while the search runs. None if no evaluation was feasible."""
    records = list(read_journal(Path(journal), key=_journal_key).values())
    feasible = [r for r in records if r["feasible"]]
    if not feasible:
        return None
    best = min(feasible, key=lambda r: r["value"])
    return {
        "target_speed": target_speed,
        "gait": best["gait"],
        "search": best["score"],
        "evaluations": len(records),
        "spread": None,
        "converged": False,
        "stopped": f"not ended: the best of {len(records)} evaluations journaled (run "
        f"{best.get('run', 0)}, generation {best['generation']}, candidate {best['index']})",
    }


def task_name(num_joints: int, speed: float, family: str = "linear") -> str:
    """The name of one frontier point's journal and result files."""
    return f"n{num_joints:02d}_v{speed:.2f}" + ("" if family == "linear" else f"_{family}")


def search_point(
    num_joints: int, speed: float, seed: int, out: Path, family: str, rescore: dict, log=print
) -> dict:
    """Search one point of the frontier (or resume its search) from the serpenoid frontier's
    gait nearest `speed`, with a flat shape; then score its best gait over each start set of
    `rescore` (name: starts). Journal and result go to `out` (`task_name`)."""
    from snake_trl.infra.files import read_json_object, write_json_atomic
    from snake_trl.studies.frontier import load_frontier

    config = SnakeConfig.from_preset("paper", num_joints=num_joints)
    start = min(load_frontier(num_joints), key=lambda p: abs(p["speed_mps"] - speed))
    x0 = [start["amplitude"], start["phase_offset"]] + [0.0] * (len(FAMILIES[family]) - 2)
    name = task_name(num_joints, speed, family)
    journal = Path(out) / f"search_{name}.jsonl"
    result = search_speed(
        config, speed, x0, start["omega"], journal, seed, lambda line: log(f"[{name}] {line}")
    )
    result["num_joints"] = num_joints
    result["x0"] = {"shape": x0, "omega": start["omega"]}
    path = Path(out) / f"result_{name}.json"
    old = read_json_object(path) or {}
    if result["gait"] is not None:
        for key, starts in rescore.items():
            same = old.get("gait") == result["gait"] and key in old  # re-scored already
            result[key] = old[key] if same else score_wave(config, result["gait"], starts)
    write_json_atomic(result, path)
    return result


def gather_frontier(command: str, out: Path, path: Path, starts: dict[str, range]) -> dict:
    """Every result file in `out` into `path` (``envs/wave_frontier.json``), with the command
    that remakes them all: `command` and the joint counts and speeds found. `starts` names the
    start sets the points were re-scored on."""
    import sys

    from snake_trl.infra.files import read_json_object, write_json_atomic

    data = {
        "_searched_over": f"starts {SEARCH_STARTS.start}-{SEARCH_STARTS.stop - 1}, reset noise "
        f"{RESET_NOISE} rad, mean speed within {SPEED_TOLERANCE:.0%} of the target",
        **{f"_{key}": f"starts {r.start}-{r.stop - 1}" for key, r in starts.items()},
    }
    for result_path in sorted(Path(out).glob("result_n*_v*.json")):
        result = read_json_object(result_path) or {}
        if not result:
            print(f"warning: {result_path} does not parse; skipped", file=sys.stderr)
            continue
        count = data.setdefault(str(result["num_joints"]), {})
        count[f"{result['target_speed']:.2f}"] = result
    counts = sorted(k for k in data if k.isdigit())
    speeds = sorted({v for k in counts for v in data[k]})
    data["_made_by"] = f"{command} --joints {','.join(counts)} --speeds {','.join(speeds)}"
    write_json_atomic(data, path)
    return data


def wave_frontier_data(path=None) -> dict:
    """The wave frontier file `path` (``envs/wave_frontier.json`` by default) as a mapping, or
    a `ValueError` naming a file that is not one."""
    from snake_trl.sim.config import preset_folder

    source = Path(path) if path else preset_folder().joinpath("wave_frontier.json")
    try:
        data = json.loads(source.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ValueError(f"wave frontier {str(source)!r} is not readable JSON ({err})") from None
    if not isinstance(data, dict):
        raise ValueError(
            f"wave frontier {str(source)!r} is not a frontier; accepted: a mapping of joint "
            "counts to points (recipes/frontier.py --family wave writes one)"
        )
    return data


def wave_frontier_counts(path=None) -> list[int]:
    """The joint counts ``envs/wave_frontier.json`` has a wave frontier for."""
    return sorted(int(k) for k in wave_frontier_data(path) if k.isdigit())


def search_error(points: list[dict]) -> float | None:
    """The wave frontier's optimisation error: the largest relative spread of a point's
    restarts' best costs (``spread`` over the least, `search`'s record). None when a point was
    searched before the restarts kept it: its error is not measured."""
    errors = []
    for point in points:
        bests = [r["best"] for r in point.get("runs", []) if r.get("best") is not None]
        if point.get("spread") is None or not bests:
            return None
        errors.append(point["spread"] / min(bests))
    return max(errors) if errors else None


def load_wave_frontier(num_joints: int, path=None) -> list[dict]:
    """The wave frontier of `num_joints` from ``envs/wave_frontier.json``: one point per target
    speed with its gait and scores, sorted by speed."""
    data = wave_frontier_data(path)
    counts = sorted(int(k) for k in data if k.isdigit())
    if num_joints not in counts:
        raise ValueError(
            f"num_joints={num_joints!r} has no wave frontier; accepted: {counts} "
            "(python recipes/frontier.py --family wave --joints N adds one)"
        )
    points = data[str(num_joints)]
    points = list(points.values()) if isinstance(points, dict) else None
    if points is None or not all(map(_is_point, points)):
        raise ValueError(
            f"wave frontier {str(path or 'envs/wave_frontier.json')!r}: its {num_joints}-joint "
            "points are not accepted; accepted: a mapping of speeds to points, each with a "
            "target_speed and a gait of amplitude, omega and phase_offset (or no gait)"
        )
    points = [p for p in points if p.get("gait")]
    return sorted(points, key=lambda p: p["target_speed"])


def _is_point(point) -> bool:
    """A frontier point a study can play: its target speed, and its gait's numbers (a point
    with no feasible gait has none)."""
    if not isinstance(point, dict) or not isinstance(point.get("target_speed"), (int, float)):
        return False
    gait = point.get("gait")
    return not gait or (
        isinstance(gait, dict)
        and all(
            isinstance(gait.get(k), (int, float)) for k in ("amplitude", "omega", "phase_offset")
        )
    )

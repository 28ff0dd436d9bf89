"""Learned gaits against the equation gaits at matched speed, chosen on one set of starts and
claimed on another.

Every gait, learned or equation, is played from the same perturbed starts (start ``k`` is the
first reset of ``SnakeEnv(seed=k, reset_noise=0.05)``): the selection starts
(`SELECTION_STARTS`, on which configurations and seeds are chosen) and the held-out starts
(`HELD_OUT_STARTS`, which no choice saw and on which every claim rests). The gaits are set
against each other at matched speed by `snake_trl.studies.compare`, with its paired-bootstrap
intervals over seeds and starts.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

from snake_trl.errors import ConfigError
from snake_trl.infra.grid import TRAINING_RECIPES
from snake_trl.infra.pool import process_pool
from snake_trl.infra.rundir import finished_seeds
from snake_trl.sim.keys import GAIT_PARAMETERS, SHAPE_PARAMETERS
from snake_trl.sim.starts import FIT_STARTS
from snake_trl.studies.compare import compare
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
    policy_starts,
)
from snake_trl.studies.stats import fmt_ci
from snake_trl.studies.wave import load_wave_frontier, search_error
from snake_trl.train.evolution import EIGHT_GAINS

SELECTION_STARTS = range(20)
HELD_OUT_STARTS = range(1000, 1020)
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
        settings = {json.dumps(_configuration(run), sort_keys=True) for run in runs}
        if len(settings) > 1:
            raise ConfigError(
                f"the seeds of {name} were trained with different settings; "
                "accepted: one configuration per sweep directory and preset"
            )
    return out


def _configuration(run: Path) -> dict:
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


DEFAULT_WAVE = "envs/wave_frontier.json"
"""The committed wave frontier (the package's preset folder), a study's reference by default."""
BASELINES = Path("artifacts/baselines")
"""``recipes/baselines.py``'s output, relative to the checkout."""


def references(config, speeds, cache, jobs=1, baselines: Path = BASELINES, wave_data=None):
    """The hand-tuned gait and the frontiers' gaits that span `speeds` (the wave frontier's from
    the file `wave_data`, `DEFAULT_WAVE` by default), over both start sets, those not yet cached
    played `jobs` at a time. On the selection starts,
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
    wave = [p["gait"] for p in load_wave_frontier(config.num_joints, wave_data)]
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


def _search_error_note(error: float | None, source: str) -> str:
    if error is None:
        why = (
            "its points were searched before restarts were kept"
            if source == DEFAULT_WAVE
            else "a point of it has no spread of finished restarts yet"
        )
        return (
            f"The wave frontier's optimisation error is not measured ({why}), so its ratios "
            "carry none."
        )
    return (
        f"The ratios to the wave frontier carry its optimisation error, the spread of its "
        f"search's restarts ({error:.1%}), in their upper ends."
    )


def matched_speed_table(summary: dict) -> str:
    source = summary.get("wave_frontier", DEFAULT_WAVE)
    note = _search_error_note(summary.get("wave_search_error"), source)
    note += "" if source == DEFAULT_WAVE else f" The wave frontier is {source}'s."
    lines = [
        "Held-out starts 1000-1019 (no choice saw them); mean [95% interval: a paired bootstrap "
        "over seeds and starts, widened to the Student-t interval over the seeds where that is "
        f"wider]. Bounds: time <= {HEADLINE_TIME:.3f}x and absolute power <= "
        f"{HEADLINE_POWER:.3f}x the hand-tuned gait's, met when the interval's upper end is "
        f"within. {note}",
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


SETS = dict(zip(("selection", "held_out"), START_SETS, strict=True))


def gain_table(summary: dict) -> str:
    """Each configuration's closed-loop gain (`paired_cot_ratio`) on the held-out starts, as
    Markdown rows under the matched-speed table."""
    lines = [
        "",
        "Each residual seed beside its open-loop equivalent (`snake_trl.studies.openloop`: its "
        f"mean correction over the wave phase, fitted on starts {FIT_STARTS.start}-"
        f"{FIT_STARTS.stop - 1}, played with no feedback), held-out starts; the gain is the "
        "policy's CoT over the equivalent's, start by start (below 1: the closed loop saves).",
        "",
        "| configuration | open-loop equivalent's CoT / wave frontier | policy / its open-loop "
        "equivalent |",
        "|---|---|---|",
    ]
    for name, both in summary["configurations"].items():
        s = both["held_out"]
        if "paired_cot_ratio" in s:
            ratio = fmt_ci(s["open_loop"]["cot_ratio_wave"], 3)
            lines.append(f"| {name} | {ratio} | {fmt_ci(s['paired_cot_ratio'], 3)} |")
    return "\n".join(lines) + "\n"


def base_gait(run: Path) -> dict | None:
    """The equation gait a run's corrections are added to (A, omega, phi and the wave shape of
    its config), where its action mode plays that whole gait (residual, smooth_residual);
    else None. With zero correction the run plays it: where its learning started."""
    from snake_trl.sim.actions import ACTION_MODES
    from snake_trl.sim.config import SnakeConfig
    from snake_trl.train.checkpoints import load_checkpoint

    kwargs = load_checkpoint(Path(run) / "last.pt")["env_kwargs"]
    if set(ACTION_MODES[kwargs.get("action_mode", "omega")].config_gait) != set(GAIT_PARAMETERS):
        return None
    config = SnakeConfig(**kwargs).to_dict()
    return {k: config[k] for k in GAIT_KEYS}


def _gait_key(gait: dict) -> tuple:
    return tuple(tuple(gait.get(k) or ()) if k in SHAPE_PARAMETERS else gait[k] for k in GAIT_KEYS)


def run_study(
    sweeps, out: Path, jobs: int = 1, baselines: Path = BASELINES, wave_data=None
) -> tuple:
    """Every finished run of `sweeps` (`configurations`), the references (`references`), the
    zero-correction gait of each residual configuration and the wave frontier's gaits alone,
    each over both start sets and set against the hand-tuned gait and both frontiers
    (`compare`; the wave frontier from the file `wave_data`, `DEFAULT_WAVE` by default);
    episodes cached in ``out/scores``. The configuration and seed are chosen on the selection
    starts: the lowest CoT ratio to the wave frontier among configurations of at least
    `MIN_SEEDS` seeds. Returns (summary, configurations, learned episodes, references)."""
    from snake_trl.sim.config import SnakeConfig, load_preset

    cache = Path(out) / "scores"
    configs = configurations(sweeps)
    config = SnakeConfig(**load_preset("paper"))
    tasks = [(run, starts) for runs in configs.values() for run in runs for starts in START_SETS]
    with process_pool(jobs) as pool:  # fill the score cache, one run at a time each
        list(pool.map(policy_starts, *zip(*tasks, strict=True), [cache] * len(tasks)))
    learned = {
        name: {which: [policy_starts(run, s, cache) for run in runs] for which, s in SETS.items()}
        for name, runs in configs.items()
    }
    speeds = [e["speed_mps"] for c in learned.values() for s in c["selection"] for e in s]
    refs = references(config, speeds, cache, jobs, baselines, wave_data)

    wave = load_wave_frontier(config.num_joints, wave_data)
    error = {"wave": search_error(wave)}  # the serpenoid frontier's: its rounds stopped moving

    def against(which: str, episodes: list[list[dict]]) -> dict:
        fronts = {k: refs[which][k] for k in ("serpenoid", "wave")}
        return compare(episodes, refs[which]["hand"][0], fronts, search_error=error)

    rows = {name: {w: against(w, sets[w]) for w in SETS} for name, sets in learned.items()}
    seen = [_gait_key(p["gait"]) for p in wave]  # their own rows follow
    for name, runs in configs.items():  # where each residual's learning started, once a gait
        gait = base_gait(runs[0])
        if gait is not None and _gait_key(gait) not in seen:
            seen.append(_gait_key(gait))
            both = play_gaits(config, [(gait, s) for s in START_SETS], cache, jobs)
            rows[f"{name}: its equation gait, zero correction"] = {
                w: against(w, [e]) for w, e in zip(SETS, both, strict=True)
            }
    for k, point in enumerate(wave):  # the references alone
        rows[f"wave gait at {point['target_speed']:.2f} m/s, no learning"] = {
            w: against(w, [refs[w]["wave"][k]]) for w in SETS
        }
    # a configuration of fewer seeds than a claim needs is shown, never chosen: its mean over
    # a lucky few would win the choice by having fewer seeds
    eligible = [k for k in configs if len(configs[k]) >= MIN_SEEDS] or list(configs)
    chosen = min(eligible, key=lambda k: rows[k]["selection"]["cot_ratio_wave"]["mean"])
    per_seed = rows[chosen]["selection"]["cot_ratio_wave"]["per_seed"]
    best_run = configs[chosen][min(range(len(per_seed)), key=per_seed.__getitem__)]
    summary = {"configurations": rows, "chosen": {"configuration": chosen, "run": str(best_run)}}
    summary["wave_search_error"] = error["wave"]
    summary["wave_frontier"] = str(wave_data or DEFAULT_WAVE)
    return summary, configs, learned, refs

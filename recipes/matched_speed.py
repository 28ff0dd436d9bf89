"""Learned gaits against the serpenoid and wave frontiers at matched speed, on held-out starts.

    python recipes/matched_speed.py artifacts/wave_learning/residual_v035 \\
        --out artifacts/wave_learning --best-out artifacts/energy_saving/best

Every finished run in the sweep directories is a seed of its configuration. Each seed's final
deterministic policy, the hand-tuned gait (``recipes/baselines.py``'s pick, chosen on starts
0-19), the serpenoid frontier's gaits near the learned speeds (``envs/serpenoid_frontier.json``)
and the wave frontier's (``envs/wave_frontier.json``) are played from the selection starts
0-19 and the held-out starts 1000-1019 (`snake_trl.studies.matched`). The best configuration and its
best seed are chosen on the selection starts (lowest CoT ratio to the wave frontier); every
number claimed is from the held-out starts, with paired-bootstrap 95% intervals.

Writes to --out: ``summary.json`` (both start sets, every configuration), ``table.md`` and
``matched_speed.png``; episodes are cached in ``--out/scores/``. --best-out gets the chosen
seed's files and its held-out scores.
"""

from __future__ import annotations

import argparse
import json
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

from snake_trl.infra.files import write_json_atomic, write_text_atomic
from snake_trl.infra.rundir import copy_run
from snake_trl.sim.config import SnakeConfig
from snake_trl.sim.presets import load_preset
from snake_trl.studies.frontier import load_frontier
from snake_trl.studies.matched import (
    HELD_OUT_STARTS,
    SELECTION_STARTS,
    compare,
    configurations,
    fmt,
    gait_starts,
    policy_starts,
)
from snake_trl.studies.paper import HEADLINE_POWER, HEADLINE_TIME
from snake_trl.studies.records import baseline_episodes
from snake_trl.studies.wave import load_wave_frontier
from snake_trl.train.loop import run_recipe

GAIT = ("amplitude", "omega", "phase_offset")
SHAPE = ("amplitude_shape", "phase_shape")
TIME_BOUND, POWER_BOUND = HEADLINE_TIME, HEADLINE_POWER
START_SETS = (SELECTION_STARTS, HELD_OUT_STARTS)


def bracket(front: list[dict], speeds: list[float], margin: float = 0.05) -> list[dict]:
    """The frontier's gaits (sorted by speed) that span `speeds` with `margin` to spare: from the
    last one below the slowest to the first one above the fastest."""
    front = sorted(front, key=lambda p: p["speed_mps"])
    low, high = (1 - margin) * min(speeds), (1 + margin) * max(speeds)
    first = max([i for i, p in enumerate(front) if p["speed_mps"] <= low], default=0)
    last = min([i for i, p in enumerate(front) if p["speed_mps"] >= high], default=len(front) - 1)
    return front[first : last + 1]


def references(config, speeds, cache):
    """The hand-tuned gait and the frontiers' gaits that span `speeds`, over both start sets.
    On the selection starts, ``recipes/baselines.py``'s episodes serve where it played a gait."""
    played = baseline_episodes(Path("artifacts/baselines/gaits"), len(SELECTION_STARTS))
    hand = played[("hand", config.num_joints)][0]
    known = {
        tuple(g[k] for k in GAIT): g["episodes"]
        for g in [hand, *played.get(("frontier", config.num_joints), [])]
    }
    serpenoid = bracket(load_frontier(config.num_joints), speeds)
    wave = [p["gait"] for p in load_wave_frontier(config.num_joints)]
    gaits = {"hand": [{k: hand[k] for k in GAIT}], "serpenoid": serpenoid, "wave": wave}

    def episodes(gait, starts):
        key = tuple(gait[k] for k in GAIT)
        if starts == SELECTION_STARTS and not gait.get("amplitude_shape") and key in known:
            return known[key]
        return gait_starts(
            config, {k: gait[k] for k in (*GAIT, *SHAPE) if k in gait}, starts, cache
        )

    return {
        which: {name: [episodes(g, starts) for g in group] for name, group in gaits.items()}
        for which, starts in (("selection", SELECTION_STARTS), ("held_out", HELD_OUT_STARTS))
    }


def meets(s: dict) -> bool:
    """The paper's headline on intervals: every start reached and both upper ends in bounds."""
    return (
        s["reached"]["low"] == 1.0
        and s["time_ratio"]["high"] <= TIME_BOUND
        and s["power_ratio"]["high"] <= POWER_BOUND
    )


def table(summary: dict) -> str:
    lines = [
        "Held-out starts 1000-1019 (no choice saw them); mean [95% paired-bootstrap interval] "
        f"over seeds and starts. Bounds: time <= {TIME_BOUND:.3f}x and absolute power <= "
        f"{POWER_BOUND:.3f}x the hand-tuned gait's, met when the interval's upper end is within.",
        "",
        "| configuration | seeds | speed (m/s) | CoT | CoT / serpenoid frontier "
        "| CoT / wave frontier | time / hand-tuned | abs power / hand-tuned | meets bounds |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name, both in summary["configurations"].items():
        s = both["held_out"]
        cells = [fmt(s["speed_mps"]), fmt(s["cost_of_transport"])]
        for front in ("serpenoid", "wave"):
            ratio = s[f"cot_ratio_{front}"]
            notes = [f"{ratio['outside']} outside its speeds"] * bool(ratio["outside"])
            notes += [f"{ratio['at_end']} at its end point, within 3%"] * bool(ratio["at_end"])
            note = f" ({'; '.join(notes)})" if notes else ""
            cells.append(fmt(ratio) + note)
        cells += [fmt(s["time_ratio"]), fmt(s["power_ratio"]), "yes" if meets(s) else "no"]
        lines.append(f"| {name} | {s['seeds']} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def figure(summary: dict, fronts: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from snake_trl.infra.files import save_figure
    from snake_trl.studies.matched import metric_array

    fig, ax = plt.subplots(figsize=(7.5, 5))
    for name, style in (("serpenoid", "k.-"), ("wave", "b.--")):
        points = sorted(
            (metric_array(e, "speed_mps").mean(), metric_array(e, "cost_of_transport").mean())
            for e in fronts[name]
        )
        ax.plot(*zip(*points, strict=True), style, label=f"{name} frontier (held-out starts)")
    for name, both in summary["configurations"].items():
        s = both["held_out"]
        x, y = s["speed_mps"], s["cost_of_transport"]
        ax.errorbar(
            x["mean"],
            y["mean"],
            xerr=[[x["mean"] - x["low"]], [x["high"] - x["mean"]]],
            yerr=[[y["mean"] - y["low"]], [y["high"] - y["mean"]]],
            fmt="o",
            capsize=3,
            label=name,
        )
    ax.set(xlabel="speed (m/s)", ylabel="cost of transport", title="held-out starts 1000-1019")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path)


def main(argv):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sweeps", type=Path, nargs="+", help="sweep directories")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--best-out", type=Path, help="copy the chosen seed here")
    parser.add_argument("--jobs", type=int, default=2, help="runs scored at once")
    args = parser.parse_args(argv)
    if args.jobs < 1:
        parser.error(f"--jobs={args.jobs}; accepted: an integer >= 1")
    for sweep in args.sweeps:
        if not sweep.is_dir():
            parser.error(f"sweep {str(sweep)!r} is not a directory")
    if args.out.exists() and not args.out.is_dir():
        parser.error(f"--out {str(args.out)!r} is a file; accepted: a directory")
    cache = args.out / "scores"
    configs = configurations(args.sweeps)
    if not configs:
        parser.error(f"no finished runs in {', '.join(map(str, args.sweeps))}")
    config = SnakeConfig(**load_preset("paper"))
    tasks = [(run, starts) for runs in configs.values() for run in runs for starts in START_SETS]
    with ProcessPoolExecutor(args.jobs) as pool:  # fill the score cache, one run at a time each
        list(pool.map(policy_starts, *zip(*tasks, strict=True), [cache] * len(tasks)))
    learned = {
        name: {
            which: [policy_starts(run, starts, cache) for run in runs]
            for which, starts in zip(("selection", "held_out"), START_SETS, strict=True)
        }
        for name, runs in configs.items()
    }
    speeds = [e["speed_mps"] for c in learned.values() for s in c["selection"] for e in s]
    refs = references(config, speeds, cache)
    summary = {"command": "python recipes/matched_speed.py " + " ".join(argv), "configurations": {}}
    for name, sets in learned.items():
        summary["configurations"][name] = {
            which: compare(
                sets[which],
                refs[which]["hand"][0],
                {k: refs[which][k] for k in ("serpenoid", "wave")},
            )
            for which in sets
        }
        print(name, json.dumps(summary["configurations"][name]["held_out"]["cot_ratio_wave"]))
    for k, point in enumerate(load_wave_frontier(config.num_joints)):  # the references alone
        summary["configurations"][f"wave gait at {point['target_speed']:.2f} m/s, no learning"] = {
            which: compare(
                [refs[which]["wave"][k]],
                refs[which]["hand"][0],
                {f: refs[which][f] for f in ("serpenoid", "wave")},
            )
            for which in ("selection", "held_out")
        }
    chosen = min(
        configs,
        key=lambda k: summary["configurations"][k]["selection"]["cot_ratio_wave"]["mean"],
    )
    per_seed = summary["configurations"][chosen]["selection"]["cot_ratio_wave"]["per_seed"]
    best_run = configs[chosen][min(range(len(per_seed)), key=per_seed.__getitem__)]
    summary["chosen"] = {"configuration": chosen, "run": str(best_run)}
    write_json_atomic(summary, args.out / "summary.json")
    text = table(summary)
    write_text_atomic(text, args.out / "table.md")
    figure(summary, refs["held_out"], args.out / "matched_speed.png")
    if args.best_out is not None:
        index = configs[chosen].index(best_run)
        scores = {
            "configuration": chosen,
            "run": str(best_run),
            "selection_cot_ratio_wave": per_seed[index],
            "held_out_episodes": learned[chosen]["held_out"][index],
        }
        copy_run(best_run, args.best_out, scores)
        print(f"chosen on the selection starts: {chosen}, {best_run.name} -> {args.best_out}")
    print(text)


if __name__ == "__main__":
    run_recipe(main, sys.argv[1:])

"""The energy study: learned gaits against the equation-gait frontier, at matched speed, over
perturbed starts (``recipes/energy_saving.py`` is its command).

Every finished run in the sweep directories is a seed of its configuration (the run name without
``__s<seed>``). Its final deterministic policy is played from the perturbed starts
``k = 0..starts-1`` (`snake_trl.studies.scores.run_scores`), the starts the baselines' equation
gaits were played from. A seed's value is its mean over the starts; a configuration's is the
mean over seeds with a 95% Student-t interval. The references are the report's: the hand-tuned
gait, and the 17-joint frontier re-scored over the same starts, against which each seed's cost
of transport is set at its own speed.
"""

from __future__ import annotations

import json
from pathlib import Path

from snake_trl.errors import ConfigError
from snake_trl.infra.files import write_csv_atomic, write_json_atomic, write_text_atomic
from snake_trl.infra.rundir import copy_run, read_eval
from snake_trl.infra.status import attempts_of, read_status
from snake_trl.sim.actions import ACTION_MODES
from snake_trl.sim.config import SnakeConfig
from snake_trl.sim.keys import GAIT_METRICS, GAIT_PARAMETERS
from snake_trl.sim.metrics import SPEED_TOLERANCE, summarize_starts
from snake_trl.sim.starts import RESET_NOISE
from snake_trl.studies.frontier import frontier_cot
from snake_trl.studies.matched import configurations
from snake_trl.studies.paper import HEADLINE_POWER, HEADLINE_TIME
from snake_trl.studies.plots import energy_frontier_figure, learning_curves
from snake_trl.studies.records import baseline_episodes, reference_front
from snake_trl.studies.scores import gait_starts, run_scores
from snake_trl.studies.stats import fmt_ci, mean_ci

TARGET_SPEEDS = (0.30, 0.35, 0.50)


KEYS = tuple(GAIT_METRICS)


def seed_row(config: str, run: Path, summary: dict, hand: dict, front: list) -> dict:
    """One seed: its means over the starts, its frontier ratio and the acceptance check."""
    row = {"configuration": config, "run": run.name, "reach_rate": summary["reach_rate"]}
    row.update({k: summary[k] for k in KEYS})
    row["frontier_cot"] = frontier_cot(summary["speed_mps"], front)
    row["cot_ratio"] = summary["cost_of_transport"] / row["frontier_cot"]
    row["time_ratio"] = summary["time_to_target_s"] / hand["time_to_target_s"]
    row["power_ratio"] = summary["mean_abs_power_w"] / hand["mean_abs_power_w"]
    row["meets_bounds"] = bool(
        summary["reach_rate"] == 1.0
        and row["time_ratio"] <= HEADLINE_TIME
        and row["power_ratio"] <= HEADLINE_POWER
    )
    return row


def config_summary(rows: list[dict]) -> dict:
    out = {"seeds": len(rows), "seeds_meeting_bounds": sum(r["meets_bounds"] for r in rows)}
    for key in (*KEYS, "reach_rate", "cot_ratio", "time_ratio", "power_ratio"):
        out[key] = mean_ci([r[key] for r in rows])
    return out


def training_cost(runs: list[Path]) -> dict:
    """Frames per run and wall-clock minutes per run (from the sweep's ``status.json``)."""
    frames = [read_eval(run)["frames"] for run in runs]
    # the last attempt's seconds, as status.json's own "seconds" records them (None: not timed)
    seconds = [
        (attempts_of(read_status(run)) or [{"seconds": None}])[-1]["seconds"] for run in runs
    ]
    minutes = [s / 60 for s in seconds if s is not None]  # None: an attempt not timed
    return {"frames_per_run": max(frames), "minutes_per_run": mean_ci(minutes)}


def base_gait(run: Path, starts: int, cache: Path) -> dict | None:
    """The equation gait alone (zero correction) of a run in a mode that plays its config's
    whole gait (residual, smooth_residual), over the same starts: where its learning started.
    Its episodes are cached in `cache` (`studies.scores.gait_starts`)."""
    from snake_trl.train.checkpoints import load_checkpoint

    kwargs = load_checkpoint(run / "last.pt")["env_kwargs"]
    if set(ACTION_MODES[kwargs.get("action_mode", "omega")].config_gait) != set(GAIT_PARAMETERS):
        return None
    config = SnakeConfig(**kwargs)
    gait = {k: config.to_dict()[k] for k in GAIT_PARAMETERS}
    shape = {k: list(getattr(config, k)) for k in ("amplitude_shape", "phase_shape")}
    episodes = gait_starts(config, {**gait, **shape}, range(starts), cache)
    return {**gait, **summarize_starts(episodes)}


def table(hand: dict, summaries: dict, front: list, starts: int) -> str:
    gait = f"A {hand['amplitude']:g}, omega {hand['omega']:g}, phi {hand['phase_offset']:g}"
    lines = [
        f"Hand-tuned serpenoid ({gait}) over the same {starts} starts: "
        f"{hand['time_to_target_s']:.2f} s, {hand['speed_mps']:.3f} m/s, "
        f"{hand['mean_abs_power_w']:.2f} W absolute, CoT {hand['cost_of_transport']:.3f}. "
        f"Required per seed: reach every start, time <= {HEADLINE_TIME:.3f}x "
        f"({HEADLINE_TIME * hand['time_to_target_s']:.2f} s), absolute power <= "
        f"{HEADLINE_POWER:.3f}x "
        f"({HEADLINE_POWER * hand['mean_abs_power_w']:.2f} W).",
        "",
        "| configuration | seeds | meet bounds | time (s) | speed (m/s) | abs power (W) "
        "| CoT | CoT / frontier |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, s in summaries.items():
        lines.append(
            f"| {name} | {s['seeds']} | {s['seeds_meeting_bounds']} | "
            + " | ".join(
                fmt_ci(s[k], d, positive=True)
                for k, d in (
                    ("time_to_target_s", 2),
                    ("speed_mps", 3),
                    ("mean_abs_power_w", 2),
                    ("cost_of_transport", 3),
                    ("cot_ratio", 3),
                )
            )
            + " |"
        )
        base = s.get("base_gait")
        if base:
            ratio = base["cost_of_transport"] / frontier_cot(base["speed_mps"], front)
            lines.append(
                f"| ↳ its equation gait, zero correction | – | – | "
                f"{base['time_to_target_s']:.2f} | {base['speed_mps']:.3f} | "
                f"{base['mean_abs_power_w']:.2f} | {base['cost_of_transport']:.3f} | "
                f"{ratio:.3f} |"
            )
    lines += ["", "Training cost per run (wall-clock minutes on this machine, mean [95% CI]):", ""]
    lines += [
        f"- {name}: {s['frames_per_run']:,} frames, "
        f"{fmt_ci(s['minutes_per_run'], 1, positive=True)} min"
        for name, s in summaries.items()
        if "frames_per_run" in s
    ]
    lines += [
        "",
        f"At the target speeds (a configuration counts within {SPEED_TOLERANCE:.0%} of the speed, "
        "the tolerance every frontier point was searched with):",
        "",
        "| target speed (m/s) | frontier CoT | best learned configuration | its CoT "
        "| CoT / frontier | abs power (W) |",
        "|---|---|---|---|---|---|",
    ]
    for v in TARGET_SPEEDS:
        near = {
            k: s
            for k, s in summaries.items()
            if abs(s["speed_mps"]["mean"] - v) <= SPEED_TOLERANCE * v
        }
        best = min(near, key=lambda k: near[k]["cost_of_transport"]["mean"], default=None)
        cells = [f"none within {SPEED_TOLERANCE:.0%}", "–", "–", "–"]
        if best is not None:
            s = near[best]
            cells = [
                best,
                fmt_ci(s["cost_of_transport"], 3, positive=True),
                fmt_ci(s["cot_ratio"], 3, positive=True),
                fmt_ci(s["mean_abs_power_w"], 2, positive=True),
            ]
        lines.append(f"| {v:.2f} | {frontier_cot(v, front):.3f} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def pick_best(rows: list[dict], summaries: dict) -> dict | None:
    """The seed to commit as the energy-saving gait: from the configuration with the most seeds
    within the bounds (then the lowest mean CoT), its seed within the bounds of lowest CoT."""
    ranked = sorted(
        summaries,
        key=lambda k: (
            -summaries[k]["seeds_meeting_bounds"],
            summaries[k]["cost_of_transport"]["mean"],
        ),
    )
    for name in ranked:
        seeds = [r for r in rows if r["configuration"] == name and r["meets_bounds"]]
        if seeds:
            return min(seeds, key=lambda r: r["cost_of_transport"])
    return None


def copy_best(best: dict, run: Path, data: dict, hand: dict, out: Path):
    """The run's files, and its scores over the starts beside the hand-tuned gait's."""
    scores = {"run": str(run), **best, "episodes": data["episodes"], "hand_tuned": hand}
    copy_run(run, out, scores)


def run_study(
    sweeps: list[Path], out: Path, starts: int, baselines: Path, best_out: Path | None, command: str
) -> str:
    """Score every finished run of `sweeps` and write to `out`: ``scores.csv`` (one row per run
    and start), ``summary.json`` (per seed and per configuration, with the bounds' check),
    ``table.md``, ``frontier_comparison.png`` and ``learning_curves.png``; copy the best seed
    within the bounds to `best_out` (`pick_best`). Returns the table."""
    gaits = baseline_episodes(baselines / "gaits", starts)
    if ("hand", 17) not in gaits:
        raise ConfigError(
            f"--baselines {baselines} has no 17-joint hand-tuned gait played from {starts} "
            f"starts; accepted: the output of python recipes/baselines.py --starts {starts} "
            f"--out {baselines}"
        )
    out.mkdir(parents=True, exist_ok=True)  # once the inputs are known to be good
    hand_gait = gaits[("hand", 17)][0]
    hand = {k: hand_gait[k] for k in GAIT_PARAMETERS} | summarize_starts(hand_gait["episodes"])
    front, _ = reference_front(gaits, 17)
    rows, scores, summaries, played = [], [], {}, {}
    configs = configurations(sweeps)
    for name, runs in configs.items():
        seeds = []
        for run in runs:
            data = run_scores(run, out / "scores", starts)
            played[name, run.name] = run, data
            summary = summarize_starts(data["episodes"])
            seeds.append(seed_row(name, run, summary, hand, front))
            scores += [
                {"configuration": name, "run": run.name, "start": k}
                | {key: e[key] for key in ("reached", *KEYS)}
                for k, e in enumerate(data["episodes"])
            ]
            numbers = {k: round(v, 3) for k, v in summary.items() if isinstance(v, float)}
            print(f"{name} {run.name}: {json.dumps(numbers)}")
        rows += seeds
        summaries[name] = config_summary(seeds)
        if all(read_status(run) for run in runs):
            summaries[name].update(training_cost(runs))
        base = base_gait(runs[0], starts, out / "scores")
        if base is not None:
            summaries[name]["base_gait"] = base

    write_json_atomic(
        {
            "command": command,
            "starts": starts,
            "reset_noise": RESET_NOISE,
            "hand_tuned": hand,
            "frontier": "re-scored" if gaits.get(("frontier", 17)) else "searched",
            "bounds": {"time_ratio": HEADLINE_TIME, "power_ratio": HEADLINE_POWER},
            "seeds": rows,
            "configurations": summaries,
        },
        out / "summary.json",
    )
    write_csv_atomic(scores, out / "scores.csv")
    best = pick_best(rows, summaries)
    if best_out is not None and best is not None:
        run, data = played[best["configuration"], best["run"]]
        copy_best(best, run, data, hand, best_out)
        print(f"best: {best['configuration']} {best['run']} -> {best_out}")
    text = table(hand, summaries, front, starts)
    write_text_atomic(text, out / "table.md")
    energy_frontier_figure(hand, summaries, front, out / "frontier_comparison.png")
    learning_curves(configs, out / "learning_curves.png")
    return text

"""Does a horizon that spans the gait cycle make PPO's residual on the wave gait cheaper?

    python experiments/horizon.py artifacts/deep_rl/horizon/gamma0.95 \\
        artifacts/deep_rl/residual/pink artifacts/deep_rl/horizon/gamma0.9975 \\
        artifacts/deep_rl/horizon/gamma0.995_repeat2 --out artifacts/deep_rl/horizon

Each sweep directory is one horizon, read from its runs' ``eval.json`` (``loss.gamma`` and the
env's ``action_repeat`` as decisions and seconds). Every seed's final deterministic policy is
played from the selection starts 0-19 only, as an ablation chooses a setting and so must not
look at the held-out starts, and set against the wave frontier at its own speed
(`snake_trl.studies.compare.compare`: mean over seeds, paired-bootstrap 95% interval). Beside it,
the training episodes' cost of transport over each run's last 20% of frames: what the policy
paid with its exploration noise. Writes ``--out/table.md`` and ``--out/summary.json``; episodes
are cached in ``--out/scores/``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from snake_trl.cli import dir_arg, parse_args, run_recipe
from snake_trl.infra.files import write_json_atomic, write_text_atomic
from snake_trl.infra.rundir import read_eval, read_scalar
from snake_trl.sim.config import SnakeConfig, load_preset
from snake_trl.studies.compare import compare
from snake_trl.studies.matched import SELECTION_STARTS, configurations, references
from snake_trl.studies.scores import policy_starts
from snake_trl.studies.stats import fmt_ci, mean_ci


def training_cot(run: Path, share: float = 0.2) -> float:
    """The mean CoT of the run's training episodes over its last `share` of frames."""
    rows = read_scalar(run, "train/cost_of_transport")
    late = rows[rows[:, 0] >= (1 - share) * rows[:, 0].max(), 1]
    return float(np.mean(late[np.isfinite(late)]))


def main(argv):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sweeps", type=Path, nargs="+", help="one sweep directory per horizon")
    parser.add_argument("--out", type=dir_arg, required=True)
    parser.add_argument("--jobs", type=int, default=1, help="reference gaits played at once")
    args = parse_args(parser, argv)
    for sweep in args.sweeps:
        if not sweep.is_dir():
            parser.error(f"sweep {str(sweep)!r} is not a directory")
    configs = configurations(args.sweeps)
    if not configs:
        parser.error(f"no finished runs in {', '.join(map(str, args.sweeps))}")
    cache = args.out / "scores"
    learned = {
        name: [policy_starts(run, SELECTION_STARTS, cache) for run in runs]
        for name, runs in configs.items()
    }
    speeds = [e["speed_mps"] for seeds in learned.values() for s in seeds for e in s]
    refs = references(SnakeConfig(**load_preset("paper")), speeds, cache, args.jobs)["selection"]
    summary = {"command": "python experiments/horizon.py " + " ".join(argv), "horizons": {}}
    lines = [
        "| sweep | seeds | gamma | decision (s) | horizon: decisions, s | speed (m/s) | "
        "CoT / wave frontier, starts 0-19 | per seed | training CoT, last 20% of frames |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for name, runs in configs.items():
        horizon = read_eval(runs[0])["horizon"]
        result = compare(learned[name], refs["hand"][0], {"wave": refs["wave"]})
        train = mean_ci([training_cot(run) for run in runs])
        summary["horizons"][name] = {"horizon": horizon, **result, "training_cot": train}
        ratio = result["cot_ratio_wave"]
        lines.append(
            f"| {name.split('/')[0]} | {len(runs)} | {horizon['gamma']} | "
            f"{horizon['step_s']:.3f} | {horizon['decisions']:.0f}, {horizon['seconds']:.1f} | "
            f"{fmt_ci(result['speed_mps'], 3)} | {fmt_ci(ratio, 3)} | "
            f"{', '.join(f'{v:.3f}' for v in ratio['per_seed'])} | {fmt_ci(train, 3)} |"
        )
    text = "\n".join(lines) + "\n"
    write_json_atomic(summary, args.out / "summary.json")
    write_text_atomic(text, args.out / "table.md")
    print(text)


if __name__ == "__main__":
    sys.exit(run_recipe(main, sys.argv[1:]))

"""Does collecting during the update change what PPO or TRPO learns? Seeds of each lag, compared.

    python recipes/sweep.py --out artifacts/studies/policy_lag/lag0 --recipes ppo_snake \\
        --seeds 0-2 env.num_workers=2
    python recipes/sweep.py --out artifacts/studies/policy_lag/lag1 --recipes ppo_snake \\
        --seeds 0-2 env.num_workers=2 collector.policy_lag=1
    python experiments/policy_lag.py --out artifacts/studies/policy_lag

The same with ``--recipes trpo_snake`` into ``artifacts/studies/policy_lag_trpo`` asks it of TRPO.

``collector.policy_lag=1`` collects each batch while the update runs on the one before
(`snake_trl.train.collection.Batches`), so every batch comes from the policy one update behind.
Each finished run of ``<out>/lag0`` and ``<out>/lag1`` is scored by its final policy over
``--starts`` perturbed starts (`snake_trl.studies.records.run_record`, cached in
``<out>/scores``). Per lag: the mean and 95% interval over seeds of each gait metric and of the
training return over the last fifth of the frames; the difference of the lags with its Welch
interval; and whether the lagged mean lies within the synchronous seeds' spread (their mean
+- one standard deviation). Writes ``<out>/README.md``, ``summary.json`` and ``curves.png``
(the training return, mean +- std over seeds, `snake_trl.studies.plots.reward_curves`). The
training seconds are the runs' own (``charts/*``); benchmarks/training_speed.py measures speed
on an idle machine.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from snake_trl.cli import parse_args, path_arg, run_recipe

ARMS = {"lag0": "policy lag 0 (synchronous)", "lag1": "policy lag 1 (collect during update)"}
METRICS = {  # summary key: (label, digits)
    "late_return": ("training return, last fifth", 1),
    "time_to_target_s": ("time to target (s)", 2),
    "speed_mps": ("speed (m/s)", 3),
    "mean_abs_power_w": ("mean absolute power (W)", 2),
    "cost_of_transport": ("cost of transport", 3),
    "train_s": ("training loop (s)", 0),
}


def compare(arms: dict[str, list[dict]]) -> dict:
    """Per metric: each arm's interval over seeds, the difference lag1 - lag0 (Welch) and
    whether the lagged mean lies within the synchronous mean +- one seed std."""
    from snake_trl.studies.stats import mean_ci, welch_diff

    out = {}
    for key in METRICS:
        sync, lag = ([r[key] for r in arms[a]] for a in ARMS)
        base = mean_ci(sync)
        lagged = mean_ci(lag)
        out[key] = {
            "lag0": base,
            "lag1": lagged,
            "difference": welch_diff(lag, sync),
            "within_spread": bool(abs(lagged["mean"] - base["mean"]) <= base["std"]),
        }
    return out


def readme(summary: dict, command: str) -> str:
    from snake_trl.studies.stats import fmt_ci

    seeds = {a: len(summary["runs"][a]) for a in ARMS}
    lines = [
        f"# Policy lag: {summary['algorithm']} collecting during its update, against the "
        "synchronous recipe",
        "",
        f"Made by `{command}` from the sweeps in `lag0/` and `lag1/` (their commands are in "
        "`experiments/policy_lag.py`). Seeds: "
        + ", ".join(f"{ARMS[a]}: {seeds[a]}" for a in ARMS)
        + f". Gait metrics: each final policy's mean over {summary['starts']} perturbed starts.",
        "",
        "| metric | " + " | ".join(ARMS.values()) + " | lag 1 - lag 0 (95% Welch) | "
        "within the synchronous spread |",
        "|---|---|---|---|---|",
    ]
    for key, (label, digits) in METRICS.items():
        row = summary["metrics"][key]
        diff = row["difference"]
        cells = [fmt_ci(row[a], digits) for a in ARMS]
        change = (
            f"{diff['diff']:+.{digits}f} [{diff['low']:+.{digits}f}, {diff['high']:+.{digits}f}]"
        )
        lines.append(f"| {label} | {' | '.join(cells)} | {change} | {row['within_spread']} |")
    lines += [
        "",
        "Within the spread: the lagged mean lies within the synchronous seeds' mean +- one "
        "standard deviation. The training seconds are each run's collection plus update time; "
        "these runs shared the machine with other jobs, so speed is measured by "
        "`benchmarks/training_speed.py`, not here.",
        "",
        "![learning curves](curves.png)",
        "",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    from snake_trl.infra.files import write_json_atomic, write_text_atomic
    from snake_trl.studies.curves import late_mean
    from snake_trl.studies.plots import reward_curves
    from snake_trl.studies.records import finished_runs, run_record

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=path_arg, default=Path("artifacts/studies/policy_lag"))
    parser.add_argument("--starts", type=int, default=20, help="perturbed starts per policy")
    args = parse_args(parser, argv)
    if args.starts < 2:
        parser.error(f"--starts={args.starts}; accepted: an integer >= 2")
    runs = {a: finished_runs(args.out / a) for a in ARMS}
    if min(len(r) for r in runs.values()) < 2:
        parser.error(
            f"{args.out}: finished runs "
            + ", ".join(f"{a}: {len(r)}" for a, r in runs.items())
            + "; accepted: at least 2 of each lag (run the sweeps above)"
        )
    arms = {}
    for arm, dirs in runs.items():
        arms[arm] = []
        for run in dirs:
            record = run_record(run, args.out / "scores", args.starts)
            arms[arm].append({**record, "late_return": late_mean(run)})
    recipes = sorted({Path(r["run"]).name.split("__")[0] for rs in arms.values() for r in rs})
    summary = {
        "algorithm": " and ".join(r.removesuffix("_snake").upper() for r in recipes),
        "starts": args.starts,
        "runs": {a: [r["run"] for r in rs] for a, rs in arms.items()},
        "per_run": {
            a: [{k: r[k] for k in ("run", "seed", *METRICS)} for r in rs] for a, rs in arms.items()
        },
        "metrics": compare(arms),
    }
    command = f"python experiments/policy_lag.py --out {args.out} --starts {args.starts}"
    write_json_atomic(summary, args.out / "summary.json")
    reward_curves({ARMS[a]: runs[a] for a in ARMS}, args.out / "curves.png", goal=None)
    write_text_atomic(readme(summary, command), args.out / "README.md")
    print(readme(summary, command))
    return 0


if __name__ == "__main__":
    sys.exit(run_recipe(main, sys.argv[1:]))

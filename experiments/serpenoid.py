"""Roll out the hand-tuned serpenoid equation controller once and print its metrics.

    python experiments/serpenoid.py                          # the paper's 17-joint setting
    python experiments/serpenoid.py --preset paper --joints 10  # any envs/ preset and body
    python experiments/serpenoid.py --table 5 10 17          # the README's baseline table
    python experiments/serpenoid.py --omega-sweep 0.3 2.0 0.1  # constant omega on the paper body

With ``--table`` it runs the ``paper`` preset on each joint count and writes
``artifacts/serpenoid/baseline.json`` and ``baseline.md``. With ``--omega-sweep LOW HIGH STEP``
it plays the preset's A and phi at each constant omega and writes ``omega_sweep.csv``. Each is
one episode from a straight start: ``recipes/baselines.py`` scores the gaits over perturbed
starts.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from snake_trl import SnakeConfig, preset_names
from snake_trl.cli import dir_arg, parse_args, run_recipe
from snake_trl.infra.files import write_text_atomic
from snake_trl.infra.grid import parse_grid
from snake_trl.infra.pool import process_pool
from snake_trl.sim.config import MAX_JOINTS, MIN_JOINTS
from snake_trl.sim.keys import GAIT_METRICS, GAIT_PARAMETERS

COLUMNS = {"reached": "reached", **GAIT_METRICS}


def run(preset: str, seed: int, omega: float | None = None, joints: int | None = None) -> dict:
    from snake_trl.sim.serpenoid import play_gait  # torch loads in the worker, not at startup

    body = {} if joints is None else {"num_joints": joints}
    cfg = SnakeConfig.from_preset(preset, **body, **({} if omega is None else {"omega": omega}))
    metrics = play_gait(cfg, seed)
    gait = {k: getattr(cfg, k) for k in GAIT_PARAMETERS}
    return {"preset": preset, "num_joints": cfg.num_joints, **gait, **metrics}


def markdown_table(rows: list[dict]) -> str:
    head = "| joints | A (rad) | omega (rad/s) | phi (rad) | " + " | ".join(COLUMNS.values()) + " |"
    lines = [head, "|" + "---|" * (4 + len(COLUMNS))]
    for r in rows:
        cells = [
            f"{r['num_joints']}",
            f"{r['amplitude']:g}",
            f"{r['omega']:g}",
            f"{r['phase_offset']:g}",
        ]
        cells += [f"{r[k]}" if k == "reached" else f"{r[k]:.3f}" for k in COLUMNS]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="paper", choices=preset_names())
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--joints", type=int, help="joint count (default: the preset's)")
    parser.add_argument("--table", type=int, nargs="+", metavar="JOINTS")
    parser.add_argument("--omega-sweep", type=float, nargs=3, metavar=("LOW", "HIGH", "STEP"))
    parser.add_argument("--out", type=dir_arg, default=Path("artifacts/serpenoid"))
    args = parse_args(parser, argv)
    args.out.mkdir(parents=True, exist_ok=True)
    bad = [n for n in [args.joints, *(args.table or [])] if n is not None]
    bad = [n for n in bad if not MIN_JOINTS <= n <= MAX_JOINTS]
    if bad:
        parser.error(f"joint counts {bad} are out of range; accepted: {MIN_JOINTS}-{MAX_JOINTS}")
    if args.omega_sweep:
        try:
            omegas = parse_grid(*args.omega_sweep, "--omega-sweep")
        except ValueError as err:
            parser.error(str(err))
        with process_pool(os.cpu_count()) as pool:
            rows = list(
                pool.map(
                    run,
                    [args.preset] * len(omegas),
                    [args.seed] * len(omegas),
                    [float(w) for w in omegas],
                )
            )
        keys = ["omega", "reached", *list(COLUMNS)[1:]]
        lines = [",".join(keys)] + [",".join(str(r[k]) for k in keys) for r in rows]
        write_text_atomic("\n".join(lines) + "\n", args.out / "omega_sweep.csv")
        print("\n".join(lines))
        return
    if not args.table:
        metrics = run(args.preset, args.seed, joints=args.joints)
        for key, label in COLUMNS.items():
            print(f"{label:>22}: {metrics[key]}")
        return
    rows = [run(args.preset, args.seed, joints=n) for n in args.table]
    write_text_atomic(json.dumps(rows, indent=2) + "\n", args.out / "baseline.json")
    table = markdown_table(rows)
    write_text_atomic(table, args.out / "baseline.md")
    print(table)


if __name__ == "__main__":
    sys.exit(run_recipe(main, sys.argv[1:]))

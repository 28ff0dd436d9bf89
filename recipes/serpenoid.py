"""Roll out the hand-tuned serpenoid equation controller and print its metrics.

    python recipes/serpenoid.py                          # the paper's 17-joint setting
    python recipes/serpenoid.py --preset paper_n10       # any envs/ preset
    python recipes/serpenoid.py --table 5 10 17          # the README's baseline table

With ``--table`` it runs the ``paper_nXX`` presets and writes
``artifacts/serpenoid/baseline.json`` and ``baseline.md``.
"""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

from snake_trl import SnakeEnv, evaluate, preset_names, serpenoid_policy

COLUMNS = {
    "reached": "reached",
    "time_to_target_s": "time to target (s)",
    "speed_mps": "speed (m/s)",
    "mean_power_w": "signed power q (W)",
    "mean_abs_power_w": "absolute power (W)",
    "cost_of_transport": "cost of transport",
}


def run(preset: str, seed: int) -> dict:
    env = SnakeEnv.from_preset(preset, seed=seed)
    try:
        (metrics,) = evaluate(env, serpenoid_policy(env))
    finally:
        env.close()
    cfg = env.config
    gait = {"amplitude": cfg.amplitude, "omega": cfg.omega, "phase_offset": cfg.phase_offset}
    return {"preset": preset, "num_joints": cfg.num_joints, **gait, **metrics}


def write_atomic(path: Path, text: str):
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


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


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--preset", default="paper", choices=preset_names())
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--table", type=int, nargs="+", metavar="JOINTS")
    parser.add_argument("--out", type=Path, default=Path("artifacts/serpenoid"))
    args = parser.parse_args()
    if not args.table:
        metrics = run(args.preset, args.seed)
        for key, label in COLUMNS.items():
            print(f"{label:>22}: {metrics[key]}")
        return
    presets = [f"paper_n{n:02d}" for n in args.table]
    unknown = sorted(set(presets) - set(preset_names()))
    if unknown:
        parser.error(f"--table {args.table}: no preset {unknown}; accepted joint counts: 5-18")
    rows = [run(p, args.seed) for p in presets]
    write_atomic(args.out / "baseline.json", json.dumps(rows, indent=2) + "\n")
    table = markdown_table(rows)
    write_atomic(args.out / "baseline.md", table)
    print(table)


if __name__ == "__main__":
    main()

"""Is fewer-iteration physics the same physics? Serpenoid gaits under 50, 20 and 10 iterations.

    python experiments/solver_iterations.py --jobs 2

PyBullet's constraint solver runs 50 iterations a physics step by default, and that is most of
the cost of a step. This scores a grid of 32 serpenoid gaits (A in {0.1, 0.2, 0.3, 0.5} rad,
omega in {0.4, 0.8, 1.2, 1.6} rad/s, phi in {0.4, 0.8} rad; 17 joints), each over 5 perturbed
starts (reset noise 0.05 rad, `snake_trl.studies.scores.score_serpenoid`), under each iteration
count, and compares every gait's mean speed and mean absolute power with the default's. The
yardstick is the spread between perturbed starts under the default physics (their standard
deviation): an iteration count whose differences stay inside it for every gait changes the
physics by less than a start perturbation of 0.05 rad does.

Writes ``artifacts/physics/solver_iterations.csv`` (every gait and count) and prints, per
count, how many gaits stay inside the spread.
"""

from __future__ import annotations

import argparse
import itertools
import sys
from pathlib import Path

from snake_trl.cli import parse_args, run_recipe
from snake_trl.infra.pool import process_pool

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "artifacts" / "physics" / "solver_iterations.csv"
GRID = list(itertools.product([0.1, 0.2, 0.3, 0.5], [0.4, 0.8, 1.2, 1.6], [0.4, 0.8]))
COUNTS = (50, 20, 10)


def score(gait: tuple[float, float, float], iterations: int) -> dict:
    from snake_trl.sim.config import SnakeConfig
    from snake_trl.studies.scores import score_serpenoid

    amplitude, omega, phase_offset = gait
    config = SnakeConfig(solver_iterations=iterations)
    result = score_serpenoid(config, amplitude, omega, phase_offset, seeds=range(5))
    return {"amplitude": amplitude, "omega": omega, "phase_offset": phase_offset,
            "solver_iterations": iterations, **result}  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    from snake_trl.infra.files import write_text_atomic

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--jobs", type=int, default=2, help="episodes at once")
    args = parse_args(parser, argv)
    if args.jobs < 1:
        parser.error(f"--jobs={args.jobs} is out of range; accepted: >= 1")
    calls = [(gait, n) for gait in GRID for n in COUNTS]
    with process_pool(args.jobs) as pool:
        rows = list(pool.map(score, *zip(*calls, strict=True)))
    keys = list(rows[0])
    lines = [",".join(keys)] + [",".join(str(r[k]) for k in keys) for r in rows]
    OUT.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic("\n".join(lines) + "\n", OUT)
    default = {
        (r["amplitude"], r["omega"], r["phase_offset"]): r
        for r in rows
        if r["solver_iterations"] == 50
    }
    for n in COUNTS[1:]:
        inside = 0
        for r in (r for r in rows if r["solver_iterations"] == n):
            base = default[(r["amplitude"], r["omega"], r["phase_offset"])]
            inside += all(
                abs(r[k] - base[k]) <= base[f"{k}_std"] for k in ("speed_mps", "mean_abs_power_w")
            )
        print(f"{n} iterations: {inside} of {len(GRID)} gaits inside the start-to-start spread")
    print(f"wrote {OUT}")
    return 0


if __name__ == "__main__":
    sys.exit(run_recipe(main, sys.argv[1:]))

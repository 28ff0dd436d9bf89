"""The travelling-wave frontier: the least cost of transport at each target speed, by CMA-ES.

    python recipes/wave_frontier.py --joints 17 --speeds 0.35,0.30,0.40,0.50,0.60 --jobs 2

For each joint count and target speed, CMA-ES over the wave family of `snake_trl.studies.wave.SPACE`
(A, phi and the linear terms of the amplitude envelope and of the lag profile; omega follows
from the speed), started from the serpenoid frontier's gait nearest that speed with a flat
shape, minimises the mean cost of transport over the search starts 0-4 (reset noise 0.05 rad)
with a mean speed within 3% of the target and every start reached; the stopping rule is
`snake_trl.studies.wave`'s. The best gait is
then re-scored over the report's starts 0-19 and over the held-out starts 1000-1019, which no
search saw.

Each search is journaled in ``artifacts/wave/frontier/search_nXX_vY.jsonl`` and resumes from it;
its result goes to ``result_nXX_vY.json``. All results are gathered into
``envs/wave_frontier.json`` (`snake_trl.studies.wave.load_wave_frontier`) and
``artifacts/wave/frontier/frontier.png``. A failed search costs only its own speed.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from snake_trl.cli import parse_args, run_recipe
from snake_trl.infra.files import read_json_object
from snake_trl.studies.matched import HELD_OUT_STARTS
from snake_trl.studies.matched import SELECTION_STARTS as REPORT_STARTS

OUT = Path("artifacts/wave/frontier")
DATA = Path("envs/wave_frontier.json")


def task_name(num_joints: int, speed: float) -> str:
    return f"n{num_joints:02d}_v{speed:.2f}"


def run_task(num_joints: int, speed: float, seed: int, out: Path) -> dict:
    """Search one speed (or resume its search), then re-score its best gait."""
    from snake_trl.infra.files import write_json_atomic
    from snake_trl.sim.config import SnakeConfig
    from snake_trl.studies.frontier import load_frontier
    from snake_trl.studies.wave import score_wave, search_speed

    config = SnakeConfig.from_preset("paper", num_joints=num_joints)
    start = min(load_frontier(num_joints), key=lambda p: abs(p["speed_mps"] - speed))
    x0 = [start["amplitude"], start["phase_offset"], 0.0, 0.0]
    name = task_name(num_joints, speed)
    result = search_speed(
        config,
        speed,
        x0,
        start["omega"],
        out / f"search_{name}.jsonl",
        seed=seed,
        log=lambda line: print(f"[{name}] {line}", flush=True),
    )
    result["num_joints"] = num_joints
    result["x0"] = {"shape": x0, "omega": start["omega"]}
    path = out / f"result_{name}.json"
    old = read_json_object(path) or {}
    if result["gait"] is not None:
        for key, starts in (("report", REPORT_STARTS), ("held_out", HELD_OUT_STARTS)):
            same = old.get("gait") == result["gait"] and key in old  # re-scored already
            result[key] = old[key] if same else score_wave(config, result["gait"], starts)
    write_json_atomic(result, path)
    return result


def gather(options: str, out: Path, path: Path) -> dict:
    """Every result file in `out` into `path` (``envs/wave_frontier.json``), with the command
    that remakes them all (`options` appended)."""
    from snake_trl.infra.files import write_json_atomic
    from snake_trl.sim.metrics import SPEED_TOLERANCE
    from snake_trl.studies.wave import SEARCH_STARTS

    data = {
        "_searched_over": f"starts {SEARCH_STARTS.start}-{SEARCH_STARTS.stop - 1}, reset noise "
        f"0.05 rad, mean speed within {SPEED_TOLERANCE:.0%} of the target",
        "_report": f"starts {REPORT_STARTS.start}-{REPORT_STARTS.stop - 1}",
        "_held_out": f"starts {HELD_OUT_STARTS.start}-{HELD_OUT_STARTS.stop - 1}",
    }
    for result_path in sorted(out.glob("result_n*_v*.json")):
        result = read_json_object(result_path) or {}
        if not result:
            print(f"warning: {result_path} does not parse; skipped", file=sys.stderr)
            continue
        count = data.setdefault(str(result["num_joints"]), {})
        count[f"{result['target_speed']:.2f}"] = result
    counts = sorted(k for k in data if k.isdigit())
    speeds = sorted({v for k in counts for v in data[k]})
    data["_made_by"] = (
        f"python recipes/wave_frontier.py --joints {','.join(counts)} --speeds "
        f"{','.join(speeds)} {options}"
    )
    write_json_atomic(data, path)
    return data


def plot(data: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from snake_trl.infra.files import save_figure
    from snake_trl.studies.frontier import load_frontier

    counts = sorted(int(k) for k in data if k.isdigit())
    fig, axes = plt.subplots(1, len(counts), figsize=(5 * len(counts), 4), squeeze=False)
    for ax, n in zip(axes[0], counts, strict=True):
        front = load_frontier(n)
        ax.plot(
            [p["speed_mps"] for p in front],
            [p["cost_of_transport"] for p in front],
            "o-",
            ms=3,
            label="serpenoid frontier (5 search starts)",
        )
        points = sorted(
            (p for p in data[str(n)].values() if p.get("gait")), key=lambda p: p["target_speed"]
        )
        for key, style, label in (
            ("report", "s-", "wave frontier, starts 0-19"),
            ("held_out", "^--", "wave frontier, held-out starts 1000-1019"),
        ):
            ax.plot(
                [p[key]["speed_mps"] for p in points],
                [p[key]["cost_of_transport"] for p in points],
                style,
                ms=4,
                label=label,
            )
        ax.set(xlabel="speed (m/s)", ylabel="cost of transport", title=f"{n} joints")
        ax.legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, path)


def main(argv: list[str] | None = None) -> int:
    from snake_trl.infra.grid import parse_ints
    from snake_trl.infra.pool import process_pool

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--joints", default="17", help="e.g. 10,17")
    parser.add_argument("--speeds", default="0.35,0.30,0.40,0.50,0.60", help="m/s, e.g. 0.35,0.5")
    parser.add_argument("--seed", type=int, default=0, help="CMA-ES's seed")
    parser.add_argument("--jobs", type=int, default=2, help="searches at once")
    parser.add_argument("--out", type=Path, default=OUT, help="journals, results, figure")
    parser.add_argument("--data", type=Path, default=DATA, help="the frontier file to write")
    args = parse_args(parser, argv)
    try:
        joints = parse_ints(args.joints, 5, 64)
    except ValueError as err:
        parser.error(f"--joints: {err}")
    try:
        speeds = [float(v) for v in args.speeds.split(",")]
    except ValueError:
        parser.error(f"--speeds={args.speeds!r}; accepted: comma-separated speeds in (0, 2] m/s")
    if not all(0 < v <= 2 for v in speeds):
        parser.error(f"--speeds={args.speeds!r}; accepted: comma-separated speeds in (0, 2] m/s")
    if len(set(speeds)) < len(speeds):  # two searches would append to one journal at once
        parser.error(f"--speeds={args.speeds!r} repeats a speed; accepted: each speed once")
    if args.data.is_dir():
        parser.error(f"--data {str(args.data)!r} is a directory; accepted: a file to write")
    if args.jobs < 1 or args.seed < 0:
        parser.error(f"--jobs={args.jobs} --seed={args.seed}; accepted: jobs >= 1, seed >= 0")
    if args.out.exists() and not args.out.is_dir():
        parser.error(f"--out {str(args.out)!r} is a file; accepted: a directory")
    args.out.mkdir(parents=True, exist_ok=True)
    tasks = [(n, v) for n in joints for v in speeds]
    failed = []
    with process_pool(args.jobs) as pool:
        futures = {t: pool.submit(run_task, *t, args.seed, args.out) for t in tasks}
        for (n, v), future in futures.items():
            try:
                r = future.result()
                print(
                    f"{task_name(n, v)}: {r['generations']} generations, {r['evaluations']} "
                    f"evaluations ({r['stopped']}); held-out CoT "
                    f"{r['held_out']['cost_of_transport'] if r['gait'] else 'none feasible'}"
                )
            except Exception as err:  # one search failing costs only that search
                failed.append((n, v))
                print(f"{task_name(n, v)}: failed: {err!r}", file=sys.stderr)
    data = gather(f"--seed {args.seed}", args.out, args.data)
    plot(data, args.out / "frontier.png")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(run_recipe(main, sys.argv[1:]))

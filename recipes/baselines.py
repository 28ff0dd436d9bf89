"""Score the equation-gait baselines over perturbed starts, for the report.

    python recipes/baselines.py                          # 17 joints, 20 starts
    python recipes/baselines.py --joints 5-18 --starts 20 --jobs 2

Every gait is played open-loop (`snake_trl.studies.scores.serpenoid_starts`, float64) from the
perturbed starts ``k = 0..starts-1`` (reset noise 0.05 rad; start ``k`` is the first reset of
``SnakeEnv(seed=k)``, the starts the learned gaits are scored on). The gaits:

- ``pick``: the paper's A 0.2 and phi 0.4 at each omega of ``--pick-omegas`` on the paper's
  body; the hand-tuned gait is the one whose *mean* time to target is closest to the paper's
  33 s (not one lucky episode); ``hand``: that gait at every joint count of ``--joints``;
- ``efficient`` and ``fastest``: the optimized serpenoid of each joint count
  (``envs/optimized_serpenoid.json``; ``--optimize --joints 5-18 --top 4`` first searches it
  for the counts not yet searched, `snake_trl.studies.optimized`);
- ``omega``: the omega sweep (A 0.2, phi 0.4, constant omega) on the paper's body;
- ``frontier``: every gait of the 17-joint speed-CoT frontier and every feasible trial near it
  (``envs/serpenoid_frontier.json``'s ``near``): the report's front found again on these starts.

Writes ``--out/starts.csv`` (a row per gait and start), ``--out/gaits.csv`` (per gait: each
metric's mean, std and count, reach rate) and ``--out/gaits/`` (each gait's episodes).
"""

from __future__ import annotations

from snake_trl.cli import quiet_start

quiet_start(__name__)  # a Ctrl-C while torch loads: "interrupted", exit 130, no traceback

import argparse
import sys
from pathlib import Path

from snake_trl import SnakeConfig
from snake_trl.cli import dir_arg, file_arg, only_with, parse_args, run_recipe
from snake_trl.errors import ConfigError
from snake_trl.infra.files import (
    cannot_write,
    read_json_object,
    write_csv_atomic,
    write_json_atomic,
)
from snake_trl.infra.grid import parse_grid, parse_ints
from snake_trl.infra.pool import process_pool
from snake_trl.sim.config import load_preset
from snake_trl.sim.keys import GAIT_METRICS, GAIT_PARAMETERS
from snake_trl.sim.metrics import summarize_starts
from snake_trl.sim.presets import optimized_gait
from snake_trl.sim.starts import RESET_NOISE
from snake_trl.studies.frontier import load_near_frontier
from snake_trl.studies.optimized import optimize
from snake_trl.studies.paper import PAPER_RESULTS
from snake_trl.studies.scores import serpenoid_starts

PAPER_JOINTS = 17
KINDS = ("pick", "hand", "efficient", "fastest", "omega", "frontier")


def gait_name(kind: str, num_joints: int, gait: dict) -> str:
    values = "_".join(f"{gait[k]:.4f}" for k in GAIT_PARAMETERS)
    return f"{kind}__n{num_joints:02d}__{values}"


def play(job: tuple[str, int, dict, int, Path]) -> dict:
    """One gait over the starts, from its file in ``gaits/`` if it has one."""
    kind, n, gait, starts, folder = job
    path = folder / f"{gait_name(kind, n, gait)}.json"
    data = read_json_object(path) or {}  # a torn file is made again
    same = (data.get("starts"), data.get("reset_noise")) == (starts, RESET_NOISE)
    if same and isinstance(data.get("episodes"), list):
        return data
    config = SnakeConfig.from_preset("paper", num_joints=n)
    episodes = serpenoid_starts(config, **gait, seeds=range(starts), reset_noise=RESET_NOISE)
    keys = ("reached", *GAIT_METRICS)
    data = {"kind": kind, "num_joints": n, **gait, "starts": starts, "reset_noise": RESET_NOISE}
    data["episodes"] = [{k: e[k] for k in keys} for e in episodes]
    write_json_atomic(data, path)
    return data


def hand_tuned_pick(results: list[dict]) -> dict:
    """The pick gait whose mean time to target over the starts is closest to the paper's."""
    target = PAPER_RESULTS["serpenoid"]["time_to_target_s"]
    scored = [(summarize_starts(r["episodes"]), r) for r in results if r["kind"] == "pick"]
    reached = [(s, r) for s, r in scored if s["reach_rate"] == 1.0]
    if not reached:
        omegas = ", ".join(f"{r['omega']:g}" for _, r in scored)
        raise ConfigError(
            f"no --pick-omegas gait ({omegas}) reached the target from every start; "
            "accepted: a grid with at least one that does (faster omegas reach sooner)"
        )
    _, best = min(reached, key=lambda sr: abs(sr[0]["time_to_target_s"] - target))
    return {k: best[k] for k in GAIT_PARAMETERS}


def main(argv):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--joints", default=str(PAPER_JOINTS), help="e.g. 17 or 5-18")
    parser.add_argument("--starts", type=int, default=20)
    parser.add_argument("--pick-omegas", default="0.48:0.58:0.02", help="LOW:HIGH:STEP")
    parser.add_argument("--omega-sweep", default="0.3:2.0:0.1", help="LOW:HIGH:STEP")
    parser.add_argument("--kinds", nargs="+", choices=KINDS, default=list(KINDS))
    parser.add_argument("--jobs", type=int, default=1)
    parser.add_argument("--out", type=dir_arg, default=Path("artifacts/baselines"))
    parser.add_argument("--optimize", action="store_true", help="search the optimized gaits first")
    parser.add_argument("--trials", type=int, default=32, help="--optimize: TPE trials after grid")
    parser.add_argument("--top", type=int, default=4, help="--optimize: candidates per pick")
    parser.add_argument("--seed", type=int, default=0, help="--optimize: TPE's seed")
    searched, chosen = Path("artifacts/serpenoid/optimized"), Path("envs/optimized_serpenoid.json")
    parser.add_argument("--searched", type=dir_arg, default=searched, help="--optimize: trials")
    parser.add_argument("--optimized", type=file_arg, default=chosen, help="--optimize: writes")
    args = parse_args(parser, argv)
    if len(set(args.kinds)) < len(args.kinds):
        parser.error(f"--kinds {' '.join(args.kinds)} repeats a kind; accepted: each kind once")
    try:
        joints = parse_ints(args.joints, 2, 64)
    except ValueError as err:
        parser.error(f"--joints: {err}")
    if not 2 <= args.starts <= 1000 or args.jobs < 1:
        parser.error(
            f"--starts {args.starts} --jobs {args.jobs} are out of range; accepted: starts 2 to "
            "1000 (an interval needs two), jobs >= 1"
        )
    grids = {}
    for name in ("pick_omegas", "omega_sweep"):
        flag = f"--{name.replace('_', '-')}"
        try:
            low, high, step = (float(v) for v in getattr(args, name).split(":"))
            if not low > 0:
                raise ValueError(f"{flag} LOW={low:g}; accepted: LOW > 0")
            grids[name] = parse_grid(low, high, step, flag)
            for omega in grids[name]:  # one the env refuses would fail after the others played
                SnakeConfig(omega=omega)
        except ValueError as err:
            shown = f"{flag} {getattr(args, name)!r} is not accepted; accepted: LOW:HIGH:STEP"
            reason = str(err) if "accepted" in str(err) else shown
            parser.error(reason if reason.startswith(flag) else f"{flag}: {reason}")
    if args.trials < 0 or args.seed < 0 or not 1 <= args.top <= 100:
        parser.error(
            f"--trials={args.trials} --seed={args.seed} --top={args.top}; accepted: trials >= 0, "
            "seed >= 0, top 1 to 100"
        )
    if not args.optimize:
        only_with(parser, args, "--optimize", ("trials", "top", "seed", "searched", "optimized"))
    elif reason := cannot_write(args.optimized):  # found before the search, not after it
        parser.error(f"--optimized {str(args.optimized)!r}: {reason}")
    if args.optimize:  # the efficient and fastest kinds then play what it chose
        search = (args.trials, args.top, args.seed, args.jobs, args.searched, args.optimized)
        flags = f"--optimize --trials {args.trials} --top {args.top} --seed {args.seed}"
        optimize(joints, *search, f"python recipes/baselines.py {flags}")
    folder = args.out / "gaits"
    folder.mkdir(parents=True, exist_ok=True)
    paper = load_preset("paper")
    base = {"amplitude": paper["amplitude"], "phase_offset": paper["phase_offset"]}

    def jobs(kind: str) -> list[tuple]:
        if kind == "pick":
            gaits = [(PAPER_JOINTS, {**base, "omega": w}) for w in grids["pick_omegas"]]
        elif kind == "omega":
            gaits = [(PAPER_JOINTS, {**base, "omega": w}) for w in grids["omega_sweep"]]
        elif kind == "frontier":
            gaits = [(PAPER_JOINTS, _gait(p)) for p in load_near_frontier(PAPER_JOINTS)]
        elif kind == "hand":
            gaits = [(n, hand) for n in joints]
        else:
            gaits = [(n, _gait(optimized_gait(n, kind))) for n in joints]
        return [(kind, n, g, args.starts, folder) for n, g in gaits]

    results = []
    with process_pool(args.jobs) as pool:
        picks = ["pick"] if {"pick", "hand"} & set(args.kinds) else []  # hand is one of them
        for kind in (*picks, *[k for k in args.kinds if k != "pick"]):
            if kind == "hand":
                hand = hand_tuned_pick(results)
                print(f"hand-tuned: {hand}", flush=True)
            for data in pool.map(play, jobs(kind)):
                s = summarize_starts(data["episodes"])
                print(
                    f"{gait_name(kind, data['num_joints'], data)}: reach {s['reach_rate']:.2f}, "
                    f"time {s['time_to_target_s']:.2f} s, CoT {s['cost_of_transport']:.3f}",
                    flush=True,
                )
                results.append(data)
    rows, gaits = [], []
    for data in results:
        gait = {k: data[k] for k in ("kind", "num_joints", "amplitude", "omega", "phase_offset")}
        rows += [{**gait, "start": k, **e} for k, e in enumerate(data["episodes"])]
        gaits.append({**gait, **summarize_starts(data["episodes"])})
    write_csv_atomic(rows, args.out / "starts.csv")
    write_csv_atomic(gaits, args.out / "gaits.csv")
    print(f"wrote {args.out}/starts.csv and gaits.csv")


def _gait(point: dict) -> dict:
    return {k: float(point[k]) for k in GAIT_PARAMETERS}


if __name__ == "__main__":
    sys.exit(run_recipe(main, sys.argv[1:]))

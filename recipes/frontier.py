"""The speed-cost-of-transport frontiers of the equation gaits, over perturbed starts.

    python recipes/frontier.py --joints 10,17 --trials 600 --jobs 2     # serpenoid gaits
    python recipes/frontier.py --family wave --joints 17 --speeds 0.35,0.30,0.40,0.50,0.60

Serpenoid gaits (``--family serpenoid``, the default). For each joint count, optuna's
multivariate TPE over A, omega and phi (`snake_trl.studies.frontier.FRONTIER_SPACE`) maximizes
the mean speed and minimizes the mean cost of transport over 5 perturbed starts (reset noise
0.05 rad, `snake_trl.studies.scores.score_serpenoid`), every start reaching the target. It
starts from the earlier 48-point grid (``artifacts/serpenoid/optimized/``) and the hand-tuned
gait, and runs in rounds of 25 trials until the front stops moving (the stopping rule of
`snake_trl.studies.frontier`) or ``--trials`` have finished. The optuna journal
``artifacts/serpenoid/frontier/study_nXX.log`` lets a killed search resume. Writes
``trials_nXX.csv``, ``frontier.png`` and ``README.md`` there, and each count's front, near-front
trials and rounds into ``envs/serpenoid_frontier.json`` (`studies.frontier.load_frontier`).

Travelling waves (``--family wave``). For each joint count and target speed, IPOP-CMA-ES over
the wave family (`snake_trl.studies.wave`: A, phi and the linear terms of the amplitude envelope
and of the lag profile, with ``--shape quadratic`` their quadratic terms too; omega follows
from the speed), started from the serpenoid frontier's gait nearest that speed, minimises the
mean cost of transport over the search starts 0-4 with a mean speed within 3% of the target and
every start reached, until the convergence rule of `snake_trl.studies.wave` holds. The best
gait is re-scored over the report's starts 0-19 and the held-out starts 1000-1019. Each search
is journaled in ``--out/search_nXX_vY.jsonl`` and resumes from it; its result goes to
``result_nXX_vY.json``, and all results into ``envs/wave_frontier.json``
(`studies.wave.load_wave_frontier`) and ``--out/frontier.png``. A failed search costs only its
own point.
"""

from __future__ import annotations

from snake_trl.cli import quiet_start

quiet_start(__name__)  # a Ctrl-C while torch loads: "interrupted", exit 130, no traceback

import argparse
import functools
import sys
from pathlib import Path

from snake_trl.cli import dir_arg, file_arg, only_with, parse_args, run_recipe
from snake_trl.studies.frontier import SEARCH_STARTS, search_frontier
from snake_trl.studies.tables import frontier_readme

OUT = Path("artifacts/serpenoid/frontier")
DATA = Path("envs/serpenoid_frontier.json")
WAVE_OUT = {"linear": Path("artifacts/wave/frontier"), "quadratic": Path("artifacts/wave/quad")}
WAVE_DATA = {
    k: DATA.with_name(f"wave_frontier{s}.json") for k, s in (("linear", ""), ("quadratic", "_quad"))
}
LOG = functools.partial(print, flush=True)


def write_outputs(searches: dict[int, dict], command: str, out: Path, path: Path) -> dict:
    from snake_trl.infra.files import read_json_object, write_json_atomic, write_text_atomic
    from snake_trl.sim.starts import RESET_NOISE
    from snake_trl.studies.frontier import frontier_entry
    from snake_trl.studies.plots import serpenoid_frontier_figure

    data = read_json_object(path) or {}  # checked before the searches: absent, or a frontier
    data["_made_by"] = command
    data["_scored_over"] = f"{len(SEARCH_STARTS)} perturbed starts, reset noise {RESET_NOISE} rad"
    for n, result in sorted(searches.items()):
        rows = result["rows"]
        lines = [",".join(rows[0])] + [",".join(str(r[k]) for k in rows[0]) for r in rows]
        write_text_atomic("\n".join(lines) + "\n", out / f"trials_n{n:02d}.csv")
        data[str(n)] = frontier_entry(rows, result["moves"])
    write_json_atomic(data, path)
    serpenoid_frontier_figure(data, out, out / "frontier.png")
    write_text_atomic(frontier_readme(data, command), out / "README.md")
    return data


def search_waves(args, parser, data_path: Path) -> int:
    """``--family wave``: one IPOP-CMA-ES search per joint count and speed, at most --jobs at
    once; a failed search costs only its own point."""
    from snake_trl.infra.grid import parse_ints
    from snake_trl.infra.pool import process_pool
    from snake_trl.studies.frontier import load_frontier
    from snake_trl.studies.matched import HELD_OUT_STARTS, SELECTION_STARTS
    from snake_trl.studies.plots import wave_frontier_figure
    from snake_trl.studies.wave import gather_frontier, search_point, task_name

    try:
        joints = parse_ints("17" if args.joints is None else args.joints, 5, 64)
        for n in joints:  # each search starts from that count's serpenoid frontier
            load_frontier(n)
    except ValueError as err:
        parser.error(f"--joints: {err}")
    accepted = "accepted: comma-separated speeds in (0, 2] m/s"
    try:
        speeds = [float(v) for v in args.speeds.split(",")]
    except ValueError:
        parser.error(f"--speeds={args.speeds!r}; {accepted}")
    if not all(0 < v <= 2 for v in speeds):
        parser.error(f"--speeds={args.speeds!r}; {accepted}")
    if len(set(speeds)) < len(speeds):  # two searches would append to one journal at once
        parser.error(f"--speeds={args.speeds!r} repeats a speed; accepted: each speed once")
    out = args.out or WAVE_OUT[args.shape]
    if out.exists() and not out.is_dir():
        parser.error(f"--out {str(out)!r} is a file; accepted: a directory")
    out.mkdir(parents=True, exist_ok=True)
    rescore = {"report": SELECTION_STARTS, "held_out": HELD_OUT_STARTS}
    tasks = [(n, v) for n in joints for v in speeds]
    failed = []
    with process_pool(args.jobs) as pool:
        futures = {
            t: pool.submit(search_point, *t, args.seed, out, args.shape, rescore, LOG)
            for t in tasks
        }
        for (n, v), future in futures.items():
            name = task_name(n, v, args.shape)
            try:
                r = future.result()
                held_out = r["held_out"]["cost_of_transport"] if r["gait"] else "none feasible"
                print(f"{name}: {r['stopped']}; held-out CoT {held_out}")
            except Exception as err:  # one search failing costs only that search
                failed.append((n, v))
                print(f"{name}: failed: {err!r}", file=sys.stderr)
    command = f"python recipes/frontier.py --family wave --shape {args.shape} --seed {args.seed}"
    command += (f" --out {out}" if args.out else "") + (f" --data {data_path}" if args.data else "")
    data = gather_frontier(command, out, data_path, rescore)
    counts = [int(k) for k in data if k.isdigit()]
    if counts:  # none where every search failed before its first result
        wave_frontier_figure(data, {n: load_frontier(n) for n in counts}, out / "frontier.png")
    return 1 if failed else 0


def main(argv: list[str] | None = None) -> int:
    from snake_trl.infra.files import cannot_write, read_json_object
    from snake_trl.infra.grid import parse_ints
    from snake_trl.infra.pool import process_pool

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--family", choices=("serpenoid", "wave"), default="serpenoid")
    parser.add_argument("--joints", help="e.g. 10,17 (default: 10,17 serpenoid, 17 wave)")
    parser.add_argument(
        "--trials", type=int, default=600, help="serpenoid: at most this many trials per count"
    )
    parser.add_argument("--speeds", help="wave: target speeds (m/s; 0.35,0.30,0.40,0.50,0.60)")
    parser.add_argument("--shape", choices=("linear", "quadratic"), help="wave: its terms (linear)")
    parser.add_argument("--seed", type=int, default=0, help="TPE's or CMA-ES's seed")
    parser.add_argument("--jobs", type=int, default=2, help="searches at once")
    parser.add_argument("--out", type=dir_arg, help="journals, trials, figure (default by family)")
    parser.add_argument(
        "--data", type=file_arg, help="the frontier file to write (default by family)"
    )
    args = parse_args(parser, argv)
    if args.jobs < 1 or not 0 <= args.seed < 2**31:  # CMA-ES's seeds: --seed + 1 + 1000 * run
        parser.error(
            f"--jobs={args.jobs} --seed={args.seed}; accepted: jobs >= 1, seed in [0, 2**31)"
        )
    wave = args.family == "wave"
    if wave:  # CMA-ES to its rule: no trial count
        only_with(parser, args, "--family serpenoid", ("trials",))
        args.speeds = "0.35,0.30,0.40,0.50,0.60" if args.speeds is None else args.speeds
        args.shape = args.shape or "linear"
    else:
        only_with(parser, args, "--family wave", ("speeds", "shape"))
    data_path = args.data or (WAVE_DATA[args.shape] if wave else DATA)
    if reason := cannot_write(data_path):  # written after the search: "envs/" outside a checkout
        parser.error(f"--data {str(data_path)!r}: {reason}")
    if args.out is not None and data_path.resolve() == args.out.resolve():  # made a folder
        parser.error(f"--data {str(data_path)!r} is --out; accepted: a file path")
    if wave:
        return search_waves(args, parser, data_path)
    out = args.out or OUT
    try:
        joints = parse_ints("10,17" if args.joints is None else args.joints, 2, 64)
    except ValueError as err:
        parser.error(f"--joints: {err}")
    if args.trials < 1:
        parser.error(f"--trials={args.trials}; accepted: >= 1")
    if data_path.exists() and read_json_object(data_path) is None:  # its counts are kept
        parser.error(f"--data {str(data_path)!r} is torn or no JSON object; accepted: a frontier")
    out.mkdir(parents=True, exist_ok=True)
    searches, failed = {}, []
    with process_pool(args.jobs) as pool:
        futures = {n: pool.submit(search_frontier, n, args.trials, args.seed, out) for n in joints}
        for n, future in futures.items():
            try:
                searches[n] = future.result()
            except Exception as err:  # one joint count failing costs only that count
                failed.append(n)
                print(f"n={n}: failed: {err!r}", file=sys.stderr)
    if searches:
        command = (
            f"python recipes/frontier.py --joints {args.joints or '10,17'} --trials {args.trials}"
        )
        data = write_outputs(searches, command + f" --seed {args.seed}", out, data_path)
        for n in sorted(searches):
            e = data[str(n)]
            rule = "the stopping rule holds" if e["converged"] else "the stopping rule has not held"
            print(f"n={n}: {e['trials']} trials, {len(e['front'])} on the front; {rule}")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(run_recipe(main, sys.argv[1:]))

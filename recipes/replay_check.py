"""Replay cached scores on this machine and measure how far they move.

    python recipes/replay_check.py artifacts/report/scores --runs 4 --starts 20 \\
        --out artifacts/report/replay_check.json
    python recipes/replay_check.py artifacts/*/scores artifacts/*/*/scores --runs 2

A learned policy's episode is a chaotic contact rollout: a float32 rounding that differs between
two CPUs (another SIMD kernel in the policy's matrix products) moves one episode's time by up
to a second, so a committed score is bit-reproducible on the machine that made it, not on every
machine. This measures the difference instead of assuming none: it replays the first
``--starts`` starts of ``--runs`` cached runs of each cache directory given (either cache of
`snake_trl.studies.scores`: `run_scores`' or `policy_starts`', taken evenly from the sorted
list, each checked against its checkpoint's SHA-256) and reports,
per metric, the share of episodes that replay bit for bit, the largest change of one episode
and the change of the mean over the starts, which is what every claim rests on. ``--out``
records it with this machine's CPU, torch and thread count; the exit code is 1 if a mean moved
by more than ``--tolerance`` (1%; a cache made on another machine can move a mean by more, and
the report states how far the committed replay moved one).
"""

from __future__ import annotations

from snake_trl.cli import quiet_start

quiet_start(__name__)  # a Ctrl-C while torch loads: "interrupted", exit 130, no traceback

import argparse
import math
import sys
from pathlib import Path

from snake_trl.cli import file_arg, parse_args, run_recipe
from snake_trl.infra.files import cannot_write, read_json_object

METRICS = ("time_to_target_s", "mean_abs_power_w", "cost_of_transport")


def compare_run(cached: dict, replayed: list[dict]) -> dict:
    """Per metric: episodes identical, the largest relative change of one, and the relative
    change of the mean over the starts (NaN times, a miss, count as a change if either
    differs)."""
    import numpy as np

    out = {}
    old_eps = cached["episodes"][: len(replayed)]
    for key in METRICS:
        old = np.array([np.nan if e[key] is None else e[key] for e in old_eps], dtype=float)
        new = np.array([np.nan if e[key] is None else e[key] for e in replayed], dtype=float)
        same = (old == new) | (np.isnan(old) & np.isnan(new))
        both = np.isfinite(old) & np.isfinite(new)
        largest = float(np.max(np.abs(new[both] / old[both] - 1))) if both.any() else math.nan
        mean_old, mean_new = (
            np.nanmean(x) if np.isfinite(x).any() else math.nan for x in (old, new)
        )
        if math.isnan(mean_old) or math.isnan(mean_new):  # a mean on one side only: a change
            change = 0.0 if math.isnan(mean_old) and math.isnan(mean_new) else math.inf
        else:
            change = float(mean_new / mean_old - 1)
        out[key] = {
            "identical": float(same.mean()),
            "largest_episode_change": largest,
            "mean_change": change,
        }
    return out


def run_cache(path: Path) -> dict | None:
    """A run's cached scores as ``{"run", "sha256", "reset_noise", "starts", "episodes"}``,
    from either cache of `snake_trl.studies.scores`: `run_scores`' (``run`` and ``sha256`` at
    the top, starts 0, 1, ...) or `policy_starts`' (a ``key`` of the SHA-256 and the starts;
    the run from the name ``<sweep>__<run>__<first>-<last>.json``). None for anything else (a
    gait's episodes, an open-loop equivalent's, whose key holds its ``fit``, a torn or edited
    file: `_well_formed`)."""
    data = read_json_object(path) or {}
    episodes = data.get("episodes")
    if not isinstance(episodes, list):
        return None
    if "sha256" in data and "run" in data:
        found = {**data, "starts": list(range(len(episodes)))}
    else:
        key = data.get("key")
        parts = path.stem.split("__")
        if not isinstance(key, dict) or "sha256" not in key or "fit" in key or len(parts) < 3:
            return None
        run = Path(parts[0]) / "__".join(parts[1:-1])
        found = {"run": str(run), "episodes": episodes, **key}
    return found if _well_formed(found) else None


def _well_formed(data: dict) -> bool:
    """What a replay reads of a cache: its run and hash as text, its reset noise a number, its
    starts integers, each episode a mapping of `METRICS` to numbers (None: a miss)."""

    def number(v, none=False):
        return (v is None and none) or (isinstance(v, (int, float)) and not isinstance(v, bool))

    starts = data.get("starts")
    return (
        isinstance(data.get("run"), str)
        and isinstance(data.get("sha256"), str)
        and number(data.get("reset_noise"))
        and isinstance(starts, list)
        and all(isinstance(k, int) and not isinstance(k, bool) for k in starts)
        and all(
            isinstance(e, dict) and all(number(e.get(k, "absent"), none=True) for k in METRICS)
            for e in data["episodes"]
        )
    )


def main(argv):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("caches", type=Path, nargs="+", help="scores cache directories")
    parser.add_argument("--runs", type=int, default=4, help="cached runs to replay")
    parser.add_argument("--starts", type=int, default=20, help="starts of each run")
    parser.add_argument("--tolerance", type=float, default=0.01, help="allowed mean change")
    parser.add_argument("--out", type=file_arg, help="write the measurement here (JSON)")
    args = parse_args(parser, argv)
    for name, low in (("runs", 1), ("starts", 1)):
        if getattr(args, name) < low:
            parser.error(f"--{name}={getattr(args, name)}; accepted: an integer >= {low}")
    if not 0 < args.tolerance < 1:
        parser.error(f"--tolerance={args.tolerance}; accepted: a number in (0, 1)")
    if len({c.resolve() for c in args.caches}) < len(args.caches):  # its runs replayed twice
        parser.error(f"caches {[str(c) for c in args.caches]} name one twice; accepted: once each")
    if args.out is not None:  # written after the replays
        args.out.parent.mkdir(parents=True, exist_ok=True)
        if reason := cannot_write(args.out):
            parser.error(f"--out {str(args.out)!r}: {reason}")
    chosen = []
    for cache in args.caches:
        if not cache.is_dir():
            parser.error(f"cache {str(cache)!r} is not a directory")
        files = []
        for path in sorted(cache.glob("*.json")):
            data = run_cache(path)
            if data is not None and len(data["episodes"]) >= args.starts:
                files.append((path, data))
        if not files:
            parser.error(f"{cache} holds no run's scores over {args.starts} starts")
        chosen += files[:: max(1, len(files) // args.runs)][: args.runs]  # evenly over the list

    from snake_trl.infra.files import machine, write_json_atomic
    from snake_trl.studies.scores import policy_episodes, sha256

    results, worst = [], 0.0
    for path, data in chosen:
        checkpoint = Path(data["run"]) / "last.pt"
        if not checkpoint.is_absolute() and not checkpoint.is_file():  # cached from a checkout
            # relative to a folder above the cache (its checkout) or to the cwd, or one folder
            # below one of them (a sweep beside the study): looked up, never searched for
            # through a whole tree
            found = []
            for base in (*path.parent.resolve().parents, Path.cwd()):
                found += [base / checkpoint, *sorted(base.glob(f"*/{checkpoint}"))]
            checkpoint = next((c for c in found if c.is_file()), checkpoint)
        if not checkpoint.is_file() or sha256(checkpoint) != data["sha256"]:
            print(f"{path.name}: its checkpoint is gone or changed; skipped", file=sys.stderr)
            continue
        starts = data["starts"][: args.starts]
        replayed = policy_episodes(checkpoint, starts, data["reset_noise"])
        change = compare_run(data, replayed)
        results.append({"cache": str(path), **change})
        worst = max([worst, *(abs(c["mean_change"]) for c in change.values())])
        cells = ", ".join(
            f"{k}: {c['identical']:.0%} identical, mean {c['mean_change']:+.2%}"
            for k, c in change.items()
        )
        print(f"{path.name}: {cells}", flush=True)
    summary = {
        "command": "python recipes/replay_check.py " + " ".join(argv or sys.argv[1:]),
        "machine": machine(),
        "starts": args.starts,
        "largest_mean_change": worst,
        "runs": results,
    }
    if args.out is not None:
        write_json_atomic(summary, args.out)
    if not results:  # nothing measured is no evidence of replaying
        print(
            "error: no cached run was replayed (each checkpoint gone or changed)", file=sys.stderr
        )
        return 1
    print(f"largest change of a mean over {args.starts} starts: {worst:.2%}")
    return 1 if worst > args.tolerance else 0


if __name__ == "__main__":
    sys.exit(run_recipe(main, sys.argv[1:]))

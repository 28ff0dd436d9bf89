"""An evolution strategy (CMA-ES) learns a feedback gait on the wave gait.

    python recipes/es_snake.py --out artifacts/wave_learning/es_feedback --seeds 0-4 --jobs 2

The policy is `snake_trl.train.models.JointFeedback` on the residual env of ``--preset`` (the
0.35 m/s wave-frontier gait by default): each joint's correction is a feedback of the wave's
target, its own angle and velocity, and the path's lateral offset and heading, with gains that
vary along the body. The search (`snake_trl.train.evolution.evolve`) starts from zero, the wave gait
itself, and keeps the best candidate whose speed over the training starts 0-3 is at least the
wave gait's and every start reached. Each candidate is played deterministically (no noise).

Each seed is a run directory ``{out}/es_feedback__{preset}__s{seed}/`` like a training recipe's:
``config.json``, the journal ``search.jsonl`` (a re-run resumes it, with more or fewer
``--generations``; with any other setting it is refused), ``last.pt``
(``snake_trl.load_policy`` replays it) and ``eval.json`` (the chosen policy's episodes on the
training starts; `recipes/matched_speed.py` scores the selection and held-out starts). A failed
seed costs only that seed.
"""

from __future__ import annotations

from snake_trl.cli import quiet_start

quiet_start(__name__)  # a Ctrl-C while torch loads: "interrupted", exit 130, no traceback

import argparse
import importlib
import sys
from pathlib import Path

from snake_trl.cli import dir_arg, ints_arg, parse_args, run_recipe
from snake_trl.train import evolution

OUT = Path("artifacts/wave_learning/es_feedback")
RECIPE, LABEL = "es_snake", "ES"


def settings(args: argparse.Namespace, seed: int) -> dict:
    out = {
        "recipe": RECIPE,
        "preset": args.preset,
        "seed": seed,
        "generations": args.generations,
        "popsize": args.popsize,
        "sigma0": evolution.SIGMA0,
        "train_starts": list(evolution.TRAIN_STARTS),
        "feedback": {"terms": args.terms, "quadrature": args.quadrature},
    }
    if args.init is not None:
        out["init"] = init_from(args, seed)
    return out


def init_from(args: argparse.Namespace, seed: int) -> dict:
    """The same seed's run under ``--init``: its checkpoint, hash and best parameters, which
    start the search (embedded in this policy's larger shape)."""
    from snake_trl.errors import ConfigError
    from snake_trl.sim.config import SnakeConfig
    from snake_trl.studies.scores import sha256
    from snake_trl.train.checkpoints import load_checkpoint

    path = args.init / f"es_feedback__{Path(args.preset).stem}__s{seed}" / "last.pt"
    ckpt = load_checkpoint(path)
    if SnakeConfig(**ckpt["env_kwargs"]) != SnakeConfig.from_preset(args.preset):
        raise ConfigError(
            f"--init run {str(path.parent)!r} searched another env than --preset "
            f"{args.preset!r}; accepted: runs of the same preset (body, task and gait)"
        )
    search = ckpt.get("search")
    if not (isinstance(search, dict) and isinstance(search.get("parameters"), list)):
        raise ConfigError(f"--init checkpoint {str(path)!r} holds no es_snake search's parameters")
    shape = ckpt.get("feedback", evolution.EIGHT_GAINS)
    into = (args.terms, args.quadrature)
    start = evolution.embed(search["parameters"], (shape["terms"], shape["quadrature"]), into)
    return {"checkpoint": str(path), "sha256": sha256(path), "parameters": start.tolist()}


def run_seed(config: dict, run_dir: Path) -> dict:
    """Search one seed (or resume it), then write its ``last.pt`` and ``eval.json``."""
    from snake_trl.errors import ConfigError
    from snake_trl.infra.files import read_json_object, write_json_atomic
    from snake_trl.infra.rundir import config_differences
    from snake_trl.sim.config import SnakeConfig
    from snake_trl.sim.metrics import play_policy
    from snake_trl.sim.starts import RESET_NOISE
    from snake_trl.train.checkpoints import FORMAT, save_atomic
    from snake_trl.train.models import make_feedback_policy

    run_dir.mkdir(parents=True, exist_ok=True)
    saved = run_dir / "config.json"
    if saved.is_file():
        # the generations are the budget: the journal replays, so they may change
        before = read_json_object(saved)
        if before is None:  # written atomically, so edited or torn by hand: its settings unknown
            raise ConfigError(f"{saved} is not a JSON object; accepted: the run's own, or none")
        before.setdefault("feedback", evolution.EIGHT_GAINS)  # runs made before it
        changed = config_differences(before, config, ("generations",))
        if changed:
            raise ConfigError(
                f"{run_dir} was searched with other settings ({', '.join(changed)}); "
                "accepted: the same settings, or another --out"
            )
    write_json_atomic(config, saved)
    env_kwargs = SnakeConfig.from_preset(config["preset"]).to_dict()
    starts, shape = config["train_starts"], config["feedback"]
    result = evolution.evolve(
        evolution.policy_score(env_kwargs, starts, **shape),
        run_dir / "search.jsonl",
        seed=config["seed"],
        generations=config["generations"],
        popsize=config["popsize"],
        log=lambda line: print(f"[{run_dir.name}] {line}", flush=True),
        units=evolution.scale(**shape),
        start=config.get("init", {}).get("parameters"),
    )
    policy = make_feedback_policy(SnakeConfig(**env_kwargs), result["parameters"], **shape)
    episodes = play_policy(policy, env_kwargs, starts, RESET_NOISE)
    frames = result["frames"]
    checkpoint = {
        "format": FORMAT,
        "recipe": RECIPE,
        "label": LABEL,
        "policy": "joint_feedback",
        "feedback": shape,
        "actor": policy.module.state_dict(),
        "env_kwargs": env_kwargs,
        "search": {k: v for k, v in result.items() if k != "score"},
        "frames": frames,
    }
    save_atomic(checkpoint, run_dir / "last.pt")
    summary = {k: v for k, v in result["score"].items() if not k.endswith("_std")}
    record = {"recipe": RECIPE, "label": LABEL, "frames": frames, "summary": summary}
    write_json_atomic(record | {"episodes": episodes}, run_dir / "eval.json")
    return result


def main(argv: list[str] | None = None) -> int:
    from snake_trl.infra.pool import process_pool
    from snake_trl.infra.rundir import run_holding
    from snake_trl.sim.config import SnakeConfig

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=dir_arg, default=OUT, help="the runs' parent directory")
    parser.add_argument("--preset", default="wave_residual_v035", help="a residual env preset")
    parser.add_argument("--seeds", type=ints_arg(0, 2**31 - 1), default="0-4", help="CMA-ES seeds")
    parser.add_argument("--jobs", type=int, default=2, help="seeds at once")
    parser.add_argument("--generations", type=int, default=evolution.GENERATIONS)
    parser.add_argument("--popsize", type=int, default=evolution.POPSIZE)
    parser.add_argument(
        "--terms", type=int, default=2, help="each gain's terms along the body: 1-3"
    )
    parser.add_argument("--quadrature", action="store_true", help="feed back its quadrature too")
    parser.add_argument("--init", type=Path, help="es_snake runs: each seed starts from its own")
    args = parse_args(parser, argv)
    seeds = args.seeds
    for name, low, high in (("jobs", 1, 64), ("generations", 1, 10_000), ("popsize", 2, 1024)):
        if not low <= getattr(args, name) <= high:
            parser.error(f"--{name}={getattr(args, name)}; accepted: an integer in [{low}, {high}]")
    try:
        preset = SnakeConfig.from_preset(args.preset)
    except Exception as err:
        parser.error(f"--preset: {err}")
    models = importlib.import_module("snake_trl.train.models")  # torch, once the flags are good
    models.JointFeedback(preset, args.terms, args.quadrature)  # its env and terms, up front
    outer = run_holding(args.out)  # its runs' files would be another run's
    if outer is not None:
        parser.error(f"--out {str(args.out)!r} lies inside the run {str(outer)!r}")
    if args.init is not None and not args.init.is_dir():
        parser.error(f"--init {str(args.init)!r} is not a directory of es_snake runs")
    stem = Path(args.preset).stem
    runs = {s: args.out / f"es_feedback__{stem}__s{s}" for s in seeds}
    args.out.mkdir(parents=True, exist_ok=True)  # a folder that cannot be made fails here
    asked = {s: settings(args, s) for s in seeds}  # every seed's --init run, before any search
    failed = []
    with process_pool(args.jobs) as pool:
        futures = {s: pool.submit(run_seed, asked[s], runs[s]) for s in seeds}
        for s, future in futures.items():
            try:
                r = future.result()
                print(
                    f"{runs[s].name}: {r['evaluations']} evaluations; CoT "
                    f"{r['score']['cost_of_transport']:.4f} at {r['score']['speed_mps']:.3f} m/s "
                    f"(the wave gait's {r['reference']['cost_of_transport']:.4f} at "
                    f"{r['reference']['speed_mps']:.3f} m/s) over the training starts"
                )
            except Exception as err:  # one seed failing costs only that seed
                failed.append(s)
                print(f"{runs[s].name}: failed: {err}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(run_recipe(main, sys.argv[1:]))

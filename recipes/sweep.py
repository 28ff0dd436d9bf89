"""Run a grid of training runs: recipe x preset x joint count x seed.

    python recipes/sweep.py --out artifacts/studies/paper_seeds \\
        --recipes ppo_snake trpo_snake --seeds 0-9
    python recipes/sweep.py --out artifacts/studies/joints --joints 5-16,18 --seeds 0-2
    python recipes/sweep.py ... --ray-address auto      # or RAY_ADDRESS=...: Ray tasks

Each run is ``recipes/{recipe}.py`` in its own process, writing to ``{out}/{run name}/``; the
trailing ``group.field=value`` arguments go to every run. Runs use one env worker each
(``env.num_workers=1``) unless the arguments say otherwise, and the local pool runs as many at
once as there are cores for them. A re-run skips the runs whose ``status.json`` says ok, resumes
the ones killed part-way from ``last.pt``, and retries the failed ones. To stop a local sweep
running in the background, ``kill <its pid>`` (SIGTERM): the runs in progress checkpoint, record
their attempt and stop, and the queued ones never start (exit code 130, as after Ctrl-C). On
Ray, every node must see the same checkout and ``--out`` (a shared filesystem). The exit code is
1 if any run failed.
"""

from __future__ import annotations

from snake_trl.cli import quiet_start

quiet_start(__name__)  # a Ctrl-C while torch loads: "interrupted", exit 130, no traceback

import argparse
import importlib.util
import os
import sys
from pathlib import Path

from snake_trl.cli import dir_arg, ints_arg, only_with, parse_args, run_recipe
from snake_trl.errors import ConfigError
from snake_trl.infra.grid import check_sweep_args, expand_grid
from snake_trl.infra.rundir import config_differences, recorded_config, run_holding
from snake_trl.infra.sweep import (
    SWEEP_MAY_CHANGE,
    ray_host_port,
    run_sweep,
    speaks_grpc,
    summarize_sweep,
)
from snake_trl.sim.config import MAX_JOINTS, MIN_JOINTS
from snake_trl.train.parsing import parse_config, to_dict

RECIPES = Path(__file__).resolve().parent


def recipe_config(recipe: str) -> type:
    """The ``Config`` dataclass of ``recipes/{recipe}.py``."""
    name = f"_sweep_{recipe}"
    spec = importlib.util.spec_from_file_location(name, RECIPES / f"{recipe}.py")
    module = sys.modules[name] = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.Config


def check_runs(specs, out: Path) -> tuple[dict[str, int], dict[str, dict]]:
    """Parse every run's config, env included, before any run starts: a typo or a bad value is
    one error now, not a failure in every run. Returns each run's collector worker count and
    its resolved config (a finished run with other settings is not done)."""
    schemas, workers, configs = {}, {}, {}
    outer = run_holding(out)
    if outer is not None:  # every run would refuse it as it started
        raise ConfigError(f"--out {str(out)!r} lies inside the run directory {str(outer)!r}")
    for spec in specs:
        if spec.recipe not in schemas:
            schemas[spec.recipe] = recipe_config(spec.recipe)
        try:
            cfg = parse_config(schemas[spec.recipe], spec.recipe_args(out / spec.name))
        except ConfigError as err:  # an override one recipe of several refuses: say which
            raise ConfigError(f"{spec.recipe} (run {spec.name}): {err}") from None
        init = getattr(getattr(cfg, "model", None), "feedback_init", None)
        if init is not None and not Path(init).is_file():
            raise ConfigError(f"model.feedback_init={init!r} is not a file; accepted: a checkpoint")
        workers[spec.name], configs[spec.name] = cfg.env.num_workers, to_dict(cfg)
        saved = recorded_config(out / spec.name)
        if saved and same_settings(schemas[spec.recipe], saved, configs[spec.name]):
            configs[spec.name] = saved  # written before a field was added: the same settings
    return workers, configs


def same_settings(schema: type, saved: dict, expected: dict) -> bool:
    """Whether a run's saved config, read by today's `schema` (fields added since take their
    defaults), has the `expected` settings."""
    try:
        now = to_dict(parse_config(schema, [], base=saved))
    except ConfigError:
        return False
    return not config_differences(now, expected, SWEEP_MAY_CHANGE)


def connect_ray(parser, address: str):
    """Join the Ray cluster at `address`. A cluster started with token authentication (the
    default of ``ray start`` since Ray 2.59) takes the token the way Ray documents: the
    ``RAY_AUTH_TOKEN`` variable, a file named by ``RAY_AUTH_TOKEN_PATH``, or
    ``~/.ray/auth_token``."""
    import socket

    host, port = ray_host_port(address)
    if host and port.isdigit():  # host:port: fail fast where no Ray answers (Ray retries long)
        try:
            connection = socket.create_connection((host, int(port)), timeout=10)
        except OSError as err:
            parser.error(f"cannot connect to the Ray cluster at {address}: nothing answers ({err})")
        with connection:
            if not speaks_grpc(connection):
                parser.error(
                    f"cannot connect to the Ray cluster at {address}: something listens there "
                    "but does not answer as a Ray cluster's GCS (a gRPC server) does; accepted: "
                    "the address `ray start --head` prints (its GCS port, 6379 by default, not "
                    "the dashboard's 8265)"
                )
    import ray

    try:
        ray.init(address=address)
    except ConnectionError as err:
        parser.error(
            f"cannot connect to the Ray cluster at {address} ({err}); if it uses token "
            "authentication, give this machine the cluster's token: RAY_AUTH_TOKEN=<the output "
            "of `ray get-auth-token` on the head node>, RAY_AUTH_TOKEN_PATH=<a file holding it> "
            "or a copy at ~/.ray/auth_token"
        )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True, type=dir_arg, help="the sweep's directory")
    parser.add_argument("--recipes", nargs="+", default=["ppo_snake"], help="recipes/ scripts")
    parser.add_argument("--presets", nargs="+", default=["paper"], help="envs/ presets")
    parser.add_argument(
        "--joints",
        type=ints_arg(MIN_JOINTS, MAX_JOINTS),
        default=[],
        help=f"e.g. 5-18, within {MIN_JOINTS}-{MAX_JOINTS} (default: the preset's)",
    )
    parser.add_argument("--seeds", type=ints_arg(0, 2**32 - 1), default=[0], help="e.g. 0-9")
    parser.add_argument("--jobs", type=int, default=None, help="local runs at once (every core)")
    parser.add_argument("--ray-address", default=os.environ.get("RAY_ADDRESS"), help="run on Ray")
    parser.add_argument("--dry-run", action="store_true", help="list the runs and stop")
    parser.add_argument("overrides", nargs="*", help="group.field=value for every run")
    args = parse_args(parser, argv)

    workers = any(a.startswith("env.num_workers=") for a in args.overrides)
    overrides = [*([] if workers else ["env.num_workers=1"]), *args.overrides]
    swallowed = [a for a in [*args.recipes, *args.presets] if "=" in a]
    if swallowed:
        parser.error(
            f"--recipes/--presets took {swallowed}; put group.field=value overrides before "
            "the options, or end the list with --"
        )
    try:
        check_sweep_args(RECIPES, args.recipes, args.overrides, bool(args.joints))
    except ValueError as err:
        parser.error(str(err))
    if args.jobs is not None and args.jobs < 1:
        parser.error(f"--jobs={args.jobs} is out of range; accepted: >= 1")
    if args.ray_address:  # Ray places each run by its CPUs
        only_with(parser, args, "the local pool (no --ray-address or RAY_ADDRESS)", ("jobs",))
    try:
        specs = expand_grid(args.recipes, args.presets, args.seeds, args.joints, overrides)
        workers, configs = check_runs(specs, args.out.resolve())
    except (ConfigError, ValueError) as err:
        parser.error(str(err))
    ray_host_port(args.ray_address)  # a bad address is refused before a dry run too
    if args.dry_run:
        print("\n".join(s.name for s in specs))
        return 0

    def command(spec, run_dir):
        return [sys.executable, str(RECIPES / f"{spec.recipe}.py"), *spec.recipe_args(run_dir)]

    args.out.mkdir(parents=True, exist_ok=True)  # a folder that cannot be made fails here
    if args.ray_address:
        connect_ray(parser, args.ray_address)
    try:
        results = run_sweep(
            specs,
            args.out.resolve(),
            command,
            jobs=args.jobs,
            backend="ray" if args.ray_address else "local",
            cpus_per_run=max(workers.values()),
            cwd=Path.cwd(),
            expected=configs,
        )
    except KeyboardInterrupt as err:
        print(
            f"sweep stopped ({str(err) or 'Ctrl-C'}): the runs in progress checkpointed and "
            "recorded their attempt; the same command resumes them",
            file=sys.stderr,
        )
        return 130
    print(summarize_sweep(results))
    return 0 if all(r["status"] == "ok" for r in results.values()) else 1


if __name__ == "__main__":
    sys.exit(run_recipe(main, sys.argv[1:]))

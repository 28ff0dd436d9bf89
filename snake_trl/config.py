"""One config system for every recipe: dataclass groups, overridden from the command line.

A recipe declares its config as a dataclass of groups (``env``, ``collector``, ``loss``,
``optim``, ``logger``, ``eval``); every field has a one-line docstring. `parse_config` merges
``group.field=value`` arguments onto it with OmegaConf, so an unknown key or a value of the wrong
type is an error that names it.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from typing import Any

from omegaconf import OmegaConf
from omegaconf.errors import OmegaConfBaseException


class ConfigError(ValueError):
    """A bad config value; the message names the key, the value and what is accepted."""


def positive(group: str, **values):
    """Raise `ConfigError` for any of `values` that is not > 0."""
    for name, value in values.items():
        if value <= 0:
            raise ConfigError(f"{group}.{name}={value} is out of range; accepted: > 0")


@dataclass
class EnvConfig:
    preset: str = "paper"
    """An `envs/` preset name or a path to a preset file."""
    overrides: dict[str, Any] = field(default_factory=dict)
    """`SnakeEnv` keyword arguments on top of the preset, e.g. env.overrides.reset_noise=0.1."""
    num_workers: int = 2
    """`ParallelEnv` workers for collection (1 runs the env in the main process)."""

    def __post_init__(self):
        positive("env", num_workers=self.num_workers)


@dataclass
class CollectorConfig:
    total_frames: int = 100_000
    """Environment steps to train for, summed over workers."""
    frames_per_batch: int = 2000
    """Steps per collector batch (split evenly across workers)."""

    def __post_init__(self):
        positive(
            "collector", total_frames=self.total_frames, frames_per_batch=self.frames_per_batch
        )


@dataclass
class OptimConfig:
    lr: float = 2e-4
    """Adam learning rate."""
    max_grad_norm: float = 0.5
    """Gradient norm clip."""

    def __post_init__(self):
        positive("optim", lr=self.lr, max_grad_norm=self.max_grad_norm)


@dataclass
class LoggerConfig:
    backend: str = "csv"
    """A torchrl logger: csv, tensorboard or wandb."""
    run_root: str = "artifacts/runs"
    """Runs go to {run_root}/{recipe}__{preset}__{seed}__{time}/."""
    run_dir: str | None = None
    """Write to exactly this directory instead (tests use it)."""
    progress_bar: bool = True
    """Show a tqdm progress bar."""

    def __post_init__(self):
        accepted = ("csv", "tensorboard", "wandb")
        if self.backend not in accepted:
            raise ConfigError(
                f"logger.backend={self.backend!r} is not known; accepted: {', '.join(accepted)}"
            )


@dataclass
class EvalConfig:
    interval_frames: int = 20_000
    """Run a deterministic evaluation every this many frames, and at the end."""
    episodes: int = 1
    """Evaluation episodes each time (the paper's env resets to one fixed pose)."""
    final_episodes: int = 1
    """Episodes of the final evaluation written to eval.json."""

    def __post_init__(self):
        positive(
            "eval",
            interval_frames=self.interval_frames,
            episodes=self.episodes,
            final_episodes=self.final_episodes,
        )


@dataclass
class RecipeConfig:
    """The groups every training recipe shares; a recipe subclasses it and adds ``loss``."""

    seed: int = 0
    """Seeds torch, the env workers (TorchRL spreads it over them) and the evaluation env."""
    resume: str | None = None
    """A last.pt or best.pt to continue from: frames, weights, optimizers and RNG."""
    env: EnvConfig = field(default_factory=EnvConfig)
    collector: CollectorConfig = field(default_factory=CollectorConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)

    def __post_init__(self):
        if self.seed < 0:
            raise ConfigError(f"seed={self.seed} is out of range; accepted: an integer >= 0")
        batch, workers = self.collector.frames_per_batch, self.env.num_workers
        if batch % workers:
            raise ConfigError(
                f"collector.frames_per_batch={batch} does not split evenly over "
                f"env.num_workers={workers}; accepted: a multiple of {workers}"
            )


def parse_config(schema: type, argv: list[str] | None = None, base: dict | None = None):
    """Build `schema` from its defaults, then `base` (a saved config), then ``key=value`` args.

    Raises `ConfigError` with a one-line message for unknown keys, wrong types or bad values.
    """
    argv = sys.argv[1:] if argv is None else argv
    bad = [a for a in argv if "=" not in a or a.startswith("-")]
    if bad:
        raise ConfigError(
            f"arguments {bad} are not accepted; accepted: group.key=value, "
            "e.g. collector.total_frames=20000"
        )
    try:
        merged = OmegaConf.merge(
            OmegaConf.structured(schema), base or {}, OmegaConf.from_dotlist(argv)
        )
        return OmegaConf.to_object(merged)
    except OmegaConfBaseException as err:
        raise ConfigError(str(err).splitlines()[0] + _where(err)) from None


def _where(err) -> str:
    key = getattr(err, "full_key", None)
    return f" (key: {key})" if key else ""


def to_dict(config) -> dict:
    return OmegaConf.to_container(OmegaConf.structured(config), resolve=True)

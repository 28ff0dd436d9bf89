"""One config system for every recipe: dataclass groups, overridden from the command line.

A recipe declares its config as a dataclass of groups (``env``, ``collector``, ``loss``,
``optim``, ``logger``, ``eval``); every field has a one-line docstring. Each group's
``__post_init__`` checks its fields' ranges with `check`; `snake_trl.train.parsing.parse_config`
builds a config from the command line, and ``--help`` prints every group with its fields,
defaults and docstrings.
"""

from __future__ import annotations

import importlib.util
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from snake_trl.errors import ConfigError, UnknownField
from snake_trl.infra.files import file_in_the_way
from snake_trl.sim.actions import MODE_SETTINGS
from snake_trl.sim.checks import check, positive, unused
from snake_trl.sim.config import SnakeConfig

MAX_SEED = 2**32 - 1
"""Seeds are 32-bit, like the seeds TorchRL's collectors derive for their workers."""


@dataclass
class EnvConfig:
    preset: str = "paper"
    """An `envs/` preset name or a path to a preset file."""
    overrides: dict[str, Any] = field(default_factory=dict)
    """`SnakeEnv` keyword arguments on top of the preset, e.g. env.overrides.reset_noise=0.1."""
    num_workers: int = 2
    """Collector worker processes (1: collect in the main process)."""
    num_envs: int = 10
    """Snakes each worker steps as one batched SnakeEnv, with one policy call per step (10 was
    the fastest of 1, 4 and 10 on 2 cores: benchmarks/RESULTS.md)."""

    def __post_init__(self):
        check("env.num_workers", self.num_workers, 1, 64, integer=True)
        check("env.num_envs", self.num_envs, 1, 4096, integer=True)
        self.snake()  # the preset and every override checked where the config is read

    def snake(self) -> SnakeConfig:
        """The `SnakeConfig` of this group: its preset, then its overrides, every value checked
        with `SnakeEnv`'s own messages, named as ``env.preset`` and ``env.overrides.<field>``."""
        overrides = dict(self.overrides)
        try:
            config = SnakeConfig.from_preset(self.preset, **overrides)
        except UnknownField as err:  # after Python's words: "<field>=<value> is not a ..."
            raise ConfigError(f"env.overrides.{str(err).split(': ', 1)[1]}") from None
        except (TypeError, ValueError) as err:
            said = str(err)  # a nested field's message names it as "<field>.<key>="
            named = next((k for k in overrides if said.startswith((f"{k}=", f"{k}."))), None)
            prefix = "env.overrides." if named else f"env.preset={self.preset}: "
            raise ConfigError(f"{prefix}{err}") from None
        for key, value in overrides.items():  # what the preset's mode would never read
            modes = MODE_SETTINGS.get(key, (config.action_mode,))
            if config.action_mode not in modes:
                raise ConfigError(
                    f"env.overrides.{key}={value!r} has no effect in {config.action_mode!r} "
                    f"mode; accepted: an action_mode of {', '.join(modes)}, or no such override"
                )
        return config


MAX_FRAMES = 10**12
"""The largest budget or batch a config accepts."""
MAX_EPISODES = 10_000
"""The most evaluation episodes a config accepts (``evaluate --episodes`` has the same)."""
MAX_PASSES = 1000
"""The most passes over a batch (epochs) or iterations an update's loop accepts: any larger
count would hold a run in one update for hours (a signal still stops it between minibatches)."""


@dataclass
class CollectorConfig:
    total_frames: int = 100_000
    """Environment steps to train for, summed over workers; rounded up to whole batches."""
    frames_per_batch: int = 2000
    """Steps per collector batch (split evenly across workers)."""
    policy_lag: int = 0
    """Updates the collecting policy is behind: 0 (the workers wait for each update) or 1 (the
    next batch is collected during the update, `snake_trl.train.collection.Batches`; needs
    env.num_workers >= 2)."""

    def __post_init__(self):
        # torch counts frames in int64; 1e12 frames would take decades on any machine
        check("collector.total_frames", self.total_frames, 1, MAX_FRAMES, integer=True)
        check("collector.frames_per_batch", self.frames_per_batch, 1, MAX_FRAMES, integer=True)
        check("collector.policy_lag", self.policy_lag, 0, 1, integer=True)

    def round_up(self, start: int = 0):
        """Round ``total_frames`` up onto the run's grid of whole batches, ``start + k *
        frames_per_batch`` (`start`: a resumed run's checkpoint frames, perhaps of another batch
        size), as TorchRL's collector will collect them: the saved config then holds the frames
        the run really ends at, so it resumes with its own settings. `note` says so, or is
        None."""
        batches = -(-(self.total_frames - start) // self.frames_per_batch)
        rounded = start + batches * self.frames_per_batch
        self.note = None
        if rounded != self.total_frames:
            if batches > 0:
                origin = f" from the checkpoint's {start} frames" if start else ""
                self.note = (
                    f"note: collector.total_frames={self.total_frames} is rounded up to "
                    f"{rounded}, {batches} whole batches of {self.frames_per_batch}{origin}"
                )
            self.total_frames = rounded


@dataclass
class OptimConfig:
    lr: float = 2e-4
    """Adam learning rate."""
    max_grad_norm: float = 0.5
    """Gradient norm clip."""
    compile: bool = False
    """`torch.compile` each minibatch step (PPO: loss, backward, clip, Adam; TRPO: its critic's
    step): the first batch pays the compile; inductor caches it on disk for later runs
    (benchmarks/training_speed.py)."""

    def __post_init__(self):
        check("optim.lr", self.lr, 0, 1, low_open=True)
        positive("optim", max_grad_norm=self.max_grad_norm)


@dataclass
class ModelConfig:
    init_scale: float = 1.0
    """The actor's initial standard deviation, before its tanh squashes it to the action bounds
    (1.0 spans them): a residual mode explores near its equation gait with a small one."""
    zero_init: bool = False
    """Zero the actor's output layer, so the policy starts at the middle of the action bounds
    from every observation (in a residual mode: the equation gait, with no correction)."""
    feedback_init: str | None = None
    """An evolution strategy's checkpoint (recipes/es_snake.py) on the same env: the actor's mean
    is then its feedback policy plus the network (with zero_init, the run starts at that
    policy)."""
    feedback_trainable: bool = False
    """Train the feedback's gains with the network (Adam moves each gain by about optim.lr a
    step, which soon undoes the evolution strategy's optimum); false keeps them and learns the
    network on top."""

    def __post_init__(self):
        check("model.init_scale", self.init_scale, 0, 100, low_open=True)
        not_empty("model.feedback_init", self.feedback_init)
        if self.feedback_init is None:
            unused(self, ("feedback_trainable",), "model.feedback_init=<checkpoint>")


EXPLORATION_NOISES = ("white", "colored", "gsde")


@dataclass
class ExplorationConfig:
    noise: str = "white"
    """How training actions are drawn from the actor's TanhNormal (snake_trl.train.exploration):
    white (a fresh draw every step, the paper's), colored (1/f^beta noise over each episode) or
    gsde (state-dependent noise, its matrix redrawn every gsde_interval steps)."""
    beta: float = 1.0
    """The colored noise's exponent: power spectrum 1/f^beta (0 white, 1 pink, 2 red)."""
    gsde_interval: int = 1
    """gSDE redraws its noise matrix at each reset and every this many env steps."""

    def __post_init__(self):
        if self.noise not in EXPLORATION_NOISES:
            raise ConfigError(
                f"exploration.noise={self.noise!r} is not known; accepted: "
                f"{', '.join(EXPLORATION_NOISES)}"
            )
        check("exploration.beta", self.beta, 0, 4)
        check("exploration.gsde_interval", self.gsde_interval, 1, 10**6, integer=True)
        if self.noise != "colored":
            unused(self, ("beta",), "exploration.noise=colored")
        if self.noise != "gsde":
            unused(self, ("gsde_interval",), "exploration.noise=gsde")


LOGGER_PACKAGES = {"csv": None, "tensorboard": "tensorboard", "wandb": "wandb"}


@dataclass
class LoggerConfig:
    backend: str = "csv"
    """A torchrl logger: csv, tensorboard or wandb."""
    run_root: str = "artifacts/runs"
    """Runs go to {run_root}/{recipe}__{preset}__{seed}__{time}/."""
    run_dir: str | None = None
    """Write to exactly this directory instead; it must not hold another run."""
    progress_bar: bool = True
    """Show a tqdm progress bar."""
    project: str = "snake_trl"
    """The W&B project a wandb run is logged to (the run is named after its directory)."""

    def __post_init__(self):
        for name in ("run_root", "run_dir"):  # refused as it is read, as a command's --out is
            path = getattr(self, name)
            not_empty(f"logger.{name}", path, optional=name == "run_dir")  # " ": a cwd folder
            try:  # a name the system refuses (too long) is said when the run makes it
                under = path and (Path(path) if Path(path).is_file() else file_in_the_way(path))
            except OSError:
                under = None
            if under:
                raise ConfigError(
                    f"logger.{name}={path!r} cannot be a folder: {str(under)!r} is a file; "
                    "accepted: a path whose folders are folders"
                )
        if self.backend not in LOGGER_PACKAGES:
            raise ConfigError(
                f"logger.backend={self.backend!r} is not known; "
                f"accepted: {', '.join(LOGGER_PACKAGES)}"
            )
        if self.backend != "wandb":
            unused(self, ("project",), "logger.backend=wandb")
        package = LOGGER_PACKAGES[self.backend]
        if package and importlib.util.find_spec(package) is None:
            raise ConfigError(
                f"logger.backend={self.backend!r} needs the {package} package, which is not "
                f"installed; install it with: pip install {package}"
            )


@dataclass
class EvalConfig:
    interval_frames: int = 20_000
    """Run a deterministic evaluation every this many frames, and at the end."""
    episodes: int = 1
    """Evaluation episodes each time, from the starts seed, seed + 1, ... of the env (the
    first reset of ``SnakeEnv(seed=k)``, as `snake_trl.sim.metrics.play_policy` scores; the
    paper's env resets to one fixed pose)."""
    final_episodes: int = 1
    """Episodes of the final evaluation written to eval.json, from the same starts."""

    def __post_init__(self):
        check("eval.interval_frames", self.interval_frames, 1, MAX_FRAMES, integer=True)
        for name in ("episodes", "final_episodes"):  # each a whole episode, up to a minute
            check(f"eval.{name}", getattr(self, name), 1, MAX_EPISODES, integer=True)


@dataclass
class RecipeConfig:
    """The groups every training recipe shares; a recipe subclasses it and adds ``loss``."""

    seed: int = 0
    """Seeds torch, the env workers (TorchRL spreads it over them) and the evaluation env."""
    resume: str | None = None
    """A checkpoint to continue from: its last.pt continues the run in place; best.pt, or
    any checkpoint with another logger.run_dir, branches into a new run directory."""
    env: EnvConfig = field(default_factory=EnvConfig)
    collector: CollectorConfig = field(default_factory=CollectorConfig)
    optim: OptimConfig = field(default_factory=OptimConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    exploration: ExplorationConfig = field(default_factory=ExplorationConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)

    def __post_init__(self):
        check("seed", self.seed, 0, MAX_SEED, integer=True)
        not_empty("resume", self.resume)
        batch, workers, envs = (
            self.collector.frames_per_batch,
            self.env.num_workers,
            self.env.num_envs,
        )
        if self.collector.policy_lag and workers < 2:
            raise ConfigError(
                f"collector.policy_lag={self.collector.policy_lag} needs collector worker "
                f"processes to collect during the update; env.num_workers={workers}, accepted: "
                ">= 2 (or collector.policy_lag=0)"
            )
        if batch % (workers * envs):
            raise ConfigError(
                f"collector.frames_per_batch={batch} does not split evenly over "
                f"env.num_workers={workers} x env.num_envs={envs} snakes; accepted: a multiple "
                f"of {workers * envs}"
            )
        if not self.resume:  # a resumed run's budget is rounded from its checkpoint's frames
            self.collector.round_up()


def not_empty(key: str, path: str | None, optional: bool = True) -> None:
    """A path setting (None where it is `optional`) is refused as empty or blank text, from a
    ``config=`` file as on the command line."""
    if isinstance(path, str) and not path.strip():
        none = ", or null for none" if optional else ""
        raise ConfigError(f"{key}={path!r} is not accepted; accepted: a path{none}")


def check_mini_batch(cfg) -> None:
    """A recipe's ``loss.mini_batch_size`` must fit in one collector batch."""
    size, batch = cfg.loss.mini_batch_size, cfg.collector.frames_per_batch
    if size > batch:
        raise ConfigError(
            f"loss.mini_batch_size={size} is out of range; accepted: an integer in "
            f"[1, collector.frames_per_batch={batch}]"
        )

"""One config system for every recipe: dataclass groups, overridden from the command line.

A recipe declares its config as a dataclass of groups (``env``, ``collector``, ``loss``,
``optim``, ``logger``, ``eval``); every field has a one-line docstring. `parse_config` merges
``group.field=value`` arguments onto it with OmegaConf, so an unknown key or a value of the wrong
type is an error that names it, and each group's ``__post_init__`` checks its fields' ranges
with `check`. ``--help`` prints every group with its fields, defaults and docstrings.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import re
import sys
import typing
from dataclasses import dataclass, field
from typing import Any

import yaml
from omegaconf import OmegaConf
from omegaconf.errors import OmegaConfBaseException

from snake_trl.errors import ConfigError
from snake_trl.sim.checks import check, positive
from snake_trl.train.help import config_help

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
        if self.backend not in LOGGER_PACKAGES:
            raise ConfigError(
                f"logger.backend={self.backend!r} is not known; "
                f"accepted: {', '.join(LOGGER_PACKAGES)}"
            )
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
    """Evaluation episodes each time (the paper's env resets to one fixed pose)."""
    final_episodes: int = 1
    """Episodes of the final evaluation written to eval.json."""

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


def check_mini_batch(cfg) -> None:
    """A recipe's ``loss.mini_batch_size`` must fit in one collector batch."""
    size, batch = cfg.loss.mini_batch_size, cfg.collector.frames_per_batch
    if size > batch:
        raise ConfigError(
            f"loss.mini_batch_size={size} is out of range; accepted: an integer in "
            f"[1, collector.frames_per_batch={batch}]"
        )


HELP_FLAGS = ("-h", "--help")


def parse_config(schema: type, argv: list[str] | None = None, base: dict | None = None):
    """Build `schema` from its defaults, then `base` (a saved config), then the files of any
    ``config=path`` args (YAML or JSON, such as a run's ``config.json``; in order), then the
    other ``key=value`` args.

    Raises `ConfigError` with a one-line message for unknown keys, wrong types or bad values.
    ``-h`` or ``--help`` prints `config_help` and exits 0.
    """
    argv = sys.argv[1:] if argv is None else argv
    if any(a in HELP_FLAGS for a in argv):
        print(config_help(schema, sys.modules[schema.__module__].__doc__))
        raise SystemExit(0)
    bad = [a for a in argv if "=" not in a or a.startswith("-")]
    if bad:
        raise ConfigError(
            f"arguments {bad} are not accepted; accepted: group.key=value, "
            "e.g. collector.total_frames=20000 (--help lists them)"
        )
    config_files = [a.split("=", 1)[1] for a in argv if a.startswith("config=")]
    files = [read_config_file(path) for path in config_files]
    argv = [a for a in argv if not a.startswith("config=")]
    args = []
    named = ["the checkpoint's saved config", *(f"config={f}" for f in config_files), *argv]
    try:
        for arg in argv:
            try:
                args.append(_override(schema, arg))
            except yaml.YAMLError as err:  # a value that is not YAML: seed=[1
                reason = str(err).splitlines()[0]
                raise ConfigError(f"{arg}: the value is not YAML ({reason})") from None
        saved = OmegaConf.create(_literal(base or {}))
        for name, tree in zip(named, [saved, *files, *args], strict=True):
            missing = sorted(OmegaConf.missing_keys(tree))
            if missing:  # merged, OmegaConf's missing-value marker would keep the default
                source = "" if name in argv else f"{name}: "
                raise ConfigError(
                    f"{source}{missing[0]}='???' is not accepted (it marks a missing value); "
                    "accepted: a value (--help lists them)"
                )
        merged = OmegaConf.merge(OmegaConf.structured(schema), saved, *files, *args)
        try:
            return OmegaConf.to_object(merged)
        except ConfigError as err:  # a range check: say where the value came from
            raise ConfigError(str(err) + _source(str(err), named, [saved, *files, *args])) from None
    except OmegaConfBaseException as err:
        culprit = _culprit(schema, named[1:], [*files, *args], OmegaConfBaseException)
        where = f" in {culprit}" if culprit.startswith("config=") else f" (from {culprit})"
        raise ConfigError(str(err).splitlines()[0] + _where(err) + where) from None
    except TypeError:  # OmegaConf's merge of a list into a mapping (or back)
        culprit = _culprit(schema, named[1:], [*files, *args], TypeError)
        raise ConfigError(
            f"{culprit}: a value of the wrong shape (a list where a mapping belongs, or "
            "back); accepted: the shape --help shows"
        ) from None


def _source(message: str, names: list[str], trees: list) -> str:
    """`` (from <name>)`` for the last of `trees` that sets the key a range check's `message`
    names (``group.key=value ...``), where that is not the command line; else ``""``."""
    key = message.split("=", 1)[0]
    for name, tree in reversed(list(zip(names, trees, strict=True))):
        if " " not in key and OmegaConf.select(tree, key, default=None) is not None:
            return "" if name.startswith(f"{key}=") else f" (from {name})"
    return ""


def _culprit(schema: type, names: list[str], trees: list, error: type) -> str:
    """The name of the first of `trees` that alone fails to merge into `schema` with `error`."""
    for name, tree in zip(names, trees, strict=False):
        try:
            OmegaConf.merge(OmegaConf.structured(schema), tree)
        except error:
            return name
        except (TypeError, OmegaConfBaseException):
            pass
    return "the config the checkpoint was trained with"


def _override(schema: type, arg: str):
    """One ``key=value`` argument as a config tree. A value for a text field (a path, a name)
    is taken literally: ``logger.run_dir=runs/a #1`` is that whole path, never YAML with a
    comment, and ``${x}`` is those characters, not an interpolation (in every field, an env
    override's too); ``null`` is None where the field admits it, and an empty value is refused.
    A switch takes ``true`` or ``false`` only. Other values are parsed as YAML."""
    key, value = arg.split("=", 1)
    if value == "":
        raise ConfigError(f"{key}='' is not accepted; accepted: a value (null where None is)")
    cls, hint = schema, None
    for part in key.split("."):
        fields = (
            {f.name: f for f in dataclasses.fields(cls)} if dataclasses.is_dataclass(cls) else {}
        )
        if part not in fields:
            if "${" in value and fields == {} and hint is not None:  # under a mapping field
                return _tree(key, _escape(value))
            return OmegaConf.from_dotlist([arg])  # not a field: OmegaConf names the key
        hint = typing.get_type_hints(cls)[part]
        cls = hint
    if hint is bool and value.lower() not in ("true", "false"):
        raise ConfigError(f"{key}={value!r} is not accepted; accepted: true or false")
    if hint not in (str, str | None):
        return OmegaConf.from_dotlist([arg])
    literal = None if value == "null" and hint is not str else value
    if literal is not None:  # taken literally, never as an OmegaConf interpolation
        literal = _escape(literal)
    return _tree(key, literal)


def _tree(key: str, value):
    """``a.b=value`` as the config tree ``{a: {b: value}}``."""
    tree = value
    for part in reversed(key.split(".")):
        tree = {part: tree}
    return OmegaConf.create(tree)


def read_config_file(path: str, shape: str = "group: {field: value}"):
    """A ``config=path`` file as an OmegaConf tree, with a one-line error if it is missing or
    is not a YAML or JSON mapping. Its text is literal, as on the command line: ``${...}`` is
    those characters, never an OmegaConf interpolation (so a file cannot place a run by
    ``${oc.env:HOME}``, and what it says is what the run records)."""
    from pathlib import Path

    if not Path(path).is_file():
        raise ConfigError(f"config={path!r} does not exist or is not a file")
    try:
        tree = OmegaConf.load(path)
    except Exception as err:  # yaml raises its own types for a malformed file
        reason = str(err).splitlines()[0]
        raise ConfigError(f"config={path!r} is not readable as YAML or JSON ({reason})") from None
    if not OmegaConf.is_dict(tree):
        raise ConfigError(f"config={path!r} is not a mapping; accepted: {shape}")
    return OmegaConf.create(_literal(OmegaConf.to_container(tree, resolve=False)))


def _where(err) -> str:
    key = getattr(err, "full_key", None)
    return f" (key: {key})" if key else ""


def to_dict(config) -> dict:
    """A config as plain data, its text as it is (``${x}`` in a path is no interpolation)."""
    return json.loads(json.dumps(dataclasses.asdict(config)))


def _literal(tree):
    """A saved config's text escaped for OmegaConf, so it merges back as the same text."""
    if isinstance(tree, dict):
        return {k: _literal(v) for k, v in tree.items()}
    if isinstance(tree, list):
        return [_literal(v) for v in tree]
    return _escape(tree) if isinstance(tree, str) else tree


def _escape(text: str) -> str:
    """`text` as OmegaConf reads it back: each ``${`` escaped, and the backslashes before it
    doubled, so that ``a\\${x}`` stays a backslash and ``${x}``."""
    return re.sub(r"(\\*)\$\{", lambda m: m[1] * 2 + "\\${", text)

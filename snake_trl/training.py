"""The pieces the training recipes share: env, models, episode logs, runs, checkpoints and
the training loop (`Trainer`). A recipe in ``recipes/`` composes them and adds its update.
"""

from __future__ import annotations

import atexit
import math
import os
import signal
import sys
import time
from functools import partial
from pathlib import Path

import numpy as np
import torch
import tqdm
from tensordict.nn import AddStateIndependentNormalScale, InteractionType, TensorDictModule
from torch import nn
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement
from torchrl.envs import Compose, RewardSum, StepCounter, TransformedEnv
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator
from torchrl.record.loggers import get_logger

from snake_trl.config import ConfigError, parse_config, to_dict
from snake_trl.core import SnakeConfig
from snake_trl.env import SnakeEnv
from snake_trl.metrics import episode_metrics, evaluate, reached_target, summarize
from snake_trl.presets import load_preset
from snake_trl.rundir import (
    LockHeld,
    RunLock,
    read_eval,
    run_files,
    write_atomic,
    write_json_atomic,
    write_text_atomic,
)
from snake_trl.transforms import EpisodeEnergy

HIDDEN = (100, 50, 25)
"""The paper's actor and critic: three tanh layers of 100, 50 and 25 units (Tables IV, V)."""

EPISODE_KEYS = (
    "episode_return",
    "episode_steps",
    "time_to_target_s",
    "speed_mps",
    "mean_power_w",
    "mean_abs_power_w",
    "cost_of_transport",
    "reached",
    "physics_fault",
)


# -- the env ----------------------------------------------------------------------------------
def env_kwargs(env_cfg) -> dict:
    """The `SnakeEnv` keyword arguments of an ``env`` config group: preset, then overrides."""
    try:
        kwargs = {**load_preset(env_cfg.preset), **dict(env_cfg.overrides)}
        SnakeConfig(**kwargs)  # check every value now, with SnakeEnv's own messages
    except (TypeError, ValueError) as err:
        raise ConfigError(f"env: {err}") from None
    return kwargs


def make_env(kwargs: dict, seed: int, num_envs: int | None = None) -> TransformedEnv:
    """`SnakeEnv` (of `num_envs` snakes, if given) with episode meters: every step carries
    ``step_count``, ``episode_reward`` and the `EpisodeEnergy` totals."""
    dt = SnakeConfig(**kwargs).control_dt
    return TransformedEnv(
        SnakeEnv(**{**kwargs, "seed": seed, "num_envs": num_envs}),
        Compose(StepCounter(), RewardSum(), EpisodeEnergy(dt=dt)),
    )


def _worker_env(kwargs: dict, num_envs: int | None = None) -> TransformedEnv:
    """A collector worker's env; `Collector.set_seed` seeds it. A terminal's Ctrl-C reaches
    every process of the group; the workers ignore it so that the parent can finish its batch,
    checkpoint and shut them down."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    return make_env(kwargs, seed=0, num_envs=num_envs)


def episode_records(data, kwargs: dict) -> list[dict]:
    """The metrics of every episode that ended in a collector batch."""
    cfg = SnakeConfig(**kwargs)
    ended = data["next"][data["next", "done"].squeeze(-1)]
    return [
        {"physics_fault": bool(ep["physics_fault"].item())}
        | episode_metrics(
            reached=reached_target(ep),
            steps=int(ep["step_count"].item()),
            dt=cfg.control_dt,
            progress_m=ep["episode_progress_m"].item(),
            joint_energy_j=ep["episode_joint_energy_j"].double().numpy(),
            abs_energy_j=ep["episode_abs_energy_j"].item(),
            total_mass_kg=cfg.total_mass,
            episode_return=ep["episode_reward"].item(),
        )
        for ep in ended.unbind(0)
    ]


# -- the models -------------------------------------------------------------------------------
def make_models(
    kwargs: dict,
    interaction: InteractionType = InteractionType.RANDOM,
    init_scale: float = 1.0,
) -> tuple[ProbabilisticActor, ValueOperator]:
    """The paper's actor (a TanhNormal over the action bounds) and critic, for env `kwargs`.

    `interaction` is the actor's behaviour outside any ``set_exploration_type`` context;
    `init_scale` the actor's initial standard deviation before the tanh.
    """
    cfg = SnakeConfig(**kwargs)
    n_obs, n_act = cfg.observation_size, len(cfg.action_low)
    low = torch.as_tensor(cfg.action_low, dtype=torch.float32)
    high = torch.as_tensor(cfg.action_high, dtype=torch.float32)
    actor_net = nn.Sequential(
        MLP(
            in_features=n_obs, out_features=n_act, num_cells=list(HIDDEN), activation_class=nn.Tanh
        ),
        AddStateIndependentNormalScale(n_act, scale_lb=1e-4, init_value=math.log(init_scale)),
    )
    actor = ProbabilisticActor(
        TensorDictModule(actor_net, in_keys=["observation"], out_keys=["loc", "scale"]),
        in_keys=["loc", "scale"],
        distribution_class=TanhNormal,
        distribution_kwargs={"low": low, "high": high, "tanh_loc": False},
        return_log_prob=True,
        default_interaction_type=interaction,
    )
    critic = ValueOperator(
        MLP(in_features=n_obs, out_features=1, num_cells=list(HIDDEN), activation_class=nn.Tanh),
        in_keys=["observation"],
    )
    return actor, critic


# -- collection -------------------------------------------------------------------------------
def make_collector(
    kwargs: dict,
    seed: int,
    actor,
    frames_per_batch: int,
    total_frames: int,
    num_workers: int = 1,
    start_frames: int = 0,
    num_envs: int | None = None,
) -> Collector:
    """A TorchRL `Collector` that runs `actor` on `make_env(kwargs)` for `total_frames` frames.

    Each env is a batched `SnakeEnv` of `num_envs` snakes (None: one unbatched snake), stepped
    with one policy call per step. With ``num_workers > 1`` it is TorchRL's synchronous
    multi-process collector: each worker process runs its own env and a copy of the actor and
    returns ``frames_per_batch / num_workers`` frames, stacked into a ``(num_workers,
    num_envs, T)`` batch, so no env step waits on a message between processes. TorchRL seeds
    each worker's env and torch RNG from `seed`; on top of that `_BatchSeed` reseeds every
    worker's RNG before each batch, so a run resumed at `start_frames` samples the same
    exploration noise as one that never stopped.
    """
    if num_workers == 1:
        return Collector(
            make_env(kwargs, seed, num_envs),
            actor,
            frames_per_batch=frames_per_batch,
            total_frames=total_frames,
            auto_register_policy_transforms=False,
        )
    collector = Collector(
        [partial(_worker_env, kwargs, num_envs)] * num_workers,
        actor,
        num_collectors=num_workers,
        sync=True,
        frames_per_batch=frames_per_batch,
        total_frames=total_frames,
        cat_results="stack",
        pre_collect_hook=_BatchSeed(seed, start_frames // frames_per_batch),
        auto_register_policy_transforms=False,
    )
    collector.set_seed(seed)
    return collector


class _BatchSeed:
    """Called in each collector worker before each batch: seeds torch from (the run's seed, the
    worker's own seed, the batch index). The workers' RNG states are not in a checkpoint; this
    makes them a function of where the run is."""

    def __init__(self, seed: int, batch: int):
        self.seed, self.batch, self.worker_seed = seed, batch, None

    def __call__(self):
        if self.worker_seed is None:
            self.worker_seed = torch.initial_seed()  # what Collector.set_seed gave this worker
        entropy = [self.seed, self.worker_seed, self.batch]
        torch.manual_seed(int(np.random.SeedSequence(entropy).generate_state(1, np.uint64)[0]))
        self.batch += 1


def make_minibatch_buffer(frames_per_batch: int, mini_batch_size: int) -> TensorDictReplayBuffer:
    """A replay buffer holding one batch; iterating it yields one epoch of shuffled minibatches."""
    return TensorDictReplayBuffer(
        storage=LazyTensorStorage(frames_per_batch),
        sampler=SamplerWithoutReplacement(),
        batch_size=mini_batch_size,
    )


# -- checkpoints ------------------------------------------------------------------------------
def save_atomic(obj, path: Path):
    """torch.save to a temporary file, then rename: a kill never leaves a half-written file."""
    write_atomic(path, lambda tmp: torch.save(obj, tmp))


def load_checkpoint(path, *, for_resume: bool = False) -> dict:
    """A recipe checkpoint, with a one-line error if it is missing, unreadable or not one of
    ours; `for_resume` also asks for the training state a resume needs."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"checkpoint {str(path)!r} does not exist or is not a file")
    if path.stat().st_size == 0:
        raise ConfigError(f"checkpoint {str(path)!r} is empty (0 bytes)")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # torch raises many types for a corrupt file
        reason = f"{type(err).__name__}: {err}".splitlines()[0]
        raise ConfigError(
            f"checkpoint {str(path)!r} is not readable as a torch checkpoint ({reason})"
        ) from None
    needed = {"actor", "env_kwargs"}
    if for_resume:
        needed |= {"recipe", "config", "critic", "frames", "best_score", "rng"}
    missing = sorted(needed - set(ckpt)) if isinstance(ckpt, dict) else sorted(needed)
    if missing:
        raise ConfigError(
            f"checkpoint {str(path)!r} is not a snake_trl recipe checkpoint "
            f"(missing: {', '.join(missing)})"
        )
    return ckpt


def load_env(path, **overrides) -> SnakeEnv:
    """Rebuild the `SnakeEnv` a checkpoint was trained on (`overrides` change its kwargs)."""
    return SnakeEnv(**{**load_checkpoint(path)["env_kwargs"], **overrides})


def load_policy(path) -> ProbabilisticActor:
    """The deterministic policy of a checkpoint: ``observation`` -> the distribution's mode."""
    ckpt = load_checkpoint(path)
    actor, _ = make_models(ckpt["env_kwargs"], InteractionType.DETERMINISTIC)
    actor.load_state_dict(ckpt["actor"])
    return actor.eval()


# -- runs -------------------------------------------------------------------------------------
class Run:
    """A run directory: resolved config, logger, checkpoints and the final evaluation.

    ``{run_root}/{recipe}__{preset}__{seed}__{time}/`` (or ``logger.run_dir``) holds
    ``config.json``, ``logs/`` (the torchrl logger's files), ``last.pt``, ``best.pt`` and
    ``eval.json``. The run holds the directory's `RunLock` while it lives. A new run refuses a
    directory that already holds a run; ``resume=<dir>/last.pt`` continues that run in place,
    and a resume from any other checkpoint (``best.pt``, or with another ``logger.run_dir``)
    branches into a new directory, leaving the original run as it was.
    """

    def __init__(self, recipe: str, cfg, frames: int = 0):
        self.recipe, self.cfg = recipe, cfg
        self.dir, self.in_place = self._directory(recipe, cfg)
        self.lock = RunLock(self.dir)
        try:
            self.dir.mkdir(parents=True, exist_ok=True)
            self.lock.acquire()
        except LockHeld as err:
            raise ConfigError(f"logger.run_dir: {err}") from None
        except OSError as err:
            raise ConfigError(
                f"logger.run_dir={str(self.dir)!r} cannot be used: {_why(err)}"
            ) from None
        atexit.register(self.lock.release)
        try:
            self._open(cfg, frames)
        except BaseException:
            self.lock.release()
            raise

    def _open(self, cfg, frames: int):
        held = run_files(self.dir)
        if held and not self.in_place:
            raise ConfigError(
                f"logger.run_dir={str(self.dir)!r} already holds a run ({', '.join(held)}); "
                "choose a new directory, or continue that run with "
                f"resume={self.dir / 'last.pt'}"
            )
        if cfg.resume and not self.in_place:
            print(f"resume={cfg.resume} branches into a new run directory: {self.dir}")
        if self.in_place:
            self._drop_rows_after(frames)
        try:
            write_json_atomic(to_dict(cfg), self.dir / "config.json")
        except OSError as err:
            raise ConfigError(
                f"logger.run_dir={str(self.dir)!r} cannot be used: {_why(err)}"
            ) from None
        self.logger = get_logger(
            cfg.logger.backend, logger_name=str(self.dir), experiment_name="logs"
        )

    @staticmethod
    def _directory(recipe: str, cfg) -> tuple[Path, bool]:
        """The run's directory, and whether the run continues the one already in it."""
        resume = Path(cfg.resume).resolve() if cfg.resume else None
        if cfg.logger.run_dir:
            directory = Path(cfg.logger.run_dir)
        elif resume is not None and resume.name == "last.pt":
            directory = resume.parent
        else:
            preset = Path(cfg.env.preset).stem
            stamp = time.strftime("%Y%m%d-%H%M%S")
            base = Path(cfg.logger.run_root) / f"{recipe}__{preset}__{cfg.seed}__{stamp}"
            directory, n = base, 1
            while directory.exists():  # another run of the same name started this second
                n += 1
                directory = base.with_name(f"{base.name}-{n}")
        in_place = resume is not None and resume == (directory / "last.pt").resolve()
        return directory, in_place

    def _drop_rows_after(self, frames: int):
        """A run killed after logging a batch but before its checkpoint would log that batch
        twice on resume: drop the CSV rows past the checkpoint's frames (and a row cut off
        mid-write). Other logger backends keep what they wrote."""
        for path in sorted((self.dir / "logs").glob("**/*.csv")):
            lines = path.read_text().splitlines()
            kept = [line for line in lines if _step(line) is not None and _step(line) <= frames]
            if kept != lines:
                write_text_atomic("".join(f"{line}\n" for line in kept), path)

    def log(self, metrics: dict, step: int):
        """Log scalars; NaN (a time to target never reached) is logged as NaN, not dropped."""
        for name, value in metrics.items():
            self.logger.log_scalar(name, float(value), step=step)

    def save(self, name: str, state: dict):
        save_atomic(
            {"recipe": self.recipe, "config": to_dict(self.cfg), **state}, self.dir / f"{name}.pt"
        )

    def close(self):
        self.lock.release()


def _step(line: str) -> int | None:
    step, sep, value = line.partition(",")
    try:
        float(value)
        return int(step) if sep else None
    except ValueError:
        return None


def _why(err: OSError) -> str:
    return err.strerror or str(err) if not err.filename else f"{err.strerror}: {err.filename}"


class TrainingError(RuntimeError):
    """Training cannot go on (a diverged update, an env that only faults); the message says
    why, and the last good ``last.pt`` is kept."""


class _StopRequest:
    """SIGINT and SIGTERM ask the loop to stop at the end of the current batch, so the
    checkpoint it writes never holds a half-applied update."""

    SIGNALS = (signal.SIGINT, signal.SIGTERM)

    def __init__(self):
        self.requested = None
        self._previous = {sig: signal.signal(sig, self._request) for sig in self.SIGNALS}

    def _request(self, signum, frame):
        self.requested = signal.Signals(signum).name

    def restore(self):
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)


def load_recipe_config(schema: type, recipe: str, argv: list[str]):
    """A recipe's config from ``key=value`` args; with ``resume=path``, the checkpoint's config
    under the new args (its ``logger.run_dir`` only if the args name it again). Returns
    (config, checkpoint or None)."""
    cfg = parse_config(schema, argv)
    if not cfg.resume:
        return cfg, None
    ckpt = load_checkpoint(cfg.resume, for_resume=True)
    if ckpt["recipe"] != recipe:
        raise ConfigError(f"resume={cfg.resume!r} is a {ckpt['recipe']} checkpoint, not {recipe}")
    base = {**ckpt["config"], "logger": {**ckpt["config"].get("logger", {}), "run_dir": None}}
    return parse_config(schema, argv, base=base), ckpt


class Trainer:
    """The loop every recipe shares; the recipe passes its own ``update(data) -> metrics``.

    Each collector batch: log every episode that ended in it (``train/*``), call `update`, log
    its metrics (``losses/*``) and the timing (``charts/*``), evaluate deterministically every
    ``eval.interval_frames`` (``eval/*``, keeping ``best.pt``), and write ``last.pt``. At the
    end, a final evaluation goes to ``eval.json``. SIGINT or SIGTERM stops it at the end of the
    current batch, after ``last.pt``, with exit code 130. Resuming restores the frame count, the
    weights, the torch RNG and everything in `state` (the optimizers, and the minibatch sampler,
    which carries a pre-drawn permutation from one batch to the next), so a run resumed where its
    episodes end is bit-identical to one that was never stopped (without reset noise: the
    envs' own generators are seeded afresh). A checkpoint that already has every frame (a run
    stopped during its final evaluation) goes straight to the final evaluation.
    """

    def __init__(
        self,
        recipe: str,
        cfg,
        kwargs: dict,
        actor,
        critic,
        state: dict,
        checkpoint: dict | None = None,
    ):
        self.recipe, self.cfg, self.kwargs = recipe, cfg, kwargs
        self.actor, self.critic, self.state = actor, critic, state
        self.frames, self.best_score, self._rng_state = 0, -float("inf"), None
        if checkpoint is not None:
            if "state" not in checkpoint:
                raise ConfigError(
                    f"resume={cfg.resume!r} holds no training state to resume "
                    "(an older checkpoint); load_policy still reads it"
                )
            _check_same_shapes(checkpoint["env_kwargs"], kwargs, cfg.resume)
            actor.load_state_dict(checkpoint["actor"])
            critic.load_state_dict(checkpoint["critic"])
            missing = sorted(set(state) - set(checkpoint["state"]))
            if missing:
                raise ConfigError(
                    f"resume={cfg.resume!r} holds no {', '.join(missing)} state: it was trained "
                    "with another setting (objective.name?); start a new run instead"
                )
            for name, obj in state.items():
                obj.load_state_dict(checkpoint["state"][name])
            self._rng_state = checkpoint["rng"]  # restored when training starts, see train()
            self.frames, self.best_score = checkpoint["frames"], checkpoint["best_score"]
        if self.frames > cfg.collector.total_frames:  # equal: stopped in its final evaluation
            raise ConfigError(
                f"collector.total_frames={cfg.collector.total_frames} is below "
                f"the {self.frames} frames the checkpoint already has"
            )
        # only a run that will go ahead touches its directory
        self.run = Run(recipe, cfg, self.frames)
        if getattr(cfg.collector, "note", None):
            print(cfg.collector.note, file=sys.stderr)
        previous = read_eval(self.run.dir)
        if self.run.in_place and previous and self.frames < cfg.collector.total_frames:
            # training goes on past a finished evaluation: keep it, under its frame count
            os.replace(self.run.dir / "eval.json", self.run.dir / f"eval_{previous['frames']}.json")

    @property
    def remaining_frames(self) -> int:
        return self.cfg.collector.total_frames - self.frames

    def checkpoint(self, name: str):
        self.run.save(
            name,
            {
                "frames": self.frames,
                "best_score": self.best_score,
                "env_kwargs": self.kwargs,
                "actor": self.actor.state_dict(),
                "critic": self.critic.state_dict(),
                "state": {k: obj.state_dict() for k, obj in self.state.items()},
                "rng": torch.get_rng_state(),
            },
        )

    def evaluation(self, episodes: int) -> tuple[dict, list[dict]]:
        summary, results = evaluate_policy(self.actor, self.kwargs, episodes, self.cfg.seed)
        self.run.log({f"eval/{k}": v for k, v in summary.items()}, self.frames)
        if summary["episode_return"] > self.best_score:
            self.best_score = summary["episode_return"]
            self.checkpoint("best")
        return summary, results

    def train(self, collector, update) -> dict:
        cfg, run = self.cfg, self.run
        total, interval = cfg.collector.total_frames, cfg.eval.interval_frames
        next_eval = (self.frames // interval + 1) * interval
        pbar = tqdm.tqdm(
            total=total, initial=self.frames, file=sys.stdout, disable=not cfg.logger.progress_bar
        )
        if self._rng_state is not None:
            # Building the collector and its workers draws from the RNG; a resumed run restores
            # the state here, where the uninterrupted run would draw its next batch.
            torch.set_rng_state(self._rng_state)
        stop = _StopRequest()
        start = time.perf_counter()
        try:
            for data in collector:
                collected = time.perf_counter()
                before, self.frames = self.frames, self.frames + data.numel()
                episodes = episode_records(data, self.kwargs)
                for episode in episodes:
                    run.log({f"train/{k}": episode[k] for k in EPISODE_KEYS}, self.frames)
                    pbar.set_postfix(
                        reward=f"{episode['episode_return']:.1f}",
                        power=f"{episode['mean_abs_power_w']:.1f}W",
                    )
                _check_faults(episodes, before, self.frames, self.kwargs)
                metrics = update(data)
                _check_finite(metrics, {"actor": self.actor, "critic": self.critic}, before)
                run.log({f"losses/{k}": v for k, v in metrics.items()}, self.frames)
                collector.update_policy_weights_()
                now = time.perf_counter()
                run.log(
                    {
                        "charts/frames_per_s": data.numel() / (now - start),
                        "charts/collect_s": collected - start,
                        "charts/update_s": now - collected,
                    },
                    self.frames,
                )
                start = now
                pbar.update(self.frames - pbar.n)
                if next_eval <= self.frames < total:  # the final evaluation covers the last
                    next_eval += interval
                    self.evaluation(cfg.eval.episodes)
                self.checkpoint("last")
                if stop.requested:
                    print(
                        f"stopped by signal {stop.requested} at {self.frames} frames; "
                        f"resume with resume={run.dir / 'last.pt'}"
                    )
                    raise SystemExit(130)
        except BaseException:
            stop.restore()
            run.close()
            raise
        finally:
            pbar.close()
            collector.shutdown()

        try:  # a signal now waits for eval.json
            summary, episodes = self.evaluation(cfg.eval.final_episodes)
            write_json_atomic(
                {"frames": self.frames, "summary": summary, "episodes": episodes},
                run.dir / "eval.json",
            )
        finally:
            stop.restore()
            run.close()
        shown = ("reach_rate", "time_to_target_s", "speed_mps", "mean_abs_power_w")
        print(
            f"{self.frames} frames; final evaluation: "
            + ", ".join(f"{k}={summary[k]:.3f}" for k in shown)
        )
        print(f"run directory: {run.dir}")
        return summary


FAULT_SHARE = 0.5
"""A batch in which more than this share of the ended episodes were physics faults stops the run."""
MIN_FAULT_EPISODES = 4


FAULT_FRAMES = 0.01
"""... and at least this share of its frames ended an episode by a fault: a few faults in a
batch where few episodes end (long healthy episodes) do not stop a run."""


def _check_faults(episodes: list[dict], before: int, after: int, kwargs: dict):
    """Stop a run whose env mostly faults: it would learn from nothing but broken physics."""
    faults = sum(e["physics_fault"] for e in episodes)
    many = faults >= FAULT_FRAMES * (after - before)
    if len(episodes) >= MIN_FAULT_EPISODES and faults > FAULT_SHARE * len(episodes) and many:
        raise TrainingError(
            f"{faults} of the {len(episodes)} episodes that ended in frames {before}-{after} "
            "were physics faults (a non-finite state, a body off the plane or an acceleration "
            "no friction can give); the env settings are not physical: check env.overrides "
            f"and the preset ({', '.join(f'{k}={v}' for k, v in sorted(kwargs.items()))})"
        )


def _check_finite(metrics: dict, models: dict, before: int):
    """Stop at the first update that left a loss or a weight non-finite, before it is saved."""
    bad = [f"{k}={v}" for k, v in metrics.items() if k.startswith("loss") and not math.isfinite(v)]
    for name, model in models.items():
        tensors = list(model.state_dict().values())
        broken = sum(not torch.isfinite(t).all() for t in tensors if t.is_floating_point())
        if broken:
            bad.append(f"{broken} of {len(tensors)} {name} tensors not finite")
    if bad:
        raise TrainingError(
            f"the update after frame {before} diverged ({'; '.join(bad)}); "
            "last.pt still holds the run before it: lower optim.lr or check the loss settings"
        )


def _check_same_shapes(saved: dict, now: dict, path: str):
    """The networks of a checkpoint fit only an env with the same observation and action."""
    a, b = SnakeConfig(**saved), SnakeConfig(**now)
    for name in ("num_joints", "action_mode", "include_joint_state"):
        if getattr(a, name) != getattr(b, name):
            raise ConfigError(
                f"resume={path!r} was trained with {name}={getattr(a, name)!r}; "
                f"the env now has {name}={getattr(b, name)!r}"
            )


def run_recipe(main, argv: list[str]):
    """Run a recipe's ``main(argv)``: a `ConfigError` exits with 2 and a `TrainingError` with 1,
    each with a one-line message."""
    try:
        main(argv)
    except ConfigError as err:
        print(f"error: {err}", file=sys.stderr)
        raise SystemExit(2) from None
    except TrainingError as err:
        print(f"error: {err}", file=sys.stderr)
        raise SystemExit(1) from None


def evaluate_policy(actor, kwargs: dict, episodes: int, seed: int) -> tuple[dict, list[dict]]:
    """Deterministic episodes of `actor` on a fresh env: (summary, per-episode metrics)."""
    env = SnakeEnv(**{**kwargs, "seed": seed})
    try:
        results = evaluate(env, actor, episodes=episodes)
    finally:
        env.close()
    return summarize(results), results

"""The training loop every recipe shares (`Trainer`) and its stop conditions.

The pieces a recipe composes live beside it, each imported from its own module:
`snake_trl.train.models` (the actor and critic), `snake_trl.train.collection` (env, collector,
minibatch buffer, episode logs), `snake_trl.train.checkpoints` and `snake_trl.train.run` (run
directories)."""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass

import torch
import tqdm

from snake_trl.errors import ConfigError, RunFinished, TrainingError
from snake_trl.infra.files import write_json_atomic
from snake_trl.infra.rundir import finished_run, recorded_config
from snake_trl.sim.config import SnakeConfig
from snake_trl.sim.keys import EPISODE_KEYS
from snake_trl.sim.metrics import play_policy, summarize
from snake_trl.train.checkpoints import (
    _check_same_shapes,
    check_same_actor,
    load_state,
    load_weights,
)
from snake_trl.train.collection import (
    Batches,
    episode_records,
)
from snake_trl.train.config import EvalConfig
from snake_trl.train.run import Run
from snake_trl.train.signals import Stopped, StopRequest, signal_stops_collection


@dataclass(frozen=True)
class Recipe:
    """What a recipe declares once: its `name` (its script ``recipes/<name>.py``, its run
    directories and sweeps) and the `label` its runs carry in checkpoints and ``eval.json``,
    by which reports and plots name them."""

    name: str
    label: str


class Trainer:
    """The loop every recipe shares; the recipe passes its own ``update(data) -> metrics``.

    `models` are the recipe's networks by name: each is checkpointed and restored under its
    name, every update is checked for non-finite weights in all of them, and ``"actor"`` is the
    one evaluated (and the one `load_policy` reads back).

    Each collector batch: log every episode that ended in it (``train/*``), call `update`, log
    its metrics (``losses/*``) and the timing (``charts/*``), evaluate deterministically every
    ``eval.interval_frames`` (``eval/*``, keeping ``best.pt``), and write ``last.pt``. At the
    end, a final evaluation goes to ``eval.json``. SIGINT or SIGTERM stops it at the end of the
    current batch, after ``last.pt``, with exit code 130 (during the final evaluation: at its
    next step, without ``eval.json``). Resuming restores the frame count, the
    weights, the torch RNG and everything in `state` (the optimizers, and the minibatch sampler,
    which carries a pre-drawn permutation from one batch to the next), so a run resumed where its
    episodes end is bit-identical to one that was never stopped (without reset noise: the
    envs' own generators are seeded afresh). A checkpoint that already has every frame (a run
    stopped during its final evaluation) goes straight to the final evaluation.
    """

    def __init__(
        self,
        recipe: Recipe,
        cfg,
        snake: SnakeConfig,
        models: dict[str, torch.nn.Module],
        state: dict,
        checkpoint: dict | None = None,
    ):
        if "actor" not in models or RESERVED & set(models):
            raise ValueError(
                f"models={sorted(models)}: they must include the 'actor' (it is evaluated, and "
                f"load_policy reads it) and none of {sorted(RESERVED)}"
            )
        self.recipe, self.cfg, self.snake = recipe, cfg, snake
        self.models, self.actor, self.state = models, models["actor"], state
        self.frames, self.best_score, self._rng_state = 0, -float("inf"), None
        self._lagged, self._batches, self._stop = None, None, None
        if checkpoint is not None:
            if "state" not in checkpoint:
                raise ConfigError(
                    f"resume={cfg.resume!r} holds no training state to resume "
                    "(an older checkpoint); load_policy still reads it"
                )
            _check_same_shapes(checkpoint["env_kwargs"], snake.to_dict(), cfg.resume)
            check_same_actor(checkpoint, cfg)
            for name, model in models.items():
                load_weights(model, checkpoint[name], cfg.resume, name)
            missing = sorted(set(state) - set(checkpoint["state"]))
            if missing:
                raise ConfigError(
                    f"resume={cfg.resume!r} holds no {', '.join(missing)} state: it was trained "
                    "with another setting (objective.name?); start a new run instead"
                )
            for name, obj in state.items():
                try:
                    load_state(obj, checkpoint["state"][name])
                except (AttributeError, KeyError, RuntimeError, TypeError, ValueError) as err:
                    reason = f"{type(err).__name__}: {err}".splitlines()[0]
                    raise ConfigError(
                        f"resume={cfg.resume!r}: its state.{name} does not fit this run's "
                        f"({reason}); start a new run instead"
                    ) from None
            self._rng_state = checkpoint["rng"]  # restored when training starts, see train()
            self._lagged = checkpoint.get("lagged_actor")  # the weights of the batch in flight
            self.frames, self.best_score = checkpoint["frames"], checkpoint["best_score"]
        if self.frames > cfg.collector.total_frames:  # equal: stopped in its final evaluation
            raise ConfigError(
                f"collector.total_frames={cfg.collector.total_frames} is below "
                f"the {self.frames} frames the checkpoint already has"
            )
        if checkpoint is not None and self.frames == cfg.collector.total_frames:
            directory, in_place = Run._directory(recipe.name, cfg)
            if not in_place:  # a branch at its checkpoint's frames would train nothing
                raise ConfigError(
                    f"collector.total_frames={self.frames} is the checkpoint's own frames: a "
                    f"branch would train nothing; accepted: more than {self.frames}"
                )
            if in_place and finished_run(directory):
                if not recorded_config(directory):  # lost or torn: the checkpoint's holds
                    write_json_atomic(checkpoint["config"], directory / "config.json")
                raise RunFinished(
                    f"{directory} is finished at its budget, {self.frames} frames; nothing to do "
                    "(a larger collector.total_frames trains it further)"
                )
        # only a run that will go ahead touches its directory
        logger_state = None if checkpoint is None else checkpoint.get("logger")
        self.run = Run(recipe.name, cfg, self.frames, logger_state)
        if getattr(cfg.collector, "note", None):
            print(cfg.collector.note, file=sys.stderr)

    @property
    def remaining_frames(self) -> int:
        return self.cfg.collector.total_frames - self.frames

    def checkpoint(self, name: str):
        lagged = self._batches.lagged if self._batches else None
        self.run.save(
            name,
            {
                "label": self.recipe.label,
                "frames": self.frames,
                "best_score": self.best_score,
                "env_kwargs": self.snake.to_dict(),
                **{name: model.state_dict() for name, model in self.models.items()},
                "state": {k: obj.state_dict() for k, obj in self.state.items()},
                "rng": torch.get_rng_state(),
                **({} if lagged is None else {"lagged_actor": lagged.state_dict()}),
            },
        )

    def check_stop(self) -> None:
        """Called by a recipe's update between its gradient steps: a signal (SIGINT, SIGTERM)
        that arrived during the update stops it there, its batch dropped, so a long update
        never keeps a stop waiting; ``last.pt`` keeps the run as it was before the batch."""
        if self._stop is not None and self._stop.requested:
            raise Stopped(self._stop.requested)

    def horizon(self) -> dict | None:
        """The effective horizon of the recipe's discount (``loss.gamma``), ``1 / (1 - gamma)``
        decisions of `step_dt` each: what the run log and ``eval.json`` state. None for a
        recipe without a discount."""
        gamma = getattr(getattr(self.cfg, "loss", None), "gamma", None)
        if gamma is None:
            return None
        decisions, seconds = self.snake.horizon(gamma)
        step = self.snake.step_dt
        return {"gamma": gamma, "step_s": step, "decisions": decisions, "seconds": seconds}

    def evaluation(self, episodes: int, stop=None) -> tuple[dict, list[dict]]:
        summary, results = evaluate_policy(self.actor, self.snake, episodes, self.cfg.seed, stop)
        self.run.log({f"eval/{k}": v for k, v in summary.items()}, self.frames)
        if summary["episode_return"] > self.best_score:
            self.best_score = summary["episode_return"]
            self.checkpoint("best")
        return summary, results

    def train(self, collector, update, policy=None) -> dict:
        """Train on `collector`'s batches with the recipe's `update`; `policy` is the collector's
        policy where it is not the actor itself (`snake_trl.train.exploration.exploring_policy`):
        its weights are the actor's, sent to the workers between batches."""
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
        stop = self._stop = StopRequest()
        horizon = self.horizon()
        if horizon:
            print(
                f"horizon: gamma={horizon['gamma']} with a decision every "
                f"{horizon['step_s']:.4g} s (env action_repeat={self.snake.action_repeat}) is "
                f"{horizon['decisions']:.4g} decisions, {horizon['seconds']:.4g} s",
                flush=True,
            )
            if self.frames == 0:  # once per run: a resumed run has it in its logs
                run.log({f"charts/horizon_{k}": horizon[k] for k in ("decisions", "seconds")}, 0)
        if next_eval >= total and cfg.eval.episodes != EvalConfig.episodes:  # said, not dropped
            print(
                f"note: eval.episodes={cfg.eval.episodes} is not used: eval.interval_frames="
                f"{interval} leaves no evaluation before the final one (eval.final_episodes)"
            )
        start = time.perf_counter()
        lag, batches, failed = getattr(cfg.collector, "policy_lag", 0), None, False
        try:
            policy = self.actor if policy is None else policy
            self._batches = batches = Batches(collector, policy, lag, self._lagged)
            for data in signal_stops_collection(batches, stop, run.dir / "last.pt"):
                collected = time.perf_counter()
                before, self.frames = self.frames, self.frames + data.numel()
                episodes = episode_records(data, self.snake)
                for episode in episodes:
                    run.log({f"train/{k}": episode[k] for k in EPISODE_KEYS}, self.frames)
                    pbar.set_postfix(
                        reward=f"{episode['episode_return']:.1f}",
                        power=f"{episode['mean_abs_power_w']:.1f}W",
                    )
                _check_faults(episodes, before, self.frames, self.snake)
                try:
                    metrics = update(data)
                except Stopped as err:  # between two minibatches: the update is dropped
                    last = run.dir / "last.pt"
                    then = (
                        f"last.pt holds the run at {before} frames (the batch is collected "
                        f"again); resume with resume={last}"
                        if last.is_file()
                        else "no batch had finished, so nothing is saved: start the run again"
                    )
                    print(f"stopped by signal {err} during the update after frame {before}; {then}")
                    raise SystemExit(130) from None
                _check_finite(metrics, self.models, before, (run.dir / "last.pt").is_file())
                run.log({f"losses/{k}": v for k, v in metrics.items()}, self.frames)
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
            failed = True
            raise
        finally:
            pbar.close()
            try:  # a second Ctrl-C while the batch in flight ends still stops the workers
                if batches is not None:
                    batches.close()
            finally:
                collector.shutdown()
                if failed:
                    stop.restore()
                    run.close()

        try:
            summary, episodes = self.evaluation(cfg.eval.final_episodes, stop)
            write_json_atomic(
                {
                    "recipe": self.recipe.name,
                    "label": self.recipe.label,
                    "frames": self.frames,
                    **({"horizon": horizon} if horizon else {}),
                    "summary": summary,
                    "episodes": episodes,
                },
                run.dir / "eval.json",
            )
        except Stopped as err:
            print(
                f"stopped by signal {err} during the final evaluation at {self.frames} frames; "
                f"resume with resume={run.dir / 'last.pt'} (it runs that evaluation alone)"
            )
            raise SystemExit(130) from None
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


RESERVED = frozenset(
    {"recipe", "label", "config", "frames", "best_score", "env_kwargs", "state", "rng"}
    | {"lagged_actor"}
)
"""Checkpoint keys that are not models."""

FAULT_SHARE = 0.5
"""A batch in which more than this share of the ended episodes were physics faults stops the run."""
MIN_FAULT_EPISODES = 4


FAULT_FRAMES = 0.01
"""... and at least this share of its frames ended an episode by a fault: a few faults in a
batch where few episodes end (long healthy episodes) do not stop a run."""


def _check_faults(episodes: list[dict], before: int, after: int, snake: SnakeConfig):
    """Stop a run whose env mostly faults: it would learn from nothing but broken physics."""
    faults = sum(e["physics_fault"] for e in episodes)
    many = faults >= FAULT_FRAMES * (after - before)
    if len(episodes) >= MIN_FAULT_EPISODES and faults > FAULT_SHARE * len(episodes) and many:
        raise TrainingError(
            f"{faults} of the {len(episodes)} episodes that ended in frames {before}-{after} "
            "were physics faults (a non-finite state, a body off the plane or an acceleration "
            "no friction can give); the env settings are not physical: check env.overrides "
            f"and the preset ({_preset_changes(snake)})"
        )


def _preset_changes(snake: SnakeConfig) -> str:
    """The settings of `snake` that differ from the defaults, as ``name=value`` pairs."""
    default = SnakeConfig().to_dict()
    return ", ".join(f"{k}={v}" for k, v in snake.to_dict().items() if v != default[k])


def _check_finite(metrics: dict, models: dict, before: int, saved: bool):
    """Stop at the first update that left a loss or a weight non-finite, before it is saved
    (`saved`: whether ``last.pt`` holds the run before it)."""
    bad = [f"{k}={v}" for k, v in metrics.items() if k.startswith("loss") and not math.isfinite(v)]
    for name, model in models.items():
        tensors = list(model.state_dict().values())
        broken = sum(not torch.isfinite(t).all() for t in tensors if t.is_floating_point())
        if broken:
            bad.append(f"{broken} of {len(tensors)} {name} tensors not finite")
    if bad:
        kept = "last.pt still holds the run before it" if saved else "nothing is saved yet"
        raise TrainingError(
            f"the update after frame {before} diverged ({'; '.join(bad)}); "
            f"{kept}: lower optim.lr or check the loss settings"
        )


def evaluate_policy(
    actor, config: SnakeConfig, episodes: int, seed: int, stop=None
) -> tuple[dict, list[dict]]:
    """Deterministic episodes of `actor` from the starts ``seed .. seed + episodes - 1`` of
    `config`'s env (`play_policy`, every metric kept): (summary, per-episode metrics). With
    `stop` (a `StopRequest`), a signal raises `Stopped` at the next step."""

    def check(_env, _td):
        if stop is not None and stop.requested:
            raise Stopped(stop.requested)

    starts = range(seed, seed + episodes)
    results = play_policy(actor, config.to_dict(), starts, config.reset_noise, None, check)
    return summarize(results), results

"""The env a recipe trains on, its TorchRL collector, the minibatch buffer and the episode logs."""

from __future__ import annotations

import copy
import os
import signal
from concurrent.futures import ThreadPoolExecutor
from functools import partial

import numpy as np
import torch
from tensordict import TensorDict
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement
from torchrl.envs import Compose, RewardSum, StepCounter, TransformedEnv
from torchrl.weight_update import SharedMemWeightSyncScheme

from snake_trl.infra.pool import ctrl_c_deferred
from snake_trl.sim.config import SnakeConfig
from snake_trl.sim.env import SnakeEnv
from snake_trl.sim.metrics import control_steps, episode_metrics, reached_target
from snake_trl.sim.transforms import EpisodeEnergy
from snake_trl.train.exploration import noise_transform
from snake_trl.train.models import HIDDEN


def make_env(
    config: SnakeConfig,
    seed: int,
    num_envs: int | None = None,
    exploration=None,
    start_step: int = 0,
) -> TransformedEnv:
    """`SnakeEnv` (of `num_envs` snakes, if given) with episode meters: every step carries
    ``step_count``, ``episode_reward`` and the `EpisodeEnergy` totals; with an ``exploration``
    config group of correlated noise, also each snake's `ExplorationNoise` (its clock at
    `start_step`)."""
    transforms = [StepCounter(), RewardSum(), EpisodeEnergy(dt=config.step_dt)]
    noise = noise_transform(exploration, config, HIDDEN[-1], start_step)
    if noise is not None:
        transforms.append(noise)
    return TransformedEnv(
        SnakeEnv.from_config(config, seed=seed, num_envs=num_envs), Compose(*transforms)
    )


def _worker_env(
    config: SnakeConfig,
    num_envs: int | None = None,
    creator: int | None = None,
    exploration=None,
    start_step: int = 0,
) -> TransformedEnv:
    """A collector worker's env; `Collector.set_seed` seeds it. A terminal's Ctrl-C reaches
    every process of the group; a worker process ignores it so that the parent can finish its
    batch, checkpoint and shut it down. Built in the process `creator` (the pid that made the
    collector: a library user's own process, or torchrl probing its specs), it leaves that
    process's Ctrl-C alone. A terminal's hang-up (SIGHUP, sent to the group too) is the same."""
    if creator is not None and os.getpid() != creator:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGHUP, signal.SIG_IGN)
    return make_env(config, 0, num_envs, exploration, start_step)


def episode_records(data, cfg: SnakeConfig) -> list[dict]:
    """The metrics of every episode that ended in a collector batch."""
    ended = data["next"][data["next", "done"].squeeze(-1)]
    return [
        {"physics_fault": bool(ep["physics_fault"].item())}
        | episode_metrics(
            reached=reached_target(ep),
            steps=control_steps(ep, cfg),
            dt=cfg.control_dt,
            progress_m=ep["episode_progress_m"].item(),
            joint_energy_j=ep["episode_joint_energy_j"].double().numpy(),
            abs_energy_j=ep["episode_abs_energy_j"].item(),
            total_mass_kg=cfg.total_mass,
            episode_return=ep["episode_reward"].item(),
        )
        for ep in ended.unbind(0)
    ]


def make_collector(
    config: SnakeConfig,
    seed: int,
    actor,
    frames_per_batch: int,
    total_frames: int,
    num_workers: int = 1,
    start_frames: int = 0,
    num_envs: int | None = None,
    policy_lag: int = 0,
    exploration=None,
) -> Collector:
    """A TorchRL `Collector` that runs `actor` on `make_env(config)` for `total_frames` frames.

    Each env is a batched `SnakeEnv` of `num_envs` snakes (None: one unbatched snake), stepped
    with one policy call per step. With ``num_workers > 1`` it is TorchRL's synchronous
    multi-process collector: each worker process runs its own env and a copy of the actor and
    returns ``frames_per_batch / num_workers`` frames, stacked into a ``(num_workers,
    num_envs, T)`` batch, so no env step waits on a message between processes. TorchRL seeds
    each worker's env and torch RNG from `seed`; on top of that `_BatchSeed` reseeds every
    worker's RNG before each batch, so a run resumed at `start_frames` samples the same
    exploration noise as one that never stopped. With ``policy_lag=1`` (see `Batches`), the
    workers keep a private copy of the actor's weights that changes only when the trainer sends
    it, between two batches. `exploration` (the ``exploration`` config group, None: white
    noise) adds each worker's `ExplorationNoise`, its clock at the steps each snake has taken in
    `start_frames`; `actor` is then the collector's policy (`exploring_policy`).
    """
    start_step = start_frames // (num_workers * (num_envs or 1))
    if num_workers == 1:
        return Collector(
            make_env(config, seed, num_envs, exploration, start_step),
            actor,
            frames_per_batch=frames_per_batch,
            total_frames=total_frames,
            auto_register_policy_transforms=False,
        )
    with ctrl_c_deferred():
        collector = Collector(
            [partial(_worker_env, config, num_envs, os.getpid(), exploration, start_step)]
            * num_workers,
            actor,
            num_collectors=num_workers,
            sync=True,
            frames_per_batch=frames_per_batch,
            total_frames=total_frames,
            cat_results="stack",
            pre_collect_hook=_BatchSeed(seed, start_frames // frames_per_batch),
            auto_register_policy_transforms=False,
            # Without a lag the workers wait while the policy updates, so reading its weights in
            # place is safe (TorchRL 0.15's behaviour, said without its FutureWarning); with one
            # they collect during the update, from a private copy.
            weight_sync_schemes={"policy": SharedMemWeightSyncScheme(atomic=policy_lag > 0)},
        )
        collector.set_seed(seed)
    return collector


class Batches:
    """The collector's batches, with the actor's weights sent to its workers between two of them.

    ``policy_lag=0``: the workers wait while the update runs; each batch is collected by the
    weights of the update before it (TorchRL's synchronous collector, as it is).

    ``policy_lag=1``: batch k+1 is collected, in a thread of this process driving the worker
    processes, while the update runs on batch k, so no core waits for the update. Batch k+1 is
    then collected by the weights from before the update on batch k: one update behind, as in
    APPO and IMPALA. The weights are sent only while the workers wait for their next batch, so
    the lag is exactly one update and a run stays deterministic. Each batch keeps the
    log-probabilities of the policy that collected it (the behaviour policy); the update corrects
    for the lag (PPO: `ClipPPOLoss(delay_actor=True)`, TRPO: `TRPOStep(behaviour_ratio=True)`).
    ``self.lagged`` is the actor that collects the batch in flight (None at lag 0): a checkpoint
    keeps its weights (``lagged_actor``, passed back as `lagged`), so a resumed run collects that
    batch again with them.
    """

    def __init__(self, collector, actor, policy_lag: int = 0, lagged: dict | None = None):
        if policy_lag not in (0, 1):
            raise ValueError(f"policy_lag={policy_lag!r}; accepted: 0 or 1")
        scheme = (getattr(collector, "_weight_sync_schemes", None) or {}).get("policy")
        if policy_lag and not getattr(scheme, "atomic", False):
            raise ValueError(
                "policy_lag=1 needs a multi-process collector whose workers keep their own copy "
                "of the weights: make_collector(..., num_workers >= 2, policy_lag=1)"
            )
        self.collector, self.actor, self.policy_lag = collector, actor, policy_lag
        self.lagged = copy.deepcopy(actor) if policy_lag else None
        if lagged is not None and self.lagged is not None:
            self.lagged.load_state_dict(lagged)
        self._pool, self._pending = None, None

    def _collect(self, batches):
        """Send the lagged actor's weights, then collect the next batch in the thread."""
        self.collector.update_policy_weights_(TensorDict.from_module(self.lagged))
        self._pending = self._pool.submit(next, batches, None)

    def __iter__(self):
        batches = iter(self.collector)
        if self.policy_lag == 0:
            for data in batches:
                yield data
                self.collector.update_policy_weights_()
            return
        self._pool = ThreadPoolExecutor(1, thread_name_prefix="collect")
        self._collect(batches)
        while (data := self._pending.result()) is not None:
            # The update on the batch before is done: the next batch is collected by its result
            self.lagged.load_state_dict(self.actor.state_dict())
            self._collect(batches)
            yield data

    def close(self):
        """Wait for the batch in flight (its frames are collected again on resume)."""
        if self._pool is not None:
            if self._pending is not None:
                self._pending.exception()  # a failed batch was already raised, or is moot
            self._pool.shutdown()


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


def ppo_minibatch_keys(loss_module) -> list:
    """The keys a `ClipPPOLoss` can read from a minibatch whose advantages are computed: the
    actor's and critic's inputs, the action and its log-prob, the advantage and value target,
    the old value when it clips the value loss, and the validity masks it honours. Select them
    with ``strict=False`` (a mask is there only when the collector or the estimator wrote one);
    a key the loss needs and the batch lacks still fails in the loss. Copying only these into
    the minibatch buffer, not the batch's every metric and ``next`` entry, changes no number
    and spares each minibatch most of its copies (``benchmarks/update_cost.py``)."""
    keys = loss_module.tensor_keys
    wanted = [*loss_module.actor_network.in_keys, *loss_module.critic_network.in_keys]
    wanted += [keys.action, keys.sample_log_prob, keys.advantage, keys.value_target]
    if loss_module.clip_value:
        wanted.append(keys.value)
    wanted += loss_module._loss_mask_keys()  # ("collector", "mask"), "shifted_valid" by default
    return list(dict.fromkeys(wanted))

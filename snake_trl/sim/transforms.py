"""TorchRL transforms for the snake: what StepCounter and RewardSum do not already cover."""

from __future__ import annotations

from numbers import Real

import torch
from tensordict import TensorDictBase
from torchrl.data import Composite, Unbounded
from torchrl.envs.transforms import Transform
from torchrl.envs.transforms.utils import _get_reset


class EpisodeEnergy(Transform):
    """Accumulates an episode's work and distance from the env's per-step power and progress.

    Adds three entries, reset to zero at each episode start:

    - ``episode_joint_energy_j`` (N,): signed work of each joint, ``sum_t joint_power * dt``;
    - ``episode_abs_energy_j`` (1,): absolute work of all joints, ``sum_t sum_k |p_k| * dt``;
    - ``episode_progress_m`` (1,): the head's net progress toward the target.

    With `StepCounter` and `RewardSum` beside it, a collector's ``done`` steps carry every total
    that `snake_trl.sim.metrics.episode_metrics` needs, even when an episode spans several batches.
    `dt` (the control step in s) defaults to the parent `SnakeEnv`'s ``control_dt``; over a
    batched env (``ParallelEnv``), pass it.
    """

    OUT_KEYS = ("episode_joint_energy_j", "episode_abs_energy_j", "episode_progress_m")

    def __init__(self, dt: float | None = None):
        super().__init__(
            in_keys=["joint_power", "joint_abs_power", "progress_m"], out_keys=list(self.OUT_KEYS)
        )
        real = isinstance(dt, Real) and not isinstance(dt, bool)  # numpy's too; True is no dt
        if dt is not None and not (real and 0 < dt < float("inf")):
            raise ValueError(f"dt={dt!r} is out of range; accepted: None or a number > 0 (s)")
        self._dt = dt

    @property
    def dt(self) -> float:
        if self._dt is None:
            if self.parent is None:
                raise RuntimeError("EpisodeEnergy needs dt= or a parent SnakeEnv")
            dt = getattr(self.parent.base_env, "control_dt", None)
            if not isinstance(dt, float):
                raise RuntimeError(
                    "EpisodeEnergy cannot read control_dt from "
                    f"{type(self.parent.base_env).__name__}; pass dt="
                )
            self._dt = dt
        return self._dt

    def _increments(self, next_tensordict: TensorDictBase) -> list[torch.Tensor]:
        power, abs_power, progress = (next_tensordict.get(k) for k in self.in_keys)
        return [power * self.dt, abs_power.sum(-1, keepdim=True) * self.dt, progress]

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase):
        for key, increment in zip(self.out_keys, self._increments(next_tensordict), strict=True):
            previous = tensordict.get(key, None)
            next_tensordict.set(key, increment if previous is None else previous + increment)
        return next_tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase):
        reset = None if tensordict is None else _get_reset(self.parent.reset_keys[0], tensordict)
        for key, spec in self._specs().items():
            previous = None if tensordict is None else tensordict.get(key, None)
            zero = spec.zero()
            if previous is None:
                value = zero
            else:
                value = torch.where(reset.reshape(*reset.shape, 1), zero, previous)
            tensordict_reset.set(key, value)
        return tensordict_reset

    def _specs(self) -> dict:
        n = self.parent.full_observation_spec["joint_power"].shape[-1]
        shapes = {"episode_joint_energy_j": n, "episode_abs_energy_j": 1, "episode_progress_m": 1}
        batch = self.parent.batch_size
        return {k: Unbounded(shape=(*batch, s), dtype=torch.float32) for k, s in shapes.items()}

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        for key, spec in self._specs().items():
            observation_spec[key] = spec
        return observation_spec

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        raise NotImplementedError("EpisodeEnergy accumulates during env steps; append it to an env")

"""The serpenoid equation controller, ``theta_i(t) = A sin(omega t - (i - 1) phi)``."""

from __future__ import annotations

import dataclasses

import torch
from tensordict.nn import TensorDictModule
from torch import nn

from snake_trl.sim.actions import ACTION_MODES, wave_shape
from snake_trl.sim.checks import check
from snake_trl.sim.config import SnakeConfig


def serpenoid_angles(
    time_s: torch.Tensor,
    num_joints: int,
    amplitude: float,
    omega: float,
    phase_offset: float,
    amplitude_shape=(),
    phase_shape=(),
) -> torch.Tensor:
    """Joint angles (..., num_joints) at times `time_s` (..., 1); joint 0 is next to the head.
    With a shape along the body, the travelling wave of `snake_trl.sim.actions.wave_shape`."""
    if not isinstance(time_s, torch.Tensor) or not time_s.is_floating_point():
        raise TypeError(f"time_s={time_s!r} is not accepted; accepted: a float tensor (..., 1)")
    check("num_joints", num_joints, 1, integer=True)
    for key, value in (("amplitude", amplitude), ("omega", omega), ("phase_offset", phase_offset)):
        check(key, value)
    envelope, lag = wave_shape(num_joints, amplitude_shape, phase_shape)
    joint = torch.as_tensor(lag, dtype=time_s.dtype, device=time_s.device)
    angles = amplitude * torch.sin(omega * time_s - phase_offset * joint)
    if envelope is not None:
        angles = angles * torch.as_tensor(envelope, dtype=time_s.dtype, device=time_s.device)
    return angles


class SerpenoidGait(nn.Module):
    """Maps the env's ``sim_time_s`` to the action that plays a fixed serpenoid in `action_mode`.

    In "omega" mode the action is the constant omega (the env holds A and phi); in "serpenoid"
    mode it is the constant (A, omega, phi); in "joints" mode it is the joint angles themselves,
    computed from the time at the start of the step; in "residual" mode it is a zero
    correction to the env's own gait. All four give the same joint targets. In
    "smooth_serpenoid" mode the constant (A, omega, phi) is where the filtered parameters go.
    """

    def __init__(
        self,
        action_mode: str,
        num_joints: int,
        amplitude: float,
        omega: float,
        phase_offset: float,
        amplitude_shape=(),
        phase_shape=(),
    ):
        super().__init__()
        self.action_mode, self.num_joints = action_mode, num_joints
        self.shape = (tuple(amplitude_shape), tuple(phase_shape))
        self.amplitude, self.omega, self.phase_offset = amplitude, omega, phase_offset
        action = ACTION_MODES[action_mode].gait_action(
            num_joints, amplitude, omega, phase_offset, self.shape
        )
        self.varies = action is None
        self.register_buffer("constant", torch.tensor(action or [], dtype=torch.float32))

    def forward(self, sim_time_s: torch.Tensor) -> torch.Tensor:
        if self.varies:  # "joints": the joint angles themselves
            return serpenoid_angles(
                sim_time_s,
                self.num_joints,
                self.amplitude,
                self.omega,
                self.phase_offset,
                *self.shape,
            )
        return self.constant.expand(*sim_time_s.shape[:-1], len(self.constant))


def serpenoid_policy(
    env,
    amplitude: float | None = None,
    omega: float | None = None,
    phase_offset: float | None = None,
) -> TensorDictModule:
    """The equation controller for `env`, as a TensorDictModule (``sim_time_s`` -> ``action``).

    Parameters left as None come from the env's config, which a preset fills with the
    hand-tuned values (`envs/paper.toml`).
    """
    cfg = getattr(env, "config", None)
    if not isinstance(cfg, SnakeConfig):
        raise TypeError(
            f"env={env!r} is not accepted; accepted: a SnakeEnv (or a TransformedEnv over one)"
        )
    given = {"amplitude": amplitude, "omega": omega, "phase_offset": phase_offset}
    fixed = {k: given[k] for k in ACTION_MODES[cfg.action_mode].config_gait}
    if any(v is not None and v != getattr(cfg, k) for k, v in fixed.items()):
        raise ValueError(
            f"in {cfg.action_mode!r} mode the gait's {', '.join(fixed)} are the env's "
            f"({', '.join(str(getattr(cfg, k)) for k in fixed)}); got {fixed}: set them on the "
            "env instead"
        )
    given = {k: v for k, v in given.items() if v is not None}
    cfg = dataclasses.replace(cfg, **given)  # each given value checked as the config's own
    gait = SerpenoidGait(
        cfg.action_mode,
        cfg.num_joints,
        cfg.amplitude,
        cfg.omega,
        cfg.phase_offset,
        cfg.amplitude_shape,
        cfg.phase_shape,
    )
    return TensorDictModule(gait, in_keys=["sim_time_s"], out_keys=["action"])


def play_gait(config, seed: int = 0, **gait) -> dict:
    """One deterministic episode of the equation controller on the env of `config` (a
    `SnakeConfig`), in its own action mode, from ``SnakeEnv(seed=seed)``'s first reset; `gait`
    (amplitude, omega, phase_offset) replaces the config's. Returns the episode's metrics
    (`snake_trl.sim.metrics.evaluate`)."""
    from snake_trl.sim.env import SnakeEnv
    from snake_trl.sim.metrics import evaluate

    env = SnakeEnv.from_config(dataclasses.replace(config, **gait), seed=seed)
    try:
        (metrics,) = evaluate(env, serpenoid_policy(env))
    finally:
        env.close()
    return metrics

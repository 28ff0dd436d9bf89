"""The perturbed starts every gait is scored from: start ``k`` of reset noise ``r`` is the pose
the first ``reset()`` of ``SnakeEnv(seed=k, reset_noise=r)`` draws."""

from __future__ import annotations

import numpy as np

RESET_NOISE = 0.05
"""The perturbation of every scored start (rad): each joint uniform in +-0.05 rad."""
FIT_STARTS = range(5)
"""The starts a learned policy's open-loop equivalent is fitted on
(`snake_trl.studies.openloop`): the first five of the selection starts."""


def start_angles(generator, num_joints: int, reset_noise: float) -> np.ndarray:
    """A perturbed start: each joint's angle uniform in [-reset_noise, reset_noise], drawn
    from the torch `generator` (what every `SnakeEnv` reset with noise draws)."""
    import torch  # torch loads with the first start drawn, not with this module

    u = torch.rand(num_joints, generator=generator, dtype=torch.float64)
    return ((2 * u - 1) * reset_noise).numpy()


def perturbed_start(num_joints: int, reset_noise: float, seed: int) -> np.ndarray | None:
    """The joint angles of ``SnakeEnv(seed=seed, reset_noise=reset_noise)``'s first reset."""
    if reset_noise == 0:
        return None
    import torch

    return start_angles(torch.Generator().manual_seed(int(seed)), num_joints, reset_noise)

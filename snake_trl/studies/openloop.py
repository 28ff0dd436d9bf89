"""A learned correction's open-loop equivalent, and what the closed loop adds to it.

A policy in a residual mode corrects the wave every step from what it observes. Its open-loop
equivalent is the periodic correction ``c_i(psi)`` that its deterministic episodes play on
average at each wave phase ``psi``: per joint, a Fourier series of `HARMONICS` harmonics in
``psi``, fitted by least squares to the policy's own corrections over its episodes from the
fitting starts. Played alone (`PhaseCorrection`), it keeps the gait's mean shape along the body
and over the cycle and drops the feedback; the paired difference between the policy and it,
over starts that neither the training nor the fit saw, is learning's own gain beyond an
open-loop wave (`paired_cot_ratio`).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
from tensordict.nn import TensorDictModule
from torch import nn

from snake_trl.sim.config import SnakeConfig
from snake_trl.sim.env import SnakeEnv
from snake_trl.sim.gym_env import GYM_ID
from snake_trl.sim.metrics import play_policy, rollouts
from snake_trl.sim.starts import FIT_STARTS, RESET_NOISE
from snake_trl.studies.compare import interval
from snake_trl.studies.scores import cached_episodes, metric_array, sha256
from snake_trl.train.checkpoints import load_checkpoint, load_policy

HARMONICS = 3
"""Harmonics of the wave phase in the fitted correction: 1, sin k psi, cos k psi, k <= 3."""
PHASE_MODES = ("residual", "smooth_residual")
"""The modes whose observation ends with the wave phase (sin psi, cos psi)."""


def phase_basis(sin_psi: torch.Tensor, cos_psi: torch.Tensor, harmonics: int) -> torch.Tensor:
    """``[1, sin psi, cos psi, ..., sin K psi, cos K psi]`` (..., 2K + 1) from sin and cos."""
    z = torch.complex(cos_psi.double(), sin_psi.double())
    powers = [z**k for k in range(1, harmonics + 1)]
    parts = [torch.ones_like(sin_psi.double())]
    for p in powers:
        parts += [p.imag, p.real]
    return torch.stack(parts, -1)


class PhaseCorrection(nn.Module):
    """``observation -> correction``: each joint's correction a Fourier series in the observed
    wave phase, `coefficients` (joints, 2K + 1), clipped to the residual limit."""

    def __init__(self, coefficients: torch.Tensor, limit: float):
        super().__init__()
        self.harmonics = (coefficients.shape[1] - 1) // 2
        self.register_buffer("coefficients", torch.as_tensor(coefficients, dtype=torch.float64))
        self.limit = float(limit)

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        sin_psi, cos_psi = observation[..., -2], observation[..., -1]
        basis = phase_basis(sin_psi, cos_psi, self.harmonics)
        correction = basis @ self.coefficients.T
        return correction.clamp(-self.limit, self.limit).to(observation.dtype)


def fit_open_loop(
    policy, env_kwargs: dict, seeds: Sequence[int], harmonics: int = HARMONICS
) -> TensorDictModule:
    """The open-loop equivalent of the deterministic `policy` on ``SnakeEnv(**env_kwargs)`` (a
    residual mode): the least-squares Fourier fit of its corrections against the wave phase
    over its episodes from the perturbed starts `seeds`."""
    config = SnakeConfig(**env_kwargs)
    if config.action_mode not in PHASE_MODES:
        raise ValueError(
            f"an open-loop equivalent needs a residual mode; got action_mode="
            f"{config.action_mode!r} (accepted: {', '.join(PHASE_MODES)})"
        )
    low, high = (torch.as_tensor(b) for b in (config.action_low, config.action_high))
    rows, targets = [], []
    for k in seeds:
        env = SnakeEnv(**{**env_kwargs, "reset_noise": RESET_NOISE, "seed": int(k)})
        try:
            (td,) = rollouts(env, policy, 1)
        finally:
            env.close()
        obs = td["observation"].double()
        rows.append(phase_basis(obs[:, -2], obs[:, -1], harmonics))
        targets.append(td["action"].double().clamp(low, high))
    solution = torch.linalg.lstsq(torch.cat(rows), torch.cat(targets)).solution  # (2K+1, joints)
    module = PhaseCorrection(solution.T.contiguous(), config.residual_limit)
    return TensorDictModule(module, in_keys=["observation"], out_keys=["action"])


def open_loop_episodes(
    policy, env_kwargs: dict, fit_seeds: Sequence[int], seeds: Sequence[int]
) -> list[dict]:
    """The open-loop equivalent of `policy` (fitted on `fit_seeds`) played from each of
    `seeds`, as `play_policy` scores a policy."""
    return play_policy(fit_open_loop(policy, env_kwargs, fit_seeds), env_kwargs, seeds)


def paired_cot_ratio(
    learned: list[list[dict]], open_loop: list[list[dict]], replicates: int = 2000, seed: int = 0
) -> dict:
    """Per seed (a list of episodes over the same starts for each), the learned policy's cost
    of transport over a reference's (its open-loop equivalent, or the policy it started from),
    start by start: the mean over seeds and starts, with a paired-bootstrap 95% interval over
    both, widened to the Student-t interval over the seeds' own means where that is wider
    (`snake_trl.studies.compare`'s rule). Below 1: the learned policy is cheaper per metre."""
    policy = np.array([metric_array(e, "cost_of_transport") for e in learned])
    reference = np.array([metric_array(e, "cost_of_transport") for e in open_loop])
    if policy.shape != reference.shape:
        raise ValueError("the policy and its reference must meet the same starts")
    ratio = policy / reference  # (seeds, starts)
    rng = np.random.default_rng(seed)
    seeds, starts = ratio.shape
    seed_draws = np.vstack([np.arange(seeds), rng.integers(0, seeds, (replicates, seeds))])
    start_draws = np.vstack([np.arange(starts), rng.integers(0, starts, (replicates, starts))])
    drawn = np.array([ratio[s][:, k].mean() for s, k in zip(seed_draws, start_draws, strict=True)])
    per_seed = ratio.mean(1)
    return {**interval(drawn, per_seed if seeds > 1 else None), "per_seed": per_seed.tolist()}


def open_loop_starts(run: Path, seeds: Sequence[int], cache: Path) -> list[dict]:
    """The open-loop equivalent of the run's final policy (fitted on `FIT_STARTS`) from each
    start in `seeds`, cached as `policy_starts` caches the policy (and by the fit)."""
    checkpoint = Path(run) / "last.pt"
    fit = {"starts": list(FIT_STARTS), "harmonics": HARMONICS}
    key = {"sha256": sha256(checkpoint), "env": GYM_ID, "reset_noise": RESET_NOISE, "fit": fit}
    key["starts"] = list(seeds)
    name = f"{Path(run).parent.name}__{Path(run).name}__open_loop__{seeds[0]}-{seeds[-1]}.json"

    def play():
        env_kwargs = load_checkpoint(checkpoint)["env_kwargs"]
        return open_loop_episodes(load_policy(checkpoint), env_kwargs, FIT_STARTS, seeds)

    return cached_episodes(Path(cache) / name, key, play)

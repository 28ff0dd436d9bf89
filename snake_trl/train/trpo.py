"""Trust-region policy optimization on TorchRL primitives (TorchRL ships no TRPO).

The step of Schulman et al. (2015), as pure pieces that each have a known-answer test:
`flat_grad`, `conjugate_gradient`, `fisher_vector_product` (the Hessian-vector product of the
mean KL, with damping), `max_step_length` and `line_search`. `TRPOStep` composes them for any
TorchRL `ProbabilisticActor`, on a batch that TorchRL's `GAE` has filled with ``advantage``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from torch.distributions import Distribution, TransformedDistribution, kl_divergence
from torch.nn.utils import parameters_to_vector, vector_to_parameters


def flat_grad(output: torch.Tensor, params, retain_graph=None, create_graph=False):
    """The gradient of scalar `output` w.r.t. `params`, as one flat vector (zeros if unused)."""
    params = list(params)
    grads = torch.autograd.grad(
        output, params, retain_graph=retain_graph, create_graph=create_graph, allow_unused=True
    )
    return torch.cat(
        [
            (torch.zeros_like(p) if g is None else g).reshape(-1)
            for g, p in zip(grads, params, strict=True)
        ]
    )


def conjugate_gradient(
    matvec: Callable[[torch.Tensor], torch.Tensor],
    b: torch.Tensor,
    max_iter: int = 10,
    residual_tol: float = 1e-10,
) -> torch.Tensor:
    """Solve ``A x = b`` for symmetric positive-definite A, given only ``matvec(v) = A v``."""
    x = torch.zeros_like(b)
    r = b.clone()
    p = b.clone()
    rr = r @ r
    for _ in range(max_iter):
        if rr <= residual_tol:
            break
        ap = matvec(p)
        alpha = rr / (p @ ap)
        x += alpha * p
        r -= alpha * ap
        rr_new = r @ r
        p = r + (rr_new / rr) * p
        rr = rr_new
    return x


def fisher_vector_product(
    kl_fn: Callable[[], torch.Tensor], params, v: torch.Tensor, damping: float = 0.1
) -> torch.Tensor:
    """``(H + damping I) v``, H the Hessian of the mean KL `kl_fn()` at the current params.

    At the old policy the KL's gradient is zero and its Hessian is the Fisher information, so
    this is the Fisher-vector product, computed by double backprop without forming H.
    """
    params = list(params)
    grad_kl = flat_grad(kl_fn(), params, create_graph=True)
    return flat_grad(grad_kl @ v, params) + damping * v


def max_step_length(direction: torch.Tensor, h_direction: torch.Tensor, max_kl: float):
    """The scale beta with ``0.5 beta^2 s^T H s = max_kl``: ``sqrt(2 max_kl / s^T H s)``."""
    shs = float(direction @ h_direction)
    if not shs > 0:
        return 0.0
    return math.sqrt(2.0 * max_kl / shs)


@dataclass
class LineSearchResult:
    success: bool
    """Whether a step was accepted; if not, the parameters are as they were."""
    step_fraction: float
    """The fraction of the full step that was taken (0 on failure)."""
    improvement: float
    """Surrogate gain of the accepted step (0 on failure)."""
    kl: float
    """Mean KL between the old and the new policy after the step."""


def line_search(
    params,
    full_step: torch.Tensor,
    surrogate_fn,
    kl_fn,
    max_kl: float,
    backtrack: float = 0.5,
    max_backtracks: int = 10,
) -> LineSearchResult:
    """Try ``full_step * backtrack**k`` for k = 0, 1, ...; accept the first step where the
    surrogate improves and the mean KL is at most `max_kl`. If none is accepted, restore."""
    params = list(params)
    old = parameters_to_vector(params).detach().clone()
    with torch.no_grad():
        base = float(surrogate_fn())
        for k in range(max_backtracks):
            fraction = backtrack**k
            vector_to_parameters(old + fraction * full_step, params)
            improvement = float(surrogate_fn()) - base
            kl = float(kl_fn())
            if improvement > 0 and kl <= max_kl and math.isfinite(kl):
                return LineSearchResult(True, fraction, improvement, kl)
        vector_to_parameters(old, params)
        return LineSearchResult(False, 0.0, 0.0, float(kl_fn()))


def mean_kl(old: Distribution, new: Distribution) -> torch.Tensor:
    """Mean KL(old || new); for transformed distributions with the same bijections (TorchRL's
    TanhNormal is one), the KL of their base distributions, which is the same quantity."""
    try:
        kl = kl_divergence(old, new)
    except NotImplementedError:
        if not (
            isinstance(old, TransformedDistribution) and isinstance(new, TransformedDistribution)
        ):
            raise
        kl = kl_divergence(old.base_dist, new.base_dist)
    return kl.mean()


class TRPOStep:
    """One TRPO policy update for a TorchRL `ProbabilisticActor`.

    ``step(batch)`` needs ``batch["advantage"]`` (from TorchRL's `GAE`) and the batch's actions;
    it maximizes the surrogate ``mean(exp(log pi - log pi_old) * A)`` subject to
    ``mean KL(pi_old || pi) <= max_kl`` and returns the step's diagnostics. With
    `behaviour_ratio`, for a batch collected by an older policy than the actor's (a policy lag),
    the surrogate's ratio is taken against the log-probs the batch was collected with,
    ``pi / pi_behaviour``, while the trust region stays around the actor's own pi_old.
    """

    def __init__(
        self,
        actor,
        max_kl: float = 0.01,
        damping: float = 0.1,
        cg_iters: int = 10,
        backtrack: float = 0.5,
        max_backtracks: int = 10,
        normalize_advantage: bool = True,
        behaviour_ratio: bool = False,
    ):
        self.actor, self.max_kl, self.damping = actor, max_kl, damping
        self.cg_iters, self.backtrack, self.max_backtracks = cg_iters, backtrack, max_backtracks
        self.normalize_advantage, self.behaviour_ratio = normalize_advantage, behaviour_ratio
        self.params = [p for p in actor.parameters() if p.requires_grad]

    def _dist(self, batch: TensorDictBase) -> Distribution:
        return self.actor.get_dist(batch.select(*self.actor.in_keys))

    def step(self, batch: TensorDictBase) -> dict:
        action = batch.get(self.actor.out_keys[0] if "action" not in batch else "action")
        advantage = batch.get("advantage").reshape(action.shape[:-1])
        if self.normalize_advantage and advantage.numel() > 1:
            advantage = (advantage - advantage.mean()) / advantage.std().clamp_min(1e-8)
        with torch.no_grad():
            old = self._dist(batch)
            old_log_prob = old.log_prob(action)
        if self.behaviour_ratio:
            old_log_prob = batch.get(self.actor.log_prob_key).reshape(old_log_prob.shape)

        def surrogate():
            ratio = torch.exp(self._dist(batch).log_prob(action) - old_log_prob)
            return (ratio * advantage).mean()

        def kl():
            return mean_kl(old, self._dist(batch))

        gradient = flat_grad(surrogate(), self.params)
        direction = conjugate_gradient(
            lambda v: fisher_vector_product(kl, self.params, v, self.damping),
            gradient,
            self.cg_iters,
        )
        h_direction = fisher_vector_product(kl, self.params, direction, self.damping)
        beta = max_step_length(direction, h_direction, self.max_kl)
        result = line_search(
            self.params,
            beta * direction,
            surrogate,
            kl,
            self.max_kl,
            self.backtrack,
            self.max_backtracks,
        )
        return {
            "kl": result.kl,
            "line_search_success": float(result.success),
            "step_fraction": result.step_fraction,
            "surrogate_improvement": result.improvement,
            "expected_improvement": float(beta * (gradient @ direction)),
        }

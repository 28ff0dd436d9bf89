import json
import math

import pytest
import torch
from conftest import run_script
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torch import nn
from torch.distributions import Independent, Normal
from torch.nn.utils import parameters_to_vector
from torchrl.modules import ProbabilisticActor
from torchrl.objectives.value import GAE

from snake_trl import SnakeEnv, evaluate, load_env, load_policy
from snake_trl.infra.rundir import read_scalar
from snake_trl.sim.keys import EPISODE_KEYS
from snake_trl.train.models import make_models
from snake_trl.train.trpo import (
    TRPOStep,
    conjugate_gradient,
    fisher_vector_product,
    flat_grad,
    line_search,
    max_step_length,
    mean_kl,
)


def test_flat_grad_known_answer():
    a = torch.tensor([1.0, 2.0], requires_grad=True)
    b = torch.tensor([[3.0]], requires_grad=True)
    unused = torch.tensor([5.0], requires_grad=True)
    g = flat_grad((a**2).sum() + 3 * b.sum(), [a, b, unused])
    assert torch.equal(g, torch.tensor([2.0, 4.0, 3.0, 0.0]))


def test_conjugate_gradient_solves_spd_system():
    gen = torch.Generator().manual_seed(0)
    m = torch.randn(6, 6, generator=gen, dtype=torch.float64)
    a = m @ m.T + 0.5 * torch.eye(6, dtype=torch.float64)
    b = torch.randn(6, generator=gen, dtype=torch.float64)
    x = conjugate_gradient(lambda v: a @ v, b, max_iter=50, residual_tol=1e-20)
    torch.testing.assert_close(a @ x, b, rtol=0, atol=1e-9)
    torch.testing.assert_close(x, torch.linalg.solve(a, b), rtol=0, atol=1e-8)


def test_max_step_length_known_answer():
    assert max_step_length(torch.tensor([1.0, 0.0]), torch.tensor([2.0, 0.0]), 0.01) == (
        pytest.approx(0.1)
    )
    assert max_step_length(torch.zeros(2), torch.zeros(2), 0.01) == 0.0


def linear_gaussian_actor(sigma: float):
    """pi(a|s) = N(W s, sigma^2 I), W of shape (2, 3): its Fisher is known in closed form."""
    torch.manual_seed(0)
    mean = nn.Linear(3, 2, bias=False)

    class Params(nn.Module):
        def forward(self, s):
            loc = mean(s)
            return loc, torch.full_like(loc, sigma)

    module = TensorDictModule(Params(), in_keys=["observation"], out_keys=["loc", "scale"])
    actor = ProbabilisticActor(module, in_keys=["loc", "scale"], distribution_class=Normal)
    return actor, mean.weight


def test_fisher_vector_product_equals_explicit_fisher():
    sigma = 0.5
    actor, weight = linear_gaussian_actor(sigma)
    states = torch.randn(64, 3, generator=torch.Generator().manual_seed(1))
    batch = TensorDict({"observation": states}, [64])
    with torch.no_grad():
        old = actor.get_dist(batch)

    def kl():
        return mean_kl(Independent(old, 1), Independent(actor.get_dist(batch), 1))

    # KL = mean_i sum_j (w_j . s_i - w_old_j . s_i)^2 / (2 sigma^2), so with W flattened row by
    # row the Fisher is block-diagonal: I_2 kron (mean_i s_i s_i^T) / sigma^2.
    second_moment = states.T @ states / len(states)
    fisher = torch.kron(torch.eye(2), second_moment) / sigma**2
    v = torch.randn(6, generator=torch.Generator().manual_seed(2))
    got = fisher_vector_product(kl, [weight], v, damping=0.0)
    torch.testing.assert_close(got, fisher @ v, rtol=1e-5, atol=1e-5)
    damped = fisher_vector_product(kl, [weight], v, damping=0.1)
    torch.testing.assert_close(damped, fisher @ v + 0.1 * v, rtol=1e-5, atol=1e-5)


def snake_batch(steps=200):
    torch.manual_seed(0)
    env = SnakeEnv(5, "serpenoid", seed=0, max_episode_steps=100)
    actor, critic = make_models(env.config)
    with torch.no_grad():
        data = env.rollout(steps, actor, break_when_any_done=False)
        GAE(gamma=0.99, lmbda=0.98, value_network=critic, average_gae=False)(data)
    env.close()
    return actor, data


@pytest.mark.slow
def test_trpo_step_respects_the_trust_region_and_improves():
    actor, data = snake_batch()
    trpo = TRPOStep(actor, max_kl=0.01)
    with torch.no_grad():
        old = actor.get_dist(data.select("observation"))
        before = parameters_to_vector(actor.parameters()).clone()
    info = trpo.step(data)
    assert info["line_search_success"] == 1.0
    with torch.no_grad():
        new = actor.get_dist(data.select("observation"))
        kl = mean_kl(old, new).item()
        action, adv = data["action"], data["advantage"].squeeze(-1)
        adv = (adv - adv.mean()) / adv.std()
        ratio = torch.exp(new.log_prob(action) - old.log_prob(action))
    assert 0 < kl <= 0.01 * (1 + 1e-6), "the measured KL stays inside the trust region"
    assert kl == pytest.approx(info["kl"], rel=1e-5)
    assert (ratio * adv).mean().item() > adv.mean().item(), "the surrogate improved"
    assert not torch.equal(parameters_to_vector(actor.parameters()), before)
    assert 0 < info["step_fraction"] <= 1 and info["surrogate_improvement"] > 0


def test_failed_line_search_restores_every_parameter():
    actor, data = snake_batch(50)
    before = [p.detach().clone() for p in actor.parameters()]
    full_step = torch.ones_like(parameters_to_vector(actor.parameters()))
    result = line_search(
        list(actor.parameters()),
        full_step,
        surrogate_fn=lambda: -parameters_to_vector(actor.parameters()).sum(),
        kl_fn=lambda: torch.tensor(0.0),
        max_kl=0.01,
    )
    assert not result.success and result.step_fraction == 0.0
    assert all(torch.equal(b, p) for b, p in zip(before, actor.parameters(), strict=True))


def test_trpo_step_with_no_signal_fails_and_changes_nothing():
    actor, data = snake_batch(50)
    data["advantage"] = torch.zeros_like(data["advantage"])
    before = parameters_to_vector(actor.parameters()).clone()
    info = TRPOStep(actor, max_kl=0.01).step(data)
    assert info["line_search_success"] == 0.0
    assert torch.equal(parameters_to_vector(actor.parameters()), before)
    assert math.isfinite(info["kl"])


TINY = [  # one worker: the collector in the test process, where workers are not the subject
    "env.preset=paper",
    "env.num_workers=1",
    "env.overrides.num_joints=5",
    "env.overrides.max_episode_steps=30",
    "collector.frames_per_batch=128",
    "env.num_envs=4",
    "collector.total_frames=256",
    "loss.value_epochs=2",
    "loss.mini_batch_size=64",
    "eval.interval_frames=128",
    "logger.progress_bar=false",
]


@pytest.mark.slow
def test_trpo_recipe_smoke(tmp_path):
    run_dir = tmp_path / "run"
    run_script("trpo_snake.py", *TINY, f"logger.run_dir={run_dir}")
    for name in (
        "kl",
        "line_search_success",
        "step_fraction",
        "surrogate_improvement",
        "loss_critic",
    ):
        assert len(read_scalar(run_dir, f"losses/{name}")) == 2, name
    assert all(kl <= 0.01 * (1 + 1e-6) for _, kl in read_scalar(run_dir, "losses/kl"))
    for key in EPISODE_KEYS:
        assert len(read_scalar(run_dir, f"train/{key}")), key
    config = json.loads((run_dir / "config.json").read_text())
    assert config["loss"]["gamma"] == 0.99 and config["optim"]["lr"] == 1e-3
    policy = load_policy(run_dir / "last.pt")
    env = load_env(run_dir / "last.pt")
    try:
        (metrics,) = evaluate(env, policy)
        assert metrics["episode_steps"] <= 30
    finally:
        env.close()
    proc = run_script("ppo_snake.py", f"resume={run_dir / 'last.pt'}", check=False)
    assert proc.returncode == 2 and "trpo_snake checkpoint" in proc.stderr
    proc = run_script("trpo_snake.py", "loss.value_epochs=0", check=False)
    assert proc.returncode == 2 and "loss.value_epochs=0 is out of range" in proc.stderr

"""Exploration for the PPO and TRPO actors: white, colored or state-dependent (gSDE) noise.

The actor is the paper's TanhNormal over the action bounds; what changes is how its training
actions are drawn. ``exploration.noise`` chooses:

- ``white`` (the default): a fresh Gaussian draw every step, TorchRL's own sampling.
- ``colored``: each action's pre-tanh noise is a Gaussian sequence with power spectrum
  ``1 / f^beta`` over the episode (Hollenstein et al., AAAI 2024; the ``colorednoise``
  package draws it): 0 is white, 1 pink, 2 red. Each snake has its own stream, drawn anew at
  each reset.
- ``gsde``: generalized state-dependent exploration (Raffin et al., CoRL 2021): the noise is
  ``(sigma * E) @ z``, with ``z`` the actor's last hidden layer and ``E`` a Gaussian matrix
  drawn anew at each reset and every ``exploration.gsde_interval`` steps; the actor's scale is
  then the state-dependent ``sqrt(sigma^2 @ z^2)`` (`GSDEActorNet`).

An env transform, `ExplorationNoise`, carries each snake's stream in the TensorDict (key
`NOISE_KEY`), the way TorchRL's ``gSDENoise`` does; `CorrelatedAction` after the actor turns it
into the action during collection. Every draw is a pure function of the env's seed, the snake,
the step at which its episode began and the step within it, so a run resumed where its
episodes end draws the same noise as one that never stopped (`make_collector` tells the
workers' transforms the step they resume at).

Log-probabilities. Each step's action is marginally a draw of the actor's distribution at that
step, ``TanhNormal(loc, scale)``; its log-probability under that distribution is what the
batch stores and what ``ClipPPOLoss`` and `TRPOStep` recompute, so the losses score every
action by the distribution that drew it, as the colored-noise and gSDE papers do (the
correlation between steps is not in the per-step likelihood ratio). TorchRL's own
``gSDEModule`` writes the action inside the actor, where ``ClipPPOLoss.get_dist`` would redraw
it with the new weights; here the action is drawn outside the actor and only scored inside it.
"""

from __future__ import annotations

import math

import numpy as np
import torch
from colorednoise import powerlaw_psd_gaussian
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn
from torchrl.data import Composite, Unbounded
from torchrl.envs.transforms import Transform
from torchrl.envs.transforms.utils import _get_reset
from torchrl.envs.utils import ExplorationType, exploration_type
from torchrl.modules import MLP, TanhNormal

NOISE_KEY = "exploration_noise"
"""Where `ExplorationNoise` writes each snake's noise for its next action."""
FEATURES_KEY = "gsde_features"
"""Where a gSDE actor writes its last hidden layer ``z``, which its noise multiplies."""
NOISES = ("white", "colored", "gsde")


def _stream(seed: int | None, *counters: int) -> np.random.Generator:
    """A generator that is a pure function of `seed` and `counters` (fresh entropy without a
    seed)."""
    if seed is None:
        return np.random.default_rng()
    return np.random.default_rng(np.random.SeedSequence([int(seed), *map(int, counters)]))


class ExplorationNoise(Transform):
    """Writes each snake's exploration noise for its next action under `NOISE_KEY`.

    ``noise="colored"``: ``shape`` is the action's; each episode's noise is a sequence of unit
    variance with power spectrum ``1 / f^beta``, drawn ``length`` steps at a time (an
    episode's worth), each block a function of (the env's seed, the snake, the step its episode
    began, the block). ``noise="gsde"``: ``shape`` is (actions, features); a unit Gaussian
    matrix drawn at each reset and every ``interval`` steps, a function of the same counters.

    The env's clock counts its steps from `start_step` (a resumed run's steps per snake). The
    seed is the base env's ``seed_value`` (a `SnakeEnv`'s seed), read at each reset.
    """

    def __init__(
        self,
        noise: str,
        shape: tuple[int, ...],
        beta: float = 1.0,
        interval: int = 1,
        length: int = 1800,
        start_step: int = 0,
    ):
        if noise not in ("colored", "gsde"):
            raise ValueError(f"noise={noise!r}; accepted: 'colored' or 'gsde'")
        super().__init__(in_keys=[], out_keys=[NOISE_KEY])
        self.noise, self.shape = noise, tuple(shape)
        self.beta, self.interval, self.length = float(beta), int(interval), int(length)
        self.clock = int(start_step)
        self.origin = self.block = self.current = self.cache = None

    @property
    def _snakes(self) -> int:
        return max(1, self.parent.batch_size.numel())

    def _seed(self):
        return getattr(self.parent.base_env, "seed_value", None)

    def _block_size(self) -> int:
        return self.length if self.noise == "colored" else self.interval

    def _draw(self, snake: int, block: int) -> np.ndarray:
        rng = _stream(self._seed(), snake, self.origin[snake], block)
        if self.noise == "colored":  # (length, *shape): time first
            series = powerlaw_psd_gaussian(self.beta, (*self.shape, self.length), random_state=rng)
            return np.moveaxis(series, -1, 0)
        return rng.standard_normal(self.shape)

    def _advance(self, snakes) -> None:
        """Set each of `snakes`' current noise from its step within its episode."""
        size = self._block_size()
        for s in snakes:
            t = self.clock - self.origin[s]
            block = t // size
            if block != self.block[s]:
                self.block[s], self.cache[s] = block, self._draw(s, block)
            self.current[s] = self.cache[s][t % size] if self.noise == "colored" else self.cache[s]

    def _output(self, like: TensorDictBase) -> torch.Tensor:
        value = torch.as_tensor(self.current, dtype=torch.float32)
        return value.reshape(*self.parent.batch_size, *self.shape).to(like.device)

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase):
        n = self._snakes
        if self.origin is None:
            self.origin = np.full(n, self.clock, dtype=np.int64)
            self.block = np.full(n, -1, dtype=np.int64)
            self.current = np.zeros((n, *self.shape))
            self.cache = [None] * n
        reset = None if tensordict is None else _get_reset(self.parent.reset_keys[0], tensordict)
        snakes = range(n) if reset is None else np.flatnonzero(reset.reshape(n).cpu().numpy())
        for s in snakes:
            self.origin[s], self.block[s] = self.clock, -1
        self._advance(snakes)
        tensordict_reset.set(NOISE_KEY, self._output(tensordict_reset))
        return tensordict_reset

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase):
        self.clock += 1
        self._advance(range(self._snakes))
        next_tensordict.set(NOISE_KEY, self._output(next_tensordict))
        return next_tensordict

    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        batch = self.parent.batch_size
        observation_spec[NOISE_KEY] = Unbounded(shape=(*batch, *self.shape), dtype=torch.float32)
        return observation_spec

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        raise NotImplementedError("ExplorationNoise draws during env steps; append it to an env")


class GSDEActorNet(nn.Module):
    """The paper's actor network with a gSDE scale: ``observation -> (loc, scale, z)``.

    ``z`` is the last hidden layer (the paper's 25 tanh units), detached as in SB3's gSDE, so
    the exploration does not shape the features; ``loc`` is a linear map of it and ``scale``
    ``sqrt(sigma^2 @ z^2)``, the standard deviation of the gSDE noise ``(sigma * E) @ z`` for a
    unit Gaussian ``E``. ``sigma`` starts at ``init_scale / sqrt(features)``, so a unit ``z``
    explores with ``init_scale``."""

    def __init__(self, n_obs: int, n_act: int, hidden, init_scale: float, zero_init: bool):
        super().__init__()
        *trunk, features = hidden
        self.trunk = MLP(
            in_features=n_obs,
            out_features=features,
            num_cells=list(trunk),
            activation_class=nn.Tanh,
            activate_last_layer=True,
        )
        self.head = nn.Linear(features, n_act)
        if zero_init:
            nn.init.zeros_(self.head.weight)
            nn.init.zeros_(self.head.bias)
        sigma = math.log(init_scale / math.sqrt(features))
        self.log_sigma = nn.Parameter(torch.full((n_act, features), sigma))

    @property
    def sigma(self) -> torch.Tensor:
        return self.log_sigma.exp()

    def forward(self, observation: torch.Tensor):
        z = self.trunk(observation)
        loc = self.head(z)
        z = z.detach()
        scale = (self.sigma.pow(2) @ z.pow(2).unsqueeze(-1)).squeeze(-1).clamp_min(1e-8).sqrt()
        return loc, scale, z


class CorrelatedAction(TensorDictModuleBase):
    """Placed after the actor in the collector's policy: replaces its white draw by one from the
    noise `ExplorationNoise` wrote, scored by the same ``TanhNormal(loc, scale)``.

    ``colored``: the pre-tanh action is ``loc + scale * n``. ``gsde``: ``loc + (sigma * E) @ z``
    (`sigma` a callable returning the actor's current sigma). Under a deterministic exploration
    type, or where the TensorDict carries no noise (an env without the transform), the actor's
    own output stands."""

    def __init__(self, actor, noise: str, low, high, sigma=None):
        super().__init__()
        if noise not in ("colored", "gsde"):
            raise ValueError(f"noise={noise!r}; accepted: 'colored' or 'gsde'")
        self.noise, self.sigma = noise, sigma
        self.default = actor.default_interaction_type
        self.log_prob_key = actor.log_prob_key
        self.register_buffer("low", torch.as_tensor(low, dtype=torch.float32))
        self.register_buffer("high", torch.as_tensor(high, dtype=torch.float32))
        extra = [FEATURES_KEY] if noise == "gsde" else []
        self.in_keys = ["loc", "scale", NOISE_KEY, *extra]
        self.out_keys = ["action", self.log_prob_key]

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        explore = exploration_type() or self.default
        if explore != ExplorationType.RANDOM or NOISE_KEY not in tensordict:
            return tensordict
        loc, scale, noise = (tensordict.get(k) for k in ("loc", "scale", NOISE_KEY))
        if self.noise == "colored":
            offset = scale * noise
        else:
            z = tensordict.get(FEATURES_KEY)
            offset = ((self.sigma() * noise) @ z.unsqueeze(-1)).squeeze(-1)
        dist = TanhNormal(loc, scale, low=self.low, high=self.high, tanh_loc=False)
        preimage = loc + offset
        transform = dist.transforms[0]
        action = transform(preimage)
        # scored on the pre-tanh value, as TanhNormal.sample_and_log_prob scores its own draws
        jacobian = transform.log_abs_det_jacobian(preimage, action).sum(-1)
        log_prob = dist.base_dist.log_prob(preimage) - jacobian  # base_dist sums the actions
        tensordict.set("action", action.detach())
        tensordict.set(self.log_prob_key, log_prob.detach())
        return tensordict


def exploring_policy(actor, noise: str, config):
    """The collector's policy for exploration `noise` on the env `config` (a `SnakeConfig`):
    the actor itself for white noise, the actor then `CorrelatedAction` otherwise."""
    if noise == "white":
        return actor
    from tensordict.nn import TensorDictSequential

    sigma = None
    if noise == "gsde":
        net = actor.module[0].module  # the GSDEActorNet, shared with the actor
        if not isinstance(net, GSDEActorNet):
            raise ValueError("exploration noise 'gsde' needs make_models(..., noise='gsde')")
        sigma = _Sigma(net)
    step = CorrelatedAction(actor, noise, config.action_low, config.action_high, sigma)
    return TensorDictSequential(actor, step)


class _Sigma:
    """``sigma`` of a `GSDEActorNet`, called where the noise is drawn. It holds the network as
    a plain attribute, so the policy's parameters are the actor's alone, and a copy of the
    policy (a lagged collector's, a worker's) reads its own copy of the actor."""

    def __init__(self, net: GSDEActorNet):
        self.net = net

    def __call__(self) -> torch.Tensor:
        return self.net.sigma


def noise_transform(exploration, config, features: int, start_step: int = 0):
    """The `ExplorationNoise` of an ``exploration`` config group on the env `config`, or None
    for white noise; `features` is the gSDE actor's hidden width, `start_step` the env steps
    each snake has already taken (a resumed run's)."""
    if exploration is None or exploration.noise == "white":
        return None
    n_act = len(config.action_low)
    shape = (n_act,) if exploration.noise == "colored" else (n_act, features)
    length = -(-config.max_episode_steps // config.action_repeat) + 1  # an episode's env steps
    return ExplorationNoise(
        exploration.noise,
        shape,
        beta=exploration.beta,
        interval=exploration.gsde_interval,
        length=length,
        start_step=start_step,
    )

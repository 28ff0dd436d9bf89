"""The paper's actor and critic, and the joint-feedback policy an evolution strategy trains."""

from __future__ import annotations

import math

import torch
from tensordict.nn import AddStateIndependentNormalScale, InteractionType, TensorDictModule
from torch import nn
from torchrl.modules import MLP, ProbabilisticActor, TanhNormal, ValueOperator

from snake_trl.errors import ConfigError
from snake_trl.sim.actions import body_coordinates, wave_shape
from snake_trl.sim.config import BASE_OBSERVATION, SnakeConfig
from snake_trl.train.exploration import FEATURES_KEY, GSDEActorNet

HIDDEN = (100, 50, 25)
"""The paper's actor and critic: three tanh layers of 100, 50 and 25 units (Tables IV, V)."""


def make_models(
    cfg: SnakeConfig,
    interaction: InteractionType = InteractionType.RANDOM,
    init_scale: float = 1.0,
    zero_init: bool = False,
    noise: str = "white",
    feedback: JointFeedback | None = None,
) -> tuple[ProbabilisticActor, ValueOperator]:
    """The paper's actor (a TanhNormal over the action bounds) and critic, for the env `cfg`.

    `interaction` is the actor's behaviour outside any ``set_exploration_type`` context;
    `init_scale` the actor's initial standard deviation before the tanh. `zero_init` zeroes the
    actor's output layer, so its mean action starts at the middle of the bounds whatever it
    observes: in a residual mode, a zero correction, the equation gait itself. `noise` is the
    exploration (`snake_trl.train.exploration`): "gsde" gives the actor a state-dependent scale
    (`GSDEActorNet`), "white" and "colored" the paper's learned scale per action. With a
    `feedback` policy (`JointFeedback`, an evolution strategy's), the actor's mean is that
    policy plus the network (`FeedbackPlusNetwork`; with `zero_init`, the policy itself); its
    gains train with the network only where they require grad (``model.feedback_trainable``).
    """
    n_obs, n_act = cfg.observation_size, len(cfg.action_low)
    low = torch.as_tensor(cfg.action_low, dtype=torch.float32)
    high = torch.as_tensor(cfg.action_high, dtype=torch.float32)
    if feedback is not None and noise == "gsde":
        raise ConfigError("a feedback actor (model.feedback_init) takes white or colored noise")
    if noise == "gsde":
        actor_net = GSDEActorNet(n_obs, n_act, HIDDEN, init_scale, zero_init)
        out_keys = ["loc", "scale", FEATURES_KEY]
    else:
        mean = MLP(
            in_features=n_obs, out_features=n_act, num_cells=list(HIDDEN), activation_class=nn.Tanh
        )
        if zero_init:
            nn.init.zeros_(mean[-1].weight)
            nn.init.zeros_(mean[-1].bias)
        if feedback is not None:
            mean = FeedbackPlusNetwork(feedback, mean)
        actor_net = nn.Sequential(
            mean,
            AddStateIndependentNormalScale(n_act, scale_lb=1e-4, init_value=math.log(init_scale)),
        )
        out_keys = ["loc", "scale"]
    actor = ProbabilisticActor(
        TensorDictModule(actor_net, in_keys=["observation"], out_keys=out_keys),
        in_keys=["loc", "scale"],
        distribution_class=TanhNormal,
        distribution_kwargs={"low": low, "high": high, "tanh_loc": False},
        return_log_prob=interaction != InteractionType.DETERMINISTIC,  # a replay needs none
        default_interaction_type=interaction,
    )
    critic = ValueOperator(
        MLP(in_features=n_obs, out_features=1, num_cells=list(HIDDEN), activation_class=nn.Tanh),
        in_keys=["observation"],
    )
    return actor, critic


FEEDBACK_MODES = ("residual", "smooth_residual")


class JointFeedback(nn.Module):
    """A residual policy of few parameters: each joint's correction is a linear feedback of its
    own state and of the path, ``c_i = g_w(s_i) w_i + g_a(s_i) theta_i + g_v(s_i) thetadot_i
    [+ g_q(s_i) q_i] + k_y y + k_h sin(yaw)``, clipped to the residual limit.

    ``w_i`` is the wave's own target this step (the config's wave at the observed phase),
    ``q_i`` its quadrature (the same wave a quarter period ahead: ``g_q`` shifts each joint's
    phase), ``theta_i`` and ``thetadot_i`` the observed joint angle and velocity, ``y`` and
    ``yaw`` the centroid's lateral offset and heading. Each gain is a polynomial of `terms`
    terms along the body, ``g(s) = g_0 + g_1 s [+ g_2 s^2]`` over ``s in [-1, 1]`` head to
    tail: `gains` is (signals, terms) and `steering` (2,); the default, 3 signals of 2 terms,
    is eight numbers in all. Zero plays the wave gait. ``g_w = -g_a = k`` is a tracking gain
    (``k (w_i - theta_i)``); ``g_a < 0`` alone softens the joints toward straight.
    """

    def __init__(self, cfg: SnakeConfig, terms: int = 2, quadrature: bool = False):
        super().__init__()
        if cfg.action_mode not in FEEDBACK_MODES or not cfg.include_joint_state:
            raise ConfigError(
                f"JointFeedback needs a residual env with the joint state observed; got "
                f"action_mode={cfg.action_mode!r}, include_joint_state={cfg.include_joint_state!r}"
                f" (accepted: action_mode in {FEEDBACK_MODES} with include_joint_state=true)"
            )
        if terms not in (1, 2, 3):
            raise ConfigError(f"JointFeedback terms={terms!r}; accepted: 1, 2 or 3")
        n = cfg.num_joints
        envelope, lag = wave_shape(n, cfg.amplitude_shape, cfg.phase_shape)
        envelope = torch.ones(n) if envelope is None else torch.as_tensor(envelope)
        lag = torch.as_tensor(cfg.phase_offset * lag)
        s = torch.as_tensor(body_coordinates(n)[0])
        self.num_joints, self.terms, self.quadrature = n, terms, bool(quadrature)
        self.register_buffer("amplitude", (cfg.amplitude * envelope).float())
        self.register_buffer("cos_lag", torch.cos(lag).float())
        self.register_buffer("sin_lag", torch.sin(lag).float())
        self.register_buffer("basis", torch.stack([s**k for k in range(terms)]).float())
        self.register_buffer("limit", torch.tensor(float(cfg.residual_limit)))
        self.gains = nn.Parameter(torch.zeros(4 if quadrature else 3, terms))
        self.steering = nn.Parameter(torch.zeros(2))

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        n, b = self.num_joints, BASE_OBSERVATION
        angle, velocity = observation[..., b : b + n], observation[..., b + n : b + 2 * n]
        sin_psi, cos_psi = observation[..., -2:-1], observation[..., -1:]
        wave = self.amplitude * (sin_psi * self.cos_lag - cos_psi * self.sin_lag)
        g = self.gains @ self.basis  # (signals, joints)
        path = observation[..., 5:7] @ self.steering  # centroid y, sin(centroid yaw)
        correction = g[0] * wave + g[1] * angle + g[2] * velocity + path.unsqueeze(-1)
        if self.quadrature:  # sin(psi - lag + pi/2)
            correction = correction + g[3] * self.amplitude * (
                cos_psi * self.cos_lag + sin_psi * self.sin_lag
            )
        return correction.clamp(-self.limit, self.limit)


class FeedbackPlusNetwork(nn.Module):
    """An actor mean of a `JointFeedback` policy plus a network: ``atanh(c / limit) + net(obs)``
    before the actor's tanh, so a zero network plays the feedback's correction ``c`` exactly
    (clipped within 0.999 of the residual limit, where atanh is finite)."""

    EDGE = 0.999

    def __init__(self, feedback: JointFeedback, network: nn.Module):
        super().__init__()
        self.feedback, self.network = feedback, network

    def forward(self, observation: torch.Tensor) -> torch.Tensor:
        unit = (self.feedback(observation) / self.feedback.limit).clamp(-self.EDGE, self.EDGE)
        return torch.atanh(unit) + self.network(observation)


def feedback_shape(state: dict) -> dict | None:
    """The `JointFeedback` arguments (terms, quadrature) of an actor state dict that holds one
    (a `FeedbackPlusNetwork` actor's), or None."""
    gains = next((v for k, v in state.items() if k.endswith("feedback.gains")), None)
    if gains is None:
        return None
    return {"terms": int(gains.shape[1]), "quadrature": int(gains.shape[0]) == 4}


def make_feedback_policy(
    cfg: SnakeConfig, parameters=None, terms: int = 2, quadrature: bool = False
) -> TensorDictModule:
    """A `JointFeedback` policy for the env `cfg` (``observation`` -> ``action``), its
    parameters (`gains` row by row, then `steering`) set from `parameters` if given."""
    module = JointFeedback(cfg, terms, quadrature)
    if parameters is not None:
        nn.utils.vector_to_parameters(
            torch.as_tensor(parameters, dtype=torch.float32), module.parameters()
        )
    return TensorDictModule(module, in_keys=["observation"], out_keys=["action"])

"""`snake_trl.train.exploration`: colored and gSDE noise, their log-probabilities and losses,
and a resumed stream; `action_repeat` and the horizon it sets."""

import dataclasses
import math

import numpy as np
import pytest
import torch
from torchrl.envs.utils import ExplorationType, set_exploration_type
from torchrl.objectives import ClipPPOLoss
from torchrl.objectives.value import GAE

from snake_trl import SnakeConfig, SnakeEnv, evaluate, serpenoid_policy
from snake_trl.errors import ConfigError
from snake_trl.train.collection import make_env
from snake_trl.train.config import ExplorationConfig
from snake_trl.train.exploration import NOISE_KEY, exploring_policy
from snake_trl.train.models import make_models
from snake_trl.train.trpo import TRPOStep

BODY = SnakeConfig(num_joints=5, action_mode="residual", include_joint_state=True)


def collect(noise: str, steps: int, config=BODY, seed=3, start_step=0, snakes=2, beta=1.0, every=1):
    """`steps` training steps of a fresh zero-mean actor on `snakes` snakes: (rollout, actor).
    `beta` is the colored noise's exponent, `every` gSDE's resample interval."""
    torch.manual_seed(0)
    options = {"colored": {"beta": beta}, "gsde": {"gsde_interval": every}}.get(noise, {})
    exploration = ExplorationConfig(noise=noise, **options)
    actor, critic = make_models(config, init_scale=0.05, zero_init=True, noise=noise)
    env = make_env(config, seed, num_envs=snakes, exploration=exploration, start_step=start_step)
    try:
        with set_exploration_type(ExplorationType.RANDOM), torch.no_grad():
            td = env.rollout(
                steps, exploring_policy(actor, noise, config), break_when_any_done=False
            )
    finally:
        env.close()
    return td, actor, critic


def spectral_slope(series: np.ndarray) -> float:
    """The log-log slope of the mean periodogram of `series` (..., time), over all but the
    lowest and the highest frequencies."""
    x = series - series.mean(-1, keepdims=True)
    power = (np.abs(np.fft.rfft(x, axis=-1)) ** 2).reshape(-1, x.shape[-1] // 2 + 1).mean(0)
    f = np.fft.rfftfreq(x.shape[-1])
    keep = slice(2, len(f) - 1)
    return float(np.polyfit(np.log(f[keep]), np.log(power[keep]), 1)[0])


@pytest.mark.parametrize("beta", [0.0, 0.5, 1.0, 2.0])
def test_colored_actions_have_the_power_spectrum_of_their_beta(beta):
    config = SnakeConfig(**{**BODY.to_dict(), "max_episode_steps": 256})
    td, actor, _ = collect(
        "colored", 256, config, beta=beta, snakes=4
    )  # snakes: cheaper than steps
    # the action is loc + scale * noise through the tanh: recover the noise from the action
    low, high = BODY.action_low[0], BODY.action_high[0]
    unit = (2 * td["action"].double() - (high + low)) / (high - low)
    preimage = torch.atanh(unit.clamp(-1 + 1e-12, 1 - 1e-12))
    noise = ((preimage - td["loc"].double()) / td["scale"].double()).numpy()
    np.testing.assert_allclose(noise, td[NOISE_KEY].double().numpy(), atol=1e-3)
    slope = spectral_slope(np.moveaxis(noise, 1, -1))  # (snakes, actions, time)
    assert abs(slope + beta) < 0.25, (beta, slope)
    # unit variance, as white noise of the actor's scale has
    assert 0.7 < noise.std() < 1.3


def test_white_and_gsde_noise_differ_in_correlation_as_they_should():
    td, _, _ = collect("gsde", 240, every=30)
    noise = td[NOISE_KEY]  # (snakes, time, actions, features): redrawn every 30 steps
    same = [torch.equal(noise[:, t], noise[:, t + 1]) for t in range(239)]
    assert [t for t, s in enumerate(same) if not s] == list(range(29, 239, 30))
    action = td["action"][0].numpy()
    lag1 = np.mean([np.corrcoef(action[:-1, j], action[1:, j])[0, 1] for j in range(5)])
    assert lag1 > 0.5  # within a block the noise changes only with the state


@pytest.mark.parametrize("noise", ["colored", "gsde"])
def test_the_stored_log_prob_is_the_actor_s_own_and_the_losses_have_finite_gradients(noise):
    td, actor, critic = collect(noise, 64, every=8)
    with torch.no_grad():
        own = actor.get_dist(td).log_prob(td["action"])
    torch.testing.assert_close(td["action_log_prob"], own, atol=1e-4, rtol=1e-5)
    GAE(gamma=0.99, lmbda=0.95, value_network=critic)(td)
    loss = ClipPPOLoss(actor, critic, clip_epsilon=0.2)
    out = loss(td.reshape(-1))
    total = out["loss_objective"] + out["loss_critic"]
    total.backward()
    grads = [p.grad for p in loss.parameters() if p.grad is not None]
    assert grads and all(torch.isfinite(g).all() for g in grads)
    # at the collecting weights the ratio is 1: the loss scores the action that was drawn
    assert abs(out["clip_fraction"].item()) < 1e-6
    info = TRPOStep(actor, max_kl=0.01).step(td.reshape(-1))
    assert all(math.isfinite(v) for v in info.values())


@pytest.mark.parametrize("noise", ["colored", "gsde"])
def test_a_resumed_stream_continues_the_noise_bit_for_bit(noise):
    # episodes of 16 steps: the resumed env starts where the second episode began
    config = SnakeConfig(**{**BODY.to_dict(), "max_episode_steps": 16})
    straight, _, _ = collect(noise, 32, config, every=5)
    resumed, _, _ = collect(noise, 16, config, start_step=16, every=5)
    assert torch.equal(straight[NOISE_KEY][:, 16:], resumed[NOISE_KEY])
    assert torch.equal(straight["action"][:, 16:], resumed["action"])
    # another env seed, another stream
    other, _, _ = collect(noise, 16, config, seed=4, every=5)
    assert not torch.equal(other[NOISE_KEY], straight[NOISE_KEY][:, :16])


def test_deterministic_evaluation_ignores_the_noise():
    torch.manual_seed(0)
    body = dataclasses.replace(BODY, max_episode_steps=300)  # 10 s: the noise acts from step 1
    actor, _ = make_models(body, init_scale=0.05, noise="colored")
    env = make_env(body, 3, exploration=ExplorationConfig(noise="colored"))
    env_plain = SnakeEnv.from_config(body, seed=3)
    try:
        policy = exploring_policy(actor, "colored", body)
        a = evaluate(env, policy)[0]
        b = evaluate(env_plain, actor)[0]
    finally:
        env.close(), env_plain.close()
    assert a == b


def test_a_gsde_policy_needs_a_gsde_actor_and_bad_settings_are_one_line():
    actor, _ = make_models(BODY)
    with pytest.raises(ValueError, match="make_models"):
        exploring_policy(actor, "gsde", BODY)
    with pytest.raises(ConfigError, match=r"exploration.noise='pink' is not known; accepted"):
        ExplorationConfig(noise="pink")
    with pytest.raises(ConfigError, match=r"exploration.gsde_interval=0 is out of range"):
        ExplorationConfig(noise="gsde", gsde_interval=0)
    with pytest.raises(ConfigError, match=r"action_repeat=0 is out of range"):
        SnakeConfig(action_repeat=0)


@pytest.mark.parametrize(
    ("trained", "asked", "fits"),
    [
        ("white", "colored", True),
        ("colored", "white", True),
        ("white", "gsde", False),
        ("gsde", "colored", False),
        ("gsde", "gsde", True),
    ],
)
def test_a_resume_changes_the_noise_only_where_the_actor_fits(trained, asked, fits):
    from types import SimpleNamespace

    from snake_trl.train.checkpoints import check_same_actor

    checkpoint = {"config": {"exploration": {"noise": trained}}}
    cfg = SimpleNamespace(resume="r/last.pt", exploration=ExplorationConfig(noise=asked))
    if fits:
        check_same_actor(checkpoint, cfg)
    else:
        with pytest.raises(ConfigError, match=rf"does not fit exploration.noise='{asked}'"):
            check_same_actor(checkpoint, cfg)


@pytest.mark.parametrize("repeat", [3, 4])
def test_action_repeat_holds_the_action_and_meters_the_same_episode(repeat):
    """A constant action (the omega-mode serpenoid) is the same gait at any repeat: the same
    time, work and progress, in fewer env steps, and the episode ends on its own control step."""
    kwargs = dict(num_joints=5, action_mode="omega", reset_noise=0.05, max_episode_steps=301)
    results = []
    for k in (1, repeat):
        env = SnakeEnv(seed=0, action_repeat=k, **kwargs)
        try:
            td = env.rollout(400, serpenoid_policy(env), break_when_any_done=True)
            env.set_seed(0)
            results.append((evaluate(env, serpenoid_policy(env))[0], td.shape[0]))
        finally:
            env.close()
    (one, steps_one), (many, steps_many) = results
    assert steps_one == 301 and steps_many == math.ceil(301 / repeat)
    assert many["episode_steps"] == one["episode_steps"] == 301
    for key in ("speed_mps", "energy_j", "mean_abs_power_w", "mean_power_w", "episode_return"):
        assert many[key] == pytest.approx(one[key], rel=1e-5), key


def test_action_repeat_sets_the_horizon_in_seconds():
    assert SnakeConfig().horizon(0.95) == pytest.approx((20.0, 20 / 30))
    assert SnakeConfig(action_repeat=4).horizon(0.99) == pytest.approx((100.0, 400 / 30))
    assert SnakeConfig(action_repeat=4).step_dt == pytest.approx(4 / 30)
    # a config at its defaults writes what it wrote before the field existed
    assert "action_repeat" not in SnakeConfig().to_dict()
    assert SnakeConfig(action_repeat=2).to_dict()["action_repeat"] == 2


ES = "artifacts/energy_saving/best/last.pt"


def test_a_feedback_actor_starts_at_the_evolution_strategy_s_policy_and_reloads(tmp_path):
    from types import SimpleNamespace

    from tensordict.nn import InteractionType

    from snake_trl import load_policy
    from snake_trl.train.checkpoints import actor_feedback, load_checkpoint, save_atomic

    ckpt = load_checkpoint(ES)
    snake = SnakeConfig(**ckpt["env_kwargs"])
    cfg = SimpleNamespace(model=SimpleNamespace(feedback_init=ES, feedback_trainable=False))
    feedback = actor_feedback(cfg, snake, None)
    actor, _ = make_models(snake, InteractionType.DETERMINISTIC, zero_init=True, feedback=feedback)
    env = SnakeEnv.from_config(snake, seed=0)
    try:
        with set_exploration_type(ExplorationType.DETERMINISTIC), torch.no_grad():
            td = env.rollout(60, load_policy(ES))
            torch.testing.assert_close(actor(td.clone())["action"], td["action"], atol=1e-7, rtol=0)
    finally:
        env.close()
    # a checkpoint of it rebuilds the same actor, feedback included
    path = tmp_path / "last.pt"
    save_atomic(
        {"recipe": "ppo_snake", "actor": actor.state_dict(), "env_kwargs": snake.to_dict()}, path
    )
    assert torch.equal(load_policy(path)(td.clone())["action"], actor(td.clone())["action"])
    # ... and a resumed run rebuilds the feedback's shape from its checkpoint alone
    again = actor_feedback(
        SimpleNamespace(model=SimpleNamespace(feedback_init=None, feedback_trainable=False)),
        snake,
        {"actor": actor.state_dict()},
    )
    assert again.gains.shape == feedback.gains.shape
    assert not any(p.requires_grad for p in feedback.parameters()), "kept, by default"
    with pytest.raises(ConfigError, match="is not an evolution strategy's checkpoint"):
        actor_feedback(
            SimpleNamespace(
                model=SimpleNamespace(feedback_init=str(path), feedback_trainable=False)
            ),
            snake,
            None,
        )
    other = SnakeConfig(**{**snake.to_dict(), "omega": 0.5})
    with pytest.raises(ConfigError, match="was trained on another env"):
        actor_feedback(cfg, other, None)
    with pytest.raises(ConfigError, match="takes white or colored noise"):
        make_models(snake, noise="gsde", feedback=feedback)


@pytest.mark.slow
@pytest.mark.parametrize("noise", ["colored", "gsde"])
def test_a_run_resumed_on_an_episode_boundary_is_bit_identical_with_correlated_noise(
    noise, tmp_path
):
    from conftest import run_in_process

    from snake_trl.infra.rundir import read_scalar
    from snake_trl.train.checkpoints import load_checkpoint

    # episodes of 16 steps, batches of 8 snakes x 16 steps: every batch ends every episode
    aligned = [
        "env.overrides.num_joints=5",
        "env.overrides.max_episode_steps=16",
        "env.num_workers=1",
        "env.num_envs=8",
        "collector.frames_per_batch=128",
        "loss.epochs=2",
        "loss.mini_batch_size=64",
        "eval.interval_frames=100000",
        "logger.progress_bar=false",
        f"exploration.noise={noise}",
        *(["exploration.gsde_interval=5"] if noise == "gsde" else []),
    ]
    straight, split = tmp_path / "straight", tmp_path / "split"
    for args in (  # in this process: the process is not the subject
        [*aligned, "collector.total_frames=384", f"logger.run_dir={straight}"],
        [*aligned, "collector.total_frames=128", f"logger.run_dir={split}"],
        [f"resume={split / 'last.pt'}", "collector.total_frames=384"],
    ):
        assert run_in_process("ppo_snake.py", *args).returncode == 0
    a, b = load_checkpoint(straight / "last.pt"), load_checkpoint(split / "last.pt")
    for key, value in a["actor"].items():
        assert torch.equal(value, b["actor"][key]), key
    loss = (read_scalar(d, "losses/loss_objective") for d in (straight, split))
    np.testing.assert_array_equal(*loss)


def test_the_open_loop_equivalent_of_an_open_loop_correction_is_itself():
    from tensordict.nn import TensorDictModule

    from snake_trl.studies.openloop import PhaseCorrection, fit_open_loop, paired_cot_ratio

    # 90 steps at omega 0.55 span 1.65 rad of the wave phase, enough to tell 3 harmonics apart
    config = SnakeConfig(**{**BODY.to_dict(), "max_episode_steps": 90, "omega": 0.55})
    torch.manual_seed(1)
    coefficients = 0.02 * torch.randn(5, 7, dtype=torch.float64)
    policy = TensorDictModule(
        PhaseCorrection(coefficients, config.residual_limit), ["observation"], ["action"]
    )
    fitted = fit_open_loop(policy, config.to_dict(), [0, 1])
    torch.testing.assert_close(fitted.module.coefficients, coefficients, atol=1e-6, rtol=0)
    with pytest.raises(ValueError, match="needs a residual mode"):
        fit_open_loop(policy, SnakeConfig(num_joints=5).to_dict(), [0])
    # the gain is the paired ratio: equal episodes give exactly 1, a policy at 0.9x gives 0.9
    episodes = [[{"cost_of_transport": c} for c in (0.1, 0.2, 0.3)] for _ in range(3)]
    assert paired_cot_ratio(episodes, episodes)["mean"] == pytest.approx(1.0)
    cheaper = [[{"cost_of_transport": 0.9 * e["cost_of_transport"]} for e in s] for s in episodes]
    gain = paired_cot_ratio(cheaper, episodes)
    assert gain["mean"] == pytest.approx(0.9) and gain["low"] == pytest.approx(0.9)

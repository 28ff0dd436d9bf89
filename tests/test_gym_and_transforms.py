import gymnasium as gym
import numpy as np
import pytest
import torch
from conftest import play, random_actions
from gymnasium.utils.env_checker import check_env
from torchrl.envs import Compose, RewardSum, StepCounter, TransformedEnv
from torchrl.envs.utils import check_env_specs

import snake_trl
from snake_trl import (
    EpisodeEnergy,
    SnakeConfig,
    SnakeCore,
    episode_metrics,
    evaluate,
    serpenoid_policy,
)
from snake_trl.sim.gym_env import NO_LIMIT, SnakeGymEnv


def test_gym_id_passes_gymnasium_checker():
    env = gym.make(snake_trl.GYM_ID, num_joints=5, reset_noise=0.05)
    try:
        check_env(env.unwrapped)
    finally:
        env.close()


def test_gym_env_is_the_same_physics(make_env):
    torchrl_env = make_env(5, "joints", seed=0)
    actions = random_actions(torchrl_env, 25)
    expected = play(torchrl_env, actions)
    gym_env = SnakeGymEnv(num_joints=5, action_mode="joints")
    try:
        gym_env.reset(seed=0)
        for t, action in enumerate(actions):
            obs, reward, terminated, truncated, info = gym_env.step(action.numpy())
            np.testing.assert_array_equal(obs, expected["observation"][t].numpy())
            assert reward == pytest.approx(expected["reward"][t].item(), abs=1e-6)
            terms = [v for k, v in info.items() if k.startswith("reward_")]
            assert len(terms) == 5 and sum(terms) == pytest.approx(reward, abs=1e-6)
            assert not any(isinstance(v, dict) for v in info.values())
            assert info["joint_abs_power"].shape == (5,)
    finally:
        gym_env.close()


def test_gym_preset_and_bad_render_mode():
    env = gym.make(snake_trl.GYM_ID, preset="paper", num_joints=5)
    try:
        assert env.observation_space.shape == (9,) and env.unwrapped.config.num_joints == 5
        env.reset(seed=0)
        with pytest.raises(ValueError, match=r"options=\{'reset_noise': 0.5\} is not accepted"):
            env.reset(seed=0, options={"reset_noise": 0.5})  # it would be dropped: no such option
        with pytest.raises(ValueError, match=r"out of range; accepted: an integer in \[0, 2\*\*64"):
            env.reset(seed=2**64)  # SnakeEnv's range (gymnasium refuses a negative one)
        with pytest.raises(ValueError, match=r"shape \(3,\) does not fit.*accepted: shape \(1,\)"):
            env.unwrapped.step(np.zeros(3))  # the omega mode takes one action
    finally:
        env.close()
    with pytest.raises(ValueError, match="render_mode='human'"):
        SnakeGymEnv(render_mode="human")


def _meter_env(make_env, **kwargs):
    return TransformedEnv(
        make_env(5, "joints", seed=0, **kwargs),
        Compose(StepCounter(), RewardSum(), EpisodeEnergy()),
    )


def test_episode_energy_specs(make_env):
    check_env_specs(_meter_env(make_env), seed=0)


def test_episode_energy_accumulates_and_resets(make_env):
    env = _meter_env(make_env, max_episode_steps=6)
    dt = env.base_env.control_dt
    td = env.rollout(15, break_when_any_done=False)
    nxt = td["next"]
    # the first episode is steps 0..5; the second starts at step 6 after the auto-reset
    torch.testing.assert_close(
        nxt["episode_abs_energy_j"][5], nxt["joint_abs_power"][:6].sum().reshape(1) * dt
    )
    torch.testing.assert_close(nxt["episode_joint_energy_j"][5], nxt["joint_power"][:6].sum(0) * dt)
    torch.testing.assert_close(nxt["episode_progress_m"][5], nxt["progress_m"][:6].sum(0))
    torch.testing.assert_close(
        nxt["episode_abs_energy_j"][8], nxt["joint_abs_power"][6:9].sum().reshape(1) * dt
    )
    assert nxt["step_count"][8].item() == 3


def test_evaluate_energy_is_integral_of_power(make_env):
    env = _meter_env(make_env, max_episode_steps=40)
    policy = serpenoid_policy(env.base_env)
    (metrics,) = evaluate(env, policy)
    td = env.rollout(40, policy, break_when_any_done=True)
    dt = env.base_env.control_dt
    energy = td["next", "joint_abs_power"].double().sum().item() * dt
    assert metrics["energy_j"] == pytest.approx(energy, rel=1e-9)
    assert metrics["energy_j"] == pytest.approx(
        td["next", "episode_abs_energy_j"][-1].item(), rel=1e-5
    )
    assert metrics["mean_abs_power_w"] == pytest.approx(energy / (40 * dt), rel=1e-9)
    q_k = td["next", "joint_power"].double().mean(0).numpy()
    np.testing.assert_allclose(metrics["joint_mean_power_w"], q_k, rtol=1e-9)
    assert metrics["mean_power_w"] == pytest.approx(q_k.sum(), rel=1e-9)
    assert not metrics["reached"] and np.isnan(metrics["time_to_target_s"])


def test_episode_metrics_known_answer():
    metrics = episode_metrics(
        reached=True,
        steps=300,
        dt=0.1,
        progress_m=10.0,
        joint_energy_j=[30.0, -6.0],
        abs_energy_j=98.1,
        total_mass_kg=2.0,
        episode_return=50.0,
    )
    assert metrics["time_to_target_s"] == 30.0
    assert metrics["speed_mps"] == pytest.approx(10 / 30)
    assert metrics["joint_mean_power_w"] == pytest.approx([1.0, -0.2])
    assert metrics["mean_power_w"] == pytest.approx(0.8)
    assert metrics["mean_abs_power_w"] == pytest.approx(98.1 / 30)
    assert metrics["cost_of_transport"] == pytest.approx(98.1 / (2.0 * 9.81 * 10.0))
    backwards = episode_metrics(
        reached=False,
        steps=10,
        dt=0.1,
        progress_m=-1.0,
        joint_energy_j=[0.0],
        abs_energy_j=1.0,
        total_mass_kg=1.0,
        episode_return=0.0,
    )
    assert backwards["cost_of_transport"] == float("inf") and backwards["speed_mps"] < 0


def test_serpenoid_policy_plays_the_same_gait_in_omega_and_serpenoid_modes(make_env):
    # 0.5 is exact in float32, so both modes see the very same A, omega and phi
    gait = {"amplitude": 0.5, "omega": 0.5, "phase_offset": 0.5}
    omega_env, serpenoid_env = (
        make_env(5, "omega", seed=0, **gait),
        make_env(5, "serpenoid", seed=0, **gait),
    )
    expected = omega_env.rollout(60, serpenoid_policy(omega_env))
    got = serpenoid_env.rollout(60, serpenoid_policy(serpenoid_env))
    assert (got["next", "head_position"] == expected["next", "head_position"]).all()
    assert (got["action"] == torch.tensor([0.5, 0.5, 0.5])).all()


def test_joints_mode_policy_sends_the_omega_mode_targets(make_env):
    env = make_env(5, "joints", seed=0)
    td = env.rollout(50, serpenoid_policy(env))
    # the omega-mode core turns a constant omega into these targets, step after step
    core = make_env(5, "omega", seed=0).batch
    core.reset()
    targets = np.stack([core.joint_targets(np.array([[env.config.omega]]))[0] for _ in range(50)])
    np.testing.assert_allclose(td["action"].numpy(), targets, atol=1e-5)
    cfg = env.config
    t = np.arange(50)[:, None] * cfg.control_dt
    np.testing.assert_allclose(td["sim_time_s"].numpy(), t, atol=1e-5)
    expected = cfg.amplitude * np.sin(cfg.omega * t - cfg.phase_offset * np.arange(5))
    np.testing.assert_allclose(targets, expected, atol=1e-9)


def test_serpenoid_policy_rejects_fixed_parameters_in_omega_mode(make_env):
    env = make_env(5, "omega", seed=0)
    with pytest.raises(ValueError, match="omega' mode"):
        serpenoid_policy(env, amplitude=0.1)
    assert serpenoid_policy(env, omega=1.0)(env.reset())["action"].item() == 1.0


@pytest.mark.slow
def test_stable_baselines3_trains_on_the_gym_id(tmp_path, monkeypatch):
    sb3 = pytest.importorskip("stable_baselines3")
    monkeypatch.setenv("SB3_LOGDIR", str(tmp_path))  # its logger's folder, else /tmp/SB3-<time>
    env = gym.make(snake_trl.GYM_ID, num_joints=5, max_episode_steps=64)
    try:
        model = sb3.PPO("MlpPolicy", env, n_steps=64, batch_size=32, n_epochs=1, seed=0)
        before = [p.detach().clone() for p in model.policy.parameters()]
        model.learn(total_timesteps=128)
        after = list(model.policy.parameters())
        assert any(not torch.equal(b, a) for b, a in zip(before, after, strict=True))
        action, _ = model.predict(env.reset(seed=0)[0], deterministic=True)
        assert env.action_space.contains(action.astype(np.float32))
    finally:
        env.close()


def test_the_registered_id_carries_the_episode_limit_and_make_can_shorten_it():
    assert gym.spec(snake_trl.GYM_ID).max_episode_steps == 1800
    env = gym.make(snake_trl.GYM_ID, num_joints=5, max_episode_steps=3)
    try:
        env.reset(seed=0)
        ends = [env.step(env.action_space.sample())[3] for _ in range(3)]
        assert ends == [False, False, True]
    finally:
        env.close()


@pytest.mark.slow
def test_torchrl_gym_env_batches_the_flat_info():
    from torchrl.envs import GymEnv

    env = GymEnv("snake_trl:snake_trl/Snake-v1", num_envs=2, num_joints=5)
    try:
        td = env.rollout(3)
        assert td.batch_size == (2, 3)
        assert td["next", "reward_progress"].shape == (2, 3)
        assert td["next", "joint_abs_power"].shape == (2, 3, 5)
    finally:
        env.close()


def test_make_s_max_episode_steps_is_the_limit_above_the_default_too():
    env = gym.make(snake_trl.GYM_ID, num_joints=5, max_episode_steps=1803)
    env.reset(seed=0)
    action = np.zeros(env.action_space.shape, dtype=np.float32)
    steps, terminated, truncated = 0, False, False
    while not (terminated or truncated):
        *_, terminated, truncated, _ = env.step(action)
        steps += 1
    env.close()
    assert (steps, terminated, truncated) == (1803, False, True)
    # with a decision every 2 control steps too: the env keeps no limit of its own (its 1800
    # control steps would end an episode at 900 decisions), so TimeLimit's N decisions it is
    env = gym.make(snake_trl.GYM_ID, num_joints=5, action_repeat=2, max_episode_steps=905)
    assert env.unwrapped.config.max_episode_steps == NO_LIMIT and env.spec.max_episode_steps == 905
    env.close()
    # built directly, the env keeps a limit it is given
    direct = SnakeGymEnv(num_joints=5, max_episode_steps=4)
    direct.reset(seed=0)
    ends = [direct.step(np.zeros(direct.action_space.shape))[3] for _ in range(4)]
    direct.close()
    assert ends == [False, False, False, True]


def test_a_bad_action_to_the_gym_env_or_no_policy_to_evaluate_is_one_line():
    from snake_trl import GYM_ID, SnakeEnv

    env = gym.make(GYM_ID, num_joints=5)
    with pytest.raises(gym.error.Error, match="Seed must be greater or equal to zero"):
        env.reset(seed=-1)  # gymnasium's own check; the env stays usable after it
    env.reset(seed=0)
    env.step(np.array([1.0], dtype=np.float32))
    bad = [("a", "not real numbers"), ([0.1, 0.2], "does not fit"), ([np.nan], "not finite")]
    bad += [(np.array([1 + 1j]), "not real"), (np.array([True]), "not real")]  # SnakeEnv's too
    bad += [(np.zeros((1, 1)), "shape \\(1, 1\\) does not fit")]
    try:
        for action, said in bad:
            with pytest.raises(ValueError, match=f"{said}.*accepted"):
                env.step(action)
    finally:
        env.close()
    core = SnakeCore(SnakeConfig(num_joints=5, action_mode="joints"))  # the same, under both
    try:
        for angles, said in (([0.1, 0.2], "shape \\(2,\\) does not fit"), ([np.nan] * 5, "fin")):
            with pytest.raises(ValueError, match=f"joint_angles .*{said}.*accepted"):
                core.reset(angles)
        core.reset()
        with pytest.raises(ValueError, match="action .*not finite; accepted: finite values"):
            core.step([np.nan] * 5)
    finally:
        core.close()
    snake = SnakeEnv(num_joints=5)
    try:
        with pytest.raises(TypeError, match="policy=None is not a policy; accepted"):
            evaluate(snake, None)
        with pytest.raises(TypeError, match="env=None is not an env; accepted: a SnakeEnv"):
            evaluate(None, serpenoid_policy(snake))
    finally:
        snake.close()

import csv
import math

import numpy as np
import pytest
import torch
from conftest import play, random_actions, run_in_process, run_script
from torchrl.envs.utils import check_env_specs

from snake_trl import SnakeConfig, SnakeEnv, serpenoid_policy
from snake_trl.sim.actions import ACTION_MODES, ActionMode, register
from snake_trl.sim.batch import SnakeBatch
from snake_trl.train.checkpoints import load_checkpoint
from snake_trl.train.models import make_models

GAIT = {"amplitude": 0.136, "omega": 0.589, "phase_offset": 0.517}


def step_batch(mode, actions, steps=40, **kwargs):
    """Observations, powers and joint angles of `steps` steps of 2 snakes of 5 joints."""
    batch = SnakeBatch(SnakeConfig(num_joints=5, action_mode=mode, **GAIT, **kwargs), 2)
    try:
        batch.reset()
        outs = [batch.step(actions) for _ in range(steps)]
    finally:
        batch.close()
    return {k: np.stack([o[k] for o in outs]) for k in ("observation", "joint_abs_power")}


def test_every_mode_is_registered_with_bounds_for_the_config():
    for name, mode in ACTION_MODES.items():
        cfg = SnakeConfig(num_joints=5, action_mode=name)
        assert len(cfg.action_low) == len(mode.bounds(cfg)) > 0, name
        assert (cfg.action_low < cfg.action_high).all(), name
        assert cfg.observation_size == 9 + len(mode.observed), name


def test_zero_residual_plays_its_serpenoid_bit_for_bit():
    plain = step_batch("serpenoid", np.tile(list(GAIT.values()), (2, 1)))
    residual = step_batch("residual", np.zeros((2, 5)))
    np.testing.assert_array_equal(residual["observation"][..., :9], plain["observation"])
    np.testing.assert_array_equal(residual["joint_abs_power"], plain["joint_abs_power"])


def test_residual_observes_the_wave_phase_and_its_correction_moves_the_joints():
    cfg = SnakeConfig(num_joints=5, action_mode="residual", **GAIT, residual_limit=0.05)
    np.testing.assert_array_equal(cfg.action_high, [0.05] * 5)
    obs = step_batch("residual", np.zeros((2, 5)), steps=3)["observation"]
    phase = GAIT["omega"] * cfg.control_dt * np.arange(1, 4)
    np.testing.assert_allclose(obs[:, 0, 9:], np.stack([np.sin(phase), np.cos(phase)], 1))
    bent = step_batch("residual", np.full((2, 5), 0.1), residual_limit=0.1)
    straight = step_batch("residual", np.zeros((2, 5)), residual_limit=0.1)
    assert np.abs(bent["observation"] - straight["observation"])[..., :9].max() > 1e-3


def test_smooth_serpenoid_filters_the_parameters_toward_the_action():
    start = np.tile(list(GAIT.values()), (2, 1))
    held = step_batch("smooth_serpenoid", start)
    plain = step_batch("serpenoid", start)
    np.testing.assert_array_equal(held["observation"][..., :9], plain["observation"])
    target = np.array([0.3, 1.5, 0.8])
    obs = step_batch("smooth_serpenoid", np.tile(target, (2, 1)), parameter_smoothing_s=0.5)[
        "observation"
    ]
    gain = 1 - math.exp(-(8 / 240) / 0.5)
    for t in (0, 9, 39):  # p_t = target - (target - start) (1 - gain)^(t+1)
        expected = target - (target - start[0]) * (1 - gain) ** (t + 1)
        np.testing.assert_allclose(obs[t, 0, 9:], expected, rtol=1e-12)


def test_smooth_residual_filters_the_correction_and_resets_it_per_snake():
    cfg = SnakeConfig(num_joints=5, action_mode="smooth_residual", **GAIT)
    smooth, plain = ACTION_MODES["smooth_residual"](cfg, 2), ACTION_MODES["residual"](cfg, 2)
    target = np.full((2, 5), 0.08)
    gain = 1 - math.exp(-cfg.control_dt / cfg.parameter_smoothing_s)
    for t in range(30):  # c_t = target (1 - (1 - gain)^(t+1)) on top of the same wave
        expected = plain.targets(np.zeros((2, 5))) + target * (1 - (1 - gain) ** (t + 1))
        np.testing.assert_allclose(smooth.targets(target), expected, rtol=1e-12)
    smooth.reset(np.array([0]))
    plain.reset(np.array([0]))
    after = smooth.targets(target) - plain.targets(np.zeros((2, 5)))
    np.testing.assert_allclose(after[0], target[0] * gain, rtol=1e-12)
    np.testing.assert_allclose(after[1], target[1] * (1 - (1 - gain) ** 31), rtol=1e-12)
    zero = step_batch("smooth_residual", np.zeros((2, 5)))
    residual = step_batch("residual", np.zeros((2, 5)))
    np.testing.assert_array_equal(zero["observation"], residual["observation"])


@pytest.mark.parametrize("mode", ["residual", "smooth_serpenoid", "smooth_residual"])
def test_new_modes_pass_torchrl_spec_checks_batched_and_not(make_env, mode):
    for num_envs in (None, 3):
        env = make_env(num_joints=5, action_mode=mode, num_envs=num_envs, seed=0)
        check_env_specs(env)


def test_modes_reset_their_state_with_the_snake(make_env):
    env = make_env(num_joints=5, action_mode="smooth_serpenoid", num_envs=2, seed=0)
    td = env.reset()
    for _ in range(5):
        td["action"] = torch.tensor([[0.9, 1.9, 1.4]] * 2)
        td = env.step(td)["next"]
    td["_reset"] = torch.tensor([[True], [False]])
    td = env.reset(td)
    start = torch.tensor([0.2, SnakeConfig().omega, 0.4])
    torch.testing.assert_close(td["observation"][0, 9:], start)
    assert not torch.allclose(td["observation"][1, 9:], start)


def test_the_serpenoid_policy_is_a_zero_residual_and_refuses_another_gait(make_env):
    env = make_env(num_joints=5, action_mode="residual", seed=0)
    policy = serpenoid_policy(env)
    out = play(env, [policy(env.reset())["action"]] * 3)
    assert out["joint_abs_power"].sum() > 0
    assert (policy(env.reset())["action"] == 0).all()
    with pytest.raises(ValueError, match="omega"):
        serpenoid_policy(env, omega=1.0)


def test_a_registered_mode_is_one_class():
    @register
    class Frozen(ActionMode):
        name = "frozen_test"

        @staticmethod
        def bounds(config):
            return [(-1.0, 1.0)]

        def targets(self, actions):
            return np.zeros((len(actions), self.config.num_joints))

    try:
        env = SnakeEnv(num_joints=5, action_mode="frozen_test", seed=0)
        out = play(env, random_actions(env, 5))
        env.close()
        assert out["joint_angle"].abs().max() < 1e-3
    finally:
        del ACTION_MODES["frozen_test"]


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"action_mode": "residual", "residual_limit": 2.0}, "residual_limit=2.0"),
        ({"action_mode": "residual", "residual_limit": 0.0}, "residual_limit=0.0"),
        ({"parameter_smoothing_s": 0}, r"parameter_smoothing_s=0 .*\(0.0, 10000.0\]"),
        ({"action_mode": "wiggle"}, "smooth_serpenoid, residual"),
    ],
)
def test_bad_mode_settings_are_refused_by_name(kwargs, match):
    with pytest.raises(ValueError, match=match):
        SnakeConfig(**kwargs)


def test_the_actor_starts_at_the_configured_scale():
    actor, _ = make_models(SnakeConfig(num_joints=5, action_mode="residual"), init_scale=0.1)
    td = actor(SnakeEnv(num_joints=5, action_mode="residual", seed=0).reset())
    torch.testing.assert_close(td["scale"], torch.full((5,), 0.1))


@pytest.mark.slow
def test_a_residual_policy_replays_from_its_checkpoint(tmp_path):
    run = tmp_path / "run"
    proc = run_in_process(  # one worker, in this process: neither is the subject
        "ppo_snake.py",
        "env.preset=energy_residual",
        "env.num_workers=1",
        "env.overrides.num_joints=5",
        "env.overrides.max_episode_steps=30",
        "env.num_envs=4",
        "collector.frames_per_batch=128",
        "collector.total_frames=128",
        "loss.epochs=1",
        "loss.mini_batch_size=64",
        "model.init_scale=0.1",
        "objective.name=speed_constrained",
        "logger.progress_bar=false",
        f"logger.run_dir={run}",
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    from snake_trl import load_env, load_policy
    from snake_trl.sim.starts import perturbed_start

    assert load_checkpoint(run / "last.pt")["config"]["model"]["init_scale"] == 0.1
    env = load_env(run / "last.pt", reset_noise=0.05, seed=3)
    td = env.rollout(30, load_policy(run / "last.pt"))
    np.testing.assert_allclose(td[0]["joint_angle"].numpy(), perturbed_start(5, 0.05, 3), atol=1e-6)
    assert set(td["next"].keys()) >= {"joint_abs_power", "progress_m", "terminated"}
    assert env.action_mode == "residual" and td["action"].abs().max() <= 0.1


def test_action_smoothing_measures_filtered_noise_below_the_jerky_one(tmp_path):
    out = tmp_path / "smoothing.csv"
    run_script(
        "experiments/action_smoothing.py",
        *("--mode", "residual", "--noise", "0.05", "--taus", "1.0"),
        *("--snakes", "1", "--steps", "60", "--out", str(out)),
    )
    rows = list(csv.DictReader(out.open()))
    assert [(r["smoothing_s"], r["noise_rad"]) for r in rows] == [
        ("0.0", "0.0"),
        ("0.0", "0.05"),
        ("1.0", "0.05"),
    ]
    gait, jerky, smooth = (float(r["mean_abs_power_w"]) for r in rows)
    assert jerky > smooth > gait


def test_action_smoothing_refuses_a_negative_noise_by_name(tmp_path):
    proc = run_in_process(
        "experiments/action_smoothing.py", "--noise", "-0.1", "--out", str(tmp_path / "x.csv")
    )
    assert proc.returncode == 2 and "--noise -0.1" in proc.stderr and "noise >= 0" in proc.stderr


def test_clocked_joints_observes_a_clock_and_plays_the_action_as_the_targets():
    cfg = SnakeConfig(num_joints=5, action_mode="clocked_joints", **GAIT)
    actions = np.full((2, 5), 0.2)
    clocked = step_batch("clocked_joints", actions, steps=3)
    phase = GAIT["omega"] * cfg.control_dt * np.arange(1, 4)
    np.testing.assert_allclose(
        clocked["observation"][:, 0, 9:], np.stack([np.sin(phase), np.cos(phase)], 1)
    )
    plain = step_batch("joints", actions, steps=3)
    np.testing.assert_array_equal(clocked["observation"][..., :9], plain["observation"])

"""`SnakeEnv(num_envs=N)`: specs, partial resets, and every snake bit-identical to a solo one."""

import numpy as np
import pytest
import torch
from torchrl.envs import TransformedEnv
from torchrl.envs.utils import check_env_specs

from snake_trl import SnakeEnv

KEYS = ("observation", "reward", "joint_power", "joint_abs_power", "joint_angle", "done")


@pytest.mark.parametrize("num_envs", [1, 4, 8])
def test_batched_specs_pass_torchrls_check(make_env, num_envs):
    env = make_env(5, seed=0, num_envs=num_envs)
    assert env.batch_size == torch.Size([num_envs])
    assert env.action_spec.shape == (num_envs, 1)
    assert env.full_observation_spec["joint_power"].shape == (num_envs, 5)
    check_env_specs(env)
    td = env.rollout(5)
    assert td.batch_size == torch.Size([num_envs, 5])


def test_the_default_env_stays_unbatched(make_env):
    env = make_env(5, seed=0)
    assert env.batch_size == torch.Size([]) and env.action_spec.shape == (1,)


def actions_for(env, steps, seed):
    gen = torch.Generator().manual_seed(seed)
    low, high = env.action_spec.space.low, env.action_spec.space.high
    return [low + (high - low) * torch.rand(low.shape, generator=gen) for _ in range(steps)]


def test_every_snake_is_a_solo_snake_bit_for_bit_across_partial_resets(make_env):
    """Snake k of SnakeEnv(num_envs=4, seed=s) against SnakeEnv(seed=snake_seed(s, k)), each
    snake acting differently; snakes 1 and 3 are reset alone at step 10."""
    kwargs = {"num_joints": 6, "action_mode": "serpenoid", "reset_noise": 0.05}
    batched = make_env(**kwargs, seed=11, num_envs=4)
    actions = actions_for(batched, 25, seed=0)
    reset_at, resets = 10, torch.tensor([False, True, False, True])
    td, steps = batched.reset(), []
    for t, action in enumerate(actions):
        if t == reset_at:
            td = batched.reset(td.set("_reset", resets.unsqueeze(-1)))
        td["action"] = action
        td = batched.step(td)
        steps.append(td["next"].clone())
        td = td["next"]
    batched_steps = torch.stack(steps, dim=1)  # (snakes, time)
    for k in range(4):
        solo = make_env(**kwargs, seed=SnakeEnv.snake_seed(11, k))
        td, steps = solo.reset(), []
        for t, action in enumerate(actions):
            if t == reset_at and resets[k]:
                td = solo.reset()
            td["action"] = action[k]
            td = solo.step(td)
            steps.append(td["next"].clone())
            td = td["next"]
        solo_steps = torch.stack(steps)
        for key in KEYS:
            assert torch.equal(batched_steps[k][key], solo_steps[key]), (k, key)
    # the reset ones restarted: time ran from 0 again, the others' did not
    assert batched_steps[1, reset_at]["sim_time_s"].item() == pytest.approx(1 / 30)
    assert batched_steps[0, reset_at]["sim_time_s"].item() == pytest.approx(11 / 30)


def test_a_batched_rollout_is_the_same_for_the_same_seed(make_env):
    def rollout(seed):
        env = make_env(5, seed=seed, num_envs=3, reset_noise=0.05, max_episode_steps=12)
        gen = torch.Generator().manual_seed(1)
        low, high = env.action_spec.space.low, env.action_spec.space.high

        def policy(td):
            return td.set("action", low + (high - low) * torch.rand(low.shape, generator=gen))

        return env.rollout(30, policy, break_when_any_done=False)

    a, b, c = rollout(4), rollout(4), rollout(5)
    for key in KEYS:
        assert torch.equal(a["next", key], b["next", key]), key
    assert a["next", "done"].sum() == 6, "each snake reset twice on its time limit"
    assert not torch.equal(a["next", "observation"], c["next", "observation"])


def test_snakes_of_one_batch_start_apart(make_env):
    env = make_env(5, seed=0, num_envs=3, reset_noise=0.05)
    angles = env.reset()["joint_angle"]
    assert not torch.equal(angles[0], angles[1]) and not torch.equal(angles[1], angles[2])


def test_bad_batched_input(make_env):
    with pytest.raises(
        ValueError, match=r"num_envs=0 is out of range; accepted: None or an integer"
    ):
        SnakeEnv(5, num_envs=0)
    env = make_env(5, seed=0, num_envs=2)
    td = env.reset()
    td["action"] = torch.zeros(2, 3)
    with pytest.raises(ValueError, match=r"shape \(2, 3\) is not accepted; accepted: \(2, 1\)"):
        env.step(td)
    with pytest.raises(ValueError, match="snake=2 is out of range"):
        env.render(2)
    assert env.render(1).shape == (240, 320, 3)
    with pytest.raises(ValueError, match="snake='1' is out of range"):
        env.render("1")


def test_a_batched_env_renders_every_snake_for_torchrl_video(make_env, tmp_path):
    from torchrl.record import PixelRenderTransform, VideoRecorder
    from torchrl.record.loggers import CSVLogger

    env = make_env(5, seed=0, num_envs=2, render_size=(64, 48))
    env.reset()
    frames = env.render()
    assert frames.shape == (2, 48, 64, 3)
    np.testing.assert_array_equal(frames[1], env.render(1))
    logger = CSVLogger("video", log_dir=str(tmp_path), video_format="pt")
    video = TransformedEnv(env, PixelRenderTransform())
    video.append_transform(VideoRecorder(logger, tag="snakes", in_keys=["pixels"]))
    td = video.rollout(3)
    assert td["pixels"].shape == (2, 3, 48, 64, 3)
    video.transform[-1].dump()
    assert list(tmp_path.rglob("*.pt"))


def test_an_empty_reset_mask_resets_nothing(make_env):
    env = make_env(5, seed=0, num_envs=3)
    td = env.reset()
    td["action"] = torch.full((3, 1), 1.0)
    td = env.step(td)["next"]
    again = env.reset(td.clone().set("_reset", torch.zeros(3, 1, dtype=torch.bool)))
    assert torch.equal(again["observation"], td["observation"])
    assert (again["sim_time_s"] > 0).all(), "no snake went back to its start"


@pytest.mark.parametrize(
    ("num_envs", "mask"),
    [
        (2, torch.ones(2, 2, dtype=torch.bool)),
        (2, torch.ones(2, 1)),
        (None, torch.ones(2, dtype=torch.bool)),
    ],
)
def test_a_reset_mask_of_the_wrong_shape_or_dtype_is_named(make_env, num_envs, mask):
    env = make_env(5, seed=0, num_envs=num_envs)
    env.reset()
    td = env.reset().set("_reset", mask)
    with pytest.raises(
        ValueError, match=r"_reset mask of shape .* is not accepted; accepted: a torch.bool"
    ):
        env.reset(td)


def test_an_unbatched_reset_with_a_false_mask_does_not_reset(make_env):
    env = make_env(5, seed=0)
    td = env.reset()
    td["action"] = torch.full((1,), 1.5)
    moved = env.step(td)["next"]
    kept = env.reset(moved.clone().set("_reset", torch.zeros(1, dtype=torch.bool)))
    torch.testing.assert_close(kept["observation"], moved["observation"])
    fresh = env.reset(moved.clone().set("_reset", torch.ones(1, dtype=torch.bool)))
    assert not torch.equal(fresh["observation"], moved["observation"])

import json
import math
from functools import partial

import numpy as np
import pytest
import torch
from conftest import play, random_actions
from torchrl.envs import ParallelEnv
from torchrl.envs.utils import check_env_specs
from trajectory_pin import CASES, PIN, rollout_digest

from snake_trl import SnakeEnv, evaluate, load_preset, preset_names, serpenoid_policy
from snake_trl.sim.env import REWARD_TERMS


@pytest.mark.parametrize("num_joints", [5, 10, 17])
@pytest.mark.parametrize("action_mode", ["omega", "serpenoid", "joints"])
def test_check_env_specs(make_env, action_mode, num_joints):
    env = make_env(num_joints, action_mode, seed=0)
    check_env_specs(env, seed=0)
    rollout = env.rollout(5)
    assert rollout.shape == (5,)
    assert rollout["observation"].shape == (5, 9)
    assert rollout["next", "joint_power"].shape == (5, num_joints)
    expected_action = {"omega": 1, "serpenoid": 3, "joints": num_joints}[action_mode]
    assert rollout["action"].shape == (5, expected_action)


def test_joint_state_option_extends_observation(make_env):
    env = make_env(5, include_joint_state=True, seed=0)
    check_env_specs(env, seed=0)
    td = env.rollout(3)
    assert td["observation"].shape == (3, 9 + 2 * 5)
    # The appended angles are the joints' real angles: they move once the motors act.
    assert td["next", "observation"][-1, 9:14].abs().sum() > 0


def test_reset_pose_and_target(make_env):
    env = make_env(17, seed=0)
    obs = env.reset()["observation"]
    # head at the origin, yaw 0; 18 spheres 0.51 m apart put the centroid 17 * 0.51 / 2 behind
    torch.testing.assert_close(obs[:4], torch.tensor([0.0, 0.0, 0.0, 1.0]))
    assert obs[5].item() == pytest.approx(17 * 0.51 / 2, abs=1e-4)
    assert env.reset()["distance_to_target_m"].item() == pytest.approx(10.0)


def test_same_seed_same_rollout_and_different_seed_differs(make_env):
    kwargs = {"num_joints": 10, "action_mode": "joints", "reset_noise": 0.2}
    a, b, c = (make_env(**kwargs, seed=s) for s in (3, 3, 4))
    actions = random_actions(a, 30)
    ra, rb, rc = play(a, actions), play(b, actions), play(c, actions)
    assert (ra == rb).all(), "same seed and actions must give a bit-identical rollout"
    assert not torch.equal(ra["observation"], rc["observation"])
    # a second episode of the same env replays the first exactly when the seed is reset
    a.set_seed(3)
    assert (play(a, actions) == ra).all()


@pytest.mark.slow
def test_parallel_env_matches_serial(make_env):
    def make(seed):
        return partial(SnakeEnv, 5, "joints", seed=seed, reset_noise=0.1)

    penv = ParallelEnv(2, [make(0), make(1)])
    try:
        actions = random_actions(make_env(5, "joints"), 8)
        td = penv.reset()
        outs = []
        for action in actions:
            td["action"] = action.expand(2, -1)
            td = penv.step(td)
            outs.append(td["next"].clone())
            td = td["next"]
        parallel = torch.stack(outs, dim=1)
    finally:
        penv.close()
    for worker, seed in enumerate((0, 1)):
        serial = play(make_env(5, "joints", seed=seed, reset_noise=0.1), actions)
        torch.testing.assert_close(
            parallel[worker]["observation"], serial["observation"], rtol=0, atol=0
        )
    assert not torch.equal(parallel[0]["observation"], parallel[1]["observation"])


def test_centroid_velocity_is_displacement_over_dt(make_env):
    env = make_env(10, seed=0)
    td = env.rollout(300, serpenoid_policy(env))
    displacement = td["next", "centroid_position"] - td["centroid_position"]
    torch.testing.assert_close(
        td["next", "centroid_velocity"], displacement / env.control_dt, rtol=1e-4, atol=1e-4
    )
    forward = -td["next", "centroid_velocity"][:, 1]
    torch.testing.assert_close(td["next", "observation"][:, 8], forward)
    assert forward.mean() > 0.1, "the serpenoid must crawl forward (-y)"
    # the centroid is the mean of the spheres: it lies behind the head
    assert (td["next", "centroid_position"][:, 1] > td["next", "head_position"][:, 1]).all()


def test_progress_is_change_in_distance(make_env):
    env = make_env(10, seed=0)
    td = env.rollout(30, serpenoid_policy(env))
    change = td["distance_to_target_m"] - td["next", "distance_to_target_m"]
    torch.testing.assert_close(td["next", "progress_m"], change, rtol=0, atol=1e-5)
    head_y = td["next", "head_position"][:, 1]
    torch.testing.assert_close(td["next", "distance_to_target_m"][:, 0], 10.0 + head_y)


def test_reward_terms_sum_to_reward(make_env):
    env = make_env(5, "joints", seed=0)
    rollout = play(env, random_actions(env, 40))
    terms = rollout["reward_terms"]
    total = sum(terms[k] for k in REWARD_TERMS)
    assert torch.equal(total, rollout["reward"])
    torch.testing.assert_close(terms["progress"], rollout["progress_m"].clamp(min=0))
    torch.testing.assert_close(terms["velocity"][:, 0], rollout["observation"][:, 8])
    assert (terms["time"] == -1).all() and (terms["goal"] == 0).all()
    assert (terms["energy"] == 0).all(), "energy_weight defaults to 0, the paper's reward"


def test_energy_penalty_is_weighted_absolute_work(make_env):
    env = make_env(5, "joints", seed=0, energy_weight=0.5)
    rollout = play(env, random_actions(env, 20))
    work = rollout["joint_abs_power"].sum(-1, keepdim=True) * env.control_dt
    torch.testing.assert_close(rollout["reward_terms", "energy"], -0.5 * work)
    assert (rollout["reward_terms", "energy"] < 0).any()


def test_reward_weights_from_a_preset_scale_their_terms_and_still_add_up(make_env):
    from snake_trl import load_preset

    assert load_preset("paper")["reward_weights"] == dict.fromkeys(REWARD_TERMS[:4], 1.0)
    plain = play(make_env(5, "joints", seed=0), random_actions(make_env(5, "joints"), 20))
    weights = {"progress": 2.0, "velocity": 0.0, "time": 0.5}
    env = make_env(5, "joints", seed=0, reward_weights=weights)
    rollout = play(env, random_actions(env, 20))
    terms = rollout["reward_terms"]
    assert torch.equal(sum(terms[k] for k in REWARD_TERMS), rollout["reward"])
    torch.testing.assert_close(terms["progress"], 2 * plain["reward_terms", "progress"])
    assert (terms["velocity"] == 0).all() and (terms["time"] == -0.5).all()
    with pytest.raises(ValueError, match=r"reward_weights=\{'speed': 1\}.*progress, velocity"):
        make_env(5, reward_weights={"speed": 1})
    with pytest.raises(ValueError, match="reward_weights.time=nan"):
        make_env(5, reward_weights={"time": float("nan")})


def test_goal_step_rewards_100_and_terminates(make_env):
    env = make_env(10, seed=0, target_distance=0.5)
    td = env.rollout(600, serpenoid_policy(env), break_when_any_done=True)
    last = td["next"][-1]
    assert last["terminated"].item() and last["done"].item() and not last["truncated"].item()
    assert last["reward"].item() == 100.0
    assert last["distance_to_target_m"].item() <= 0.0
    assert not td["next", "terminated"][:-1].any()


def test_goal_radius_mode_needs_the_point(make_env):
    env = make_env(10, seed=0, target_distance=2.0, goal_radius=1.5, max_episode_steps=600)
    td = env.rollout(600, serpenoid_policy(env), break_when_any_done=True)
    target = torch.tensor([0.0, -2.0])
    distance = torch.linalg.norm(target - td["next", "head_position"], dim=-1, keepdim=True)
    torch.testing.assert_close(td["next", "distance_to_target_m"], distance)
    assert td["next", "terminated"][-1].item()
    assert distance[-1].item() <= 1.5 and (distance[:-1] > 1.5).all()


def test_truncated_at_time_limit(make_env):
    env = make_env(5, seed=0, max_episode_steps=7)
    td = env.rollout(20, break_when_any_done=True)
    assert td.shape == (7,)
    assert td["next", "truncated"][-1].item() and not td["next", "terminated"][-1].item()
    assert td["next", "done"][-1].item() and not td["next", "done"][:-1].any()
    assert td["next", "sim_time_s"][-1].item() == pytest.approx(7 / 30)


def test_power_is_read_every_substep(make_env):
    env = make_env(5, "joints", seed=0)
    rollout = play(env, random_actions(env, 20))
    power, abs_power = rollout["joint_power"], rollout["joint_abs_power"]
    assert (abs_power >= power.abs() - 1e-6).all(), "|mean p| <= mean |p| over the substeps"
    assert (abs_power > power.abs() + 1e-4).any(), "sign changes within a step must show"
    assert abs_power.sum() > 0


def test_out_of_range_action_is_clipped(make_env):
    high, low = make_env(5, "serpenoid", seed=0), make_env(5, "serpenoid", seed=0)
    bound = high.action_spec.space.high
    clipped = play(high, [bound + 5.0] * 10)
    exact = play(low, [bound.clone()] * 10)
    assert (clipped == exact).all()


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), -float("inf")])
def test_non_finite_action_raises(make_env, bad):
    env = make_env(5, seed=0)
    td = env.reset()
    td["action"] = torch.tensor([bad])
    with pytest.raises(ValueError, match="not finite"):
        env.step(td)


def test_wrong_action_shape_and_dtype_raise(make_env):
    env = make_env(5, "joints", seed=0)
    td = env.reset()
    td["action"] = torch.zeros(4)
    with pytest.raises(ValueError, match=r"shape \(4,\).*\(5,\)"):
        env.step(td)
    td["action"] = torch.zeros(5, dtype=torch.int64)
    with pytest.raises(TypeError, match="int64"):
        env.step(td)
    for value in ("go", None):  # kept by tensordict as NonTensorData
        td["action"] = value
        with pytest.raises(TypeError, match=rf"action {value!r} is not a tensor; accepted"):
            env.step(td)
    del td["action"]
    with pytest.raises(ValueError, match=r"no 'action' in the TensorDict \(\[.*'observation'"):
        env.step(td)


@pytest.mark.parametrize("num_joints", [0, 1, -3, 10000, 2.5, "ten", None, True])
def test_bad_num_joints(num_joints):
    with pytest.raises(ValueError, match=r"num_joints=.*accepted: an integer in \[2, 64\]"):
        SnakeEnv(num_joints)


@pytest.mark.parametrize(
    ("kwargs", "pattern"),
    [
        ({"motor_force": 0.0}, r"motor_force=0.0 .*\(0.0, inf\)"),
        ({"motor_force": -1}, r"motor_force=-1 "),
        ({"action_mode": "torque"}, r"action_mode='torque' .*omega, serpenoid, joints"),
        ({"reset_noise": -0.1}, r"reset_noise=-0.1 .*\[0.0, 1.0\]"),
        ({"omega_range": (2.0, 1.0)}, r"omega_range=\(2.0, 1.0\).*low < high"),
        ({"amplitude": 3.0}, r"amplitude=3.0 .*\[0.0, 1.0\]"),
        ({"goal_radius": 0}, r"goal_radius=0 "),
        ({"anisotropic_friction": (float("nan"), 0.01, 0.01)}, r"anisotropic_friction=\(nan"),
        ({"anisotropic_friction": (-1, -1, -1)}, r"\(-1, -1, -1\) is out of range"),
        ({"anisotropic_friction": (0, 0, 0)}, r"3 finite numbers >= 0, not all 0"),
        ({"anisotropic_friction": (1,)}, r"\(1,\) is not accepted; accepted: 3 finite"),
        ({"include_joint_state": "no"}, r"include_joint_state='no' .*true or false"),
        ({"include_joint_state": 1}, r"include_joint_state=1 "),
        ({"render_size": (-5, 10)}, r"render_size=\(-5, 10\) .*\[1, 4096\]"),
        ({"render_size": (0, 0)}, r"render_size=\(0, 0\) "),
        ({"render_size": (320.5, 240)}, r"render_size=\(320.5, 240\) "),
        ({"goal_reward": float("inf")}, r"goal_reward=inf "),
        ({"seed": 2**70}, r"seed=1180591620717411303424 .*\[0, 2\*\*64\)"),
        ({"seed": "abc"}, r"seed='abc' is out of range"),
        ({"seed": -1}, r"seed=-1 "),
        ({"solver_iterations": 0}, r"solver_iterations=0 .*\[1, 1000\]"),
        ({"reset_noise": 10}, r"reset_noise=10 is out of range; accepted: .*\[0.0, 1.0\]"),
    ],
)
def test_bad_constructor_arguments(kwargs, pattern):
    with pytest.raises(ValueError, match=pattern):
        SnakeEnv(5, **kwargs)


def test_an_unknown_keyword_names_itself_and_the_fields(tmp_path):
    """Wherever a body's settings enter (SnakeEnv, the Gymnasium id, a config), a keyword that
    is no field is a `ValueError` naming it and what is accepted, not Python's bare TypeError."""
    import gymnasium as gym

    import snake_trl

    for make in (
        lambda: SnakeEnv(5, flux=3),
        lambda: gym.make(snake_trl.GYM_ID, zap=0),
        lambda: snake_trl.SnakeConfig(warp=1),
    ):
        with pytest.raises(ValueError, match=r": \w+=\d is not a SnakeConfig field; accepted: act"):
            make()
        with pytest.raises(TypeError):  # as Python's own: wrappers retry without a keyword
            make()


def test_a_call_before_reset_or_after_close_says_what_to_do(make_env):
    env = make_env(5, seed=0)
    with pytest.raises(RuntimeError, match=r"step\(\) before reset\(\); call reset\(\) first"):
        env.rand_step()
    with pytest.raises(RuntimeError, match=r"render\(\) before reset\(\)"):
        env.render()
    env.reset()
    assert env.render().shape == (240, 320, 3)
    env.close()
    for call in (env.reset, env.rand_step, lambda: env.rollout(3), env.render):
        with pytest.raises(RuntimeError, match=r"on a closed env; build a new env"):
            call()


def test_an_acceleration_no_friction_can_give_is_a_physics_fault(make_env):
    """With a motor 1e5 times the paper's, the solver flings the body: flagged, not rewarded."""
    env = make_env(17, action_mode="joints", motor_force=1e6, seed=0)
    gen = torch.Generator().manual_seed(0)
    td = env.reset()
    for _ in range(300):
        td["action"] = 2 * torch.rand(17, generator=gen) - 1
        td = env.step(td)["next"]
        if td["physics_fault"].item():
            break
    assert td["physics_fault"].item() and td["reward"].item() == 0.0
    # the paper's motors, same actions: no fault, and the centroid stays far below mu g
    env = make_env(17, action_mode="joints", seed=0)
    gen = torch.Generator().manual_seed(0)
    td = env.reset()
    for _ in range(300):
        td["action"] = 2 * torch.rand(17, generator=gen) - 1
        td = env.step(td)["next"]
        assert not td["physics_fault"].item()


def test_defaults_are_the_paper_preset(make_env):
    assert make_env().config == SnakeEnv.from_preset("paper").config


def test_presets():
    assert {"paper", "paper_serpenoid", "paper_joints", "energy_residual"} <= set(preset_names())
    paper = load_preset("paper")
    assert paper["num_joints"] == 17 and paper["action_mode"] == "omega"
    assert load_preset("paper_joints") == {**paper, "action_mode": "joints"}
    env = SnakeEnv.from_preset("paper", seed=0, num_joints=10, motor_force=5.0)
    try:
        assert (env.num_joints, env.config.motor_force, env.preset) == (10, 5.0, "paper")
    finally:
        env.close()
    with pytest.raises(ValueError, match=r"preset 'nope' is not known; accepted: .*paper"):
        SnakeEnv.from_preset("nope")


def test_preset_file_with_unknown_key(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text('base = "paper"\nnum_joins = 4\n')
    with pytest.raises(ValueError, match=r"unknown keys \['num_joins'\]"):
        load_preset(str(path))
    path.write_text('base = "paper"\nnum_joints = 6\n')
    assert load_preset(str(path))["num_joints"] == 6


def test_a_preset_whose_base_leads_back_to_itself_is_named(tmp_path):
    a, b = tmp_path / "a.toml", tmp_path / "b.toml"
    a.write_text(f'base = "{b}"\nnum_joints = 6\n')
    b.write_text(f'base = "{a}"\n')
    with pytest.raises(ValueError, match="has a base that leads back to itself .* -> "):
        load_preset(str(a))
    a.write_text(f'base = "{a}"\n')
    with pytest.raises(ValueError, match="leads back to itself"):
        load_preset(str(a))
    for base in ("0", "false", '""'):  # no base is "no base" only where none is written
        a.write_text(f"base = {base}\nnum_joints = 6\n")
        with pytest.raises(ValueError, match=r"a.toml': base = .* is not (a preset|known)"):
            load_preset(str(a))


def test_a_base_path_in_a_preset_file_is_read_from_that_file_s_folder(tmp_path, monkeypatch):
    folder = tmp_path / "presets"
    folder.mkdir()
    (folder / "a.toml").write_text('base = "b.toml"\nnum_joints = 6\n')
    (folder / "b.toml").write_text('base = "paper"\nnum_joints = 7\nomega = 0.5\n')
    monkeypatch.chdir(tmp_path)  # not the presets' folder: a cwd-relative base is not found
    assert load_preset("presets/a.toml") == {**load_preset("paper"), "num_joints": 6, "omega": 0.5}
    (folder / "b.toml").write_text('base = "paper"\ndescription = 5\n')
    with pytest.raises(ValueError, match="description is not text; accepted: a TOML string"):
        load_preset("presets/a.toml")
    (folder / "b.toml").write_text('base = "c.toml"\n')
    with pytest.raises(ValueError, match=r"preset file '.*presets/c.toml' does not exist"):
        load_preset("presets/a.toml")


def test_numpy_switches_are_switches_and_a_link_gap_is_bounded():
    import numpy as np

    from snake_trl import SnakeConfig

    assert SnakeConfig(include_joint_state=np.True_).include_joint_state is True
    with pytest.raises(
        ValueError, match=r"link_gap=5.0 is out of range; accepted: .* \[0.0, 1.0\]"
    ):
        SnakeConfig(link_gap=5.0)


def test_render_follows_the_body(make_env):
    env = make_env(5, seed=0, render_size=(64, 48))
    env.reset()
    frame = env.render()
    assert frame.shape == (48, 64, 3) and frame.dtype == np.uint8
    assert frame.std() > 5, "the frame shows a scene, not a blank"


def test_envs_in_one_process_share_no_state(make_env):
    a, b = make_env(5, seed=0), make_env(5, seed=0)
    assert a.batch.bodies[0].cid != b.batch.bodies[0].cid
    ra = a.rollout(10, serpenoid_policy(a))
    b.rollout(3, serpenoid_policy(b, omega=2.0))  # b diverges first
    rb = b.rollout(10, serpenoid_policy(b))
    assert (ra["next", "observation"] == rb["next", "observation"]).all()


@pytest.mark.slow
def test_hand_tuned_serpenoid_reaches_target_within_time_limit():
    env = SnakeEnv.from_preset("paper", seed=0)
    try:
        (metrics,) = evaluate(env, serpenoid_policy(env))
    finally:
        env.close()
    assert metrics["reached"]
    assert metrics["time_to_target_s"] < env.max_episode_steps * env.control_dt
    assert metrics["speed_mps"] == pytest.approx(10.0 / metrics["time_to_target_s"], rel=0.01)
    assert math.isfinite(metrics["cost_of_transport"]) and metrics["cost_of_transport"] > 0
    # close to the paper's equation controller, 33 s, on the mean over perturbed starts (the
    # one straight start takes 28 s: one episode of a chaotic contact is not the gait's time)
    from snake_trl.studies.scores import serpenoid_starts

    cfg = env.config
    episodes = serpenoid_starts(cfg, cfg.amplitude, cfg.omega, cfg.phase_offset, range(4))
    assert all(e["reached"] for e in episodes)
    assert abs(np.mean([e["time_to_target_s"] for e in episodes]) - 33.0) < 2.0


def test_unseeded_env_leaves_the_global_rng_alone(make_env):
    torch.manual_seed(123)
    expected = torch.rand(3)
    torch.manual_seed(123)
    env = make_env(5, seed=0)
    env.set_seed(None)
    assert torch.equal(torch.rand(3), expected)


@pytest.mark.parametrize("case", list(CASES))
def test_trajectory_pin(case):
    """The hot path reproduces the pinned rollouts bit for bit (see tests/trajectory_pin.py)."""
    pinned = json.loads(PIN.read_text())[case]
    now = rollout_digest(CASES[case])
    assert now["final_observation"] == pinned["final_observation"]
    assert now["return"] == pinned["return"] and now["abs_energy_j"] == pinned["abs_energy_j"]
    assert now["sha256"] == pinned["sha256"]


def kinetic_energy(client, body, links, mass, radius) -> float:
    """Translational plus rotational kinetic energy of a multibody of equal solid spheres."""
    inertia = 0.4 * mass * radius**2  # a solid sphere, as PyBullet computes it
    velocities = [client.getBaseVelocity(body)] + [
        (s[6], s[7]) for s in client.getLinkStates(body, links, computeLinkVelocity=1)
    ]
    return sum(0.5 * mass * np.dot(v, v) + 0.5 * inertia * np.dot(w, w) for v, w in velocities)


def float_free(client, body, links):
    """No gravity, no ground, no damping: nothing but the motors changes the energy."""
    client.setGravity(0, 0, 0)
    for link in [-1, *links]:
        client.changeDynamics(body, link, linearDamping=0.0, angularDamping=0.0)


def test_metered_work_equals_the_kinetic_energy_of_two_free_bodies():
    """The known answer for the power metering (`substep_power`): two spheres on one motor,
    contact-free. The midpoint velocity balances motor work and kinetic energy to 1e-6; the
    end-of-substep velocity overstates the work by over 5%."""
    import pybullet
    from pybullet_utils.bullet_client import BulletClient

    from snake_trl.sim.body import substep_power

    c = BulletClient(pybullet.DIRECT)
    try:
        c.setPhysicsEngineParameter(fixedTimeStep=1 / 240, numSubSteps=0)
        shape = c.createCollisionShape(pybullet.GEOM_SPHERE, radius=0.25)
        body = c.createMultiBody(
            1.0, shape, -1, [0, 0, 0.25], [0, 0, 0, 1], linkMasses=[1.0],
            linkCollisionShapeIndices=[shape], linkVisualShapeIndices=[-1],
            linkPositions=[[0, 0.51, 0]], linkOrientations=[[0, 0, 0, 1]],
            linkInertialFramePositions=[[0, 0, 0]], linkInertialFrameOrientations=[[0, 0, 0, 1]],
            linkParentIndices=[0], linkJointTypes=[pybullet.JOINT_REVOLUTE],
            linkJointAxis=[[0, 0, 1]],
        )  # fmt: skip
        float_free(c, body, [0])
        v0, midpoint, end = np.zeros(1), 0.0, 0.0
        for k in range(240):
            target = 0.8 * math.sin(2 * math.pi * k / 240)
            c.setJointMotorControlArray(
                body, [0], pybullet.POSITION_CONTROL, targetPositions=[target], forces=[10.0]
            )
            c.stepSimulation()
            ((_, v, _, tau),) = c.getJointStates(body, [0])
            midpoint += substep_power(np.array([[tau]]), v0, np.array([[v]])).sum() / 240
            end += tau * v / 240
            v0 = np.array([v])
        energy = kinetic_energy(c, body, [0], 1.0, 0.25)
    finally:
        c.disconnect()
    assert energy > 0.1
    assert midpoint == pytest.approx(energy, rel=1e-5)
    assert end > 1.05 * energy


def test_a_floating_snakes_metered_work_is_its_kinetic_energy():
    """The same balance through `SnakeCore.step`'s ``joint_power``, on the 17-joint body lifted
    off the ground (a chain's explicit integration leaves a residual well under 1%)."""
    from snake_trl.sim.config import SnakeConfig
    from snake_trl.sim.single import SnakeCore

    core = SnakeCore(SnakeConfig(action_mode="serpenoid"))
    try:
        core.reset()
        core.client.removeBody(0)  # the ground plane
        float_free(core.client, core.body, core.joint_ids)
        work = 0.0
        for _ in range(30):
            out = core.step(np.array([0.6, 2.0, 0.8]))
            assert not out["physics_fault"]
            work += out["joint_power"].sum() * core.config.control_dt
        energy = kinetic_energy(core.client, core.body, core.joint_ids, 1.0, 0.25)
    finally:
        core.close()
    assert energy > 1.0
    assert work == pytest.approx(energy, rel=0.01)


def test_fewer_solver_iterations_are_another_trajectory(make_env):
    """``solver_iterations`` reaches PyBullet: 50 (its default) is the pinned physics, 20 is not."""
    from conftest import play, random_actions

    paper, fast = make_env(5, seed=0), make_env(5, seed=0, solver_iterations=20)
    actions = random_actions(paper, 30)
    a, b = play(paper, actions), play(fast, actions)
    assert not torch.equal(a["observation"], b["observation"])
    explicit = make_env(5, seed=0, solver_iterations=50)
    assert torch.equal(play(explicit, actions)["observation"], a["observation"])


def test_the_step_key_table_makes_the_specs_the_gym_info_and_the_docstring(make_env):
    from snake_trl.sim.gym_env import SnakeGymEnv
    from snake_trl.sim.keys import STEP_KEYS

    env = make_env(num_joints=5, num_envs=2, seed=0, include_joint_state=True)
    gym_env = SnakeGymEnv(num_joints=5, include_joint_state=True)
    _, info = gym_env.reset(seed=0)
    *_, info = gym_env.step(gym_env.action_space.sample())
    gym_env.close()
    td = env.rand_step(env.reset())["next"]
    for key in STEP_KEYS:
        size = {"joints": 5, "observation": 9 + 10}.get(key.width, key.width)
        assert env.observation_spec[key.name].shape == (2, size), key.name
        assert td[key.name].shape == (2, size), key.name
        assert key.name == "observation" or np.shape(info[key.name]) in {(size,), ()}, key.name
        assert f"``{key.name}``" in SnakeEnv.__doc__, key.name


def test_a_device_that_holds_no_values_a_closed_env_s_seed_and_a_bad_snake_seed_are_one_line():
    from snake_trl.errors import ConfigError

    with pytest.raises(ConfigError, match=r"device='meta' is not usable here; accepted"):
        SnakeEnv(num_joints=5, device="meta")
    env = SnakeEnv(num_joints=5, seed=0)
    env.close()
    with pytest.raises(RuntimeError, match=r"set_seed\(\) on a closed env"):
        env.set_seed(3)
    with pytest.raises(ValueError, match=r"snake_seed seed=-1 is out of range; accepted"):
        SnakeEnv.snake_seed(-1, 0)
    with pytest.raises(ValueError, match=r"snake_seed index=1.5 is out of range"):
        SnakeEnv.snake_seed(0, 1.5)
    assert SnakeEnv.snake_seed(0, 1) == SnakeEnv.snake_seed(0, 1) != SnakeEnv.snake_seed(0, 2)


@pytest.mark.parametrize("steps", [0, -3, 2.5, True])
def test_a_rollout_of_no_steps_is_one_line(steps):
    env = SnakeEnv(5, seed=0)
    try:
        with pytest.raises(ValueError, match=r"max_steps=.* is out of range; accepted: an integer"):
            env.rollout(steps)
        assert env.rollout(2)["next", "reward"].shape[0] == 2
    finally:
        env.close()


def test_a_policy_made_for_another_observation_is_one_error_naming_the_env_s():
    from snake_trl import SnakeConfig, SnakeEnv, evaluate
    from snake_trl.train.models import make_models

    actor, _ = make_models(SnakeConfig(num_joints=5, include_joint_state=True))
    env = SnakeEnv(num_joints=5, max_episode_steps=5)
    try:
        with pytest.raises(ValueError, match=r"does not fit this env's observation of 9 values"):
            evaluate(env, actor)
    finally:
        env.close()


def test_envs_built_in_threads_leave_stdout_where_it_was():
    """PyBullet's banner is silenced by pointing fd 1 at /dev/null around each connect: two
    threads interleaved used to restore /dev/null for good."""
    import os
    import threading

    from snake_trl import SnakeEnv

    before = os.readlink("/proc/self/fd/1") if os.path.exists("/proc/self/fd/1") else None

    def build(seed):
        SnakeEnv(num_joints=5, seed=seed, max_episode_steps=5).close()

    threads = [threading.Thread(target=build, args=(k,)) for k in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    if before is not None:
        assert os.readlink("/proc/self/fd/1") == before


def test_a_repeat_longer_than_the_episode_and_a_callback_that_is_no_function_are_refused():
    from snake_trl import SnakeConfig, SnakeEnv, evaluate, serpenoid_policy

    with pytest.raises(ValueError, match="action_repeat=50 exceeds max_episode_steps=10"):
        SnakeConfig(num_joints=5, action_repeat=50, max_episode_steps=10)
    env = SnakeEnv(num_joints=5, max_episode_steps=5)
    try:
        with pytest.raises(TypeError, match="callback=3 is not callable; accepted: None or f"):
            evaluate(env, serpenoid_policy(env), callback=3)
    finally:
        env.close()

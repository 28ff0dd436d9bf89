import json
import math

import numpy as np
import pytest

from snake_trl import SnakeConfig
from snake_trl.sim.actions import wave_shape
from snake_trl.sim.batch import SnakeBatch
from snake_trl.studies import wave as wave_mod

GAIT = {"amplitude": 0.136, "omega": 0.589, "phase_offset": 0.517}


def targets(steps=3, **kwargs):
    """The joint targets of `steps` zero-correction residual steps of one 5-joint snake."""
    cfg = SnakeConfig(num_joints=5, action_mode="residual", **GAIT, **kwargs)
    batch = SnakeBatch(cfg, 1)
    try:
        batch.reset()
        return np.stack([batch.joint_targets(np.zeros((1, 5)))[0] for _ in range(steps)])
    finally:
        batch.close()


def test_a_flat_shape_is_the_serpenoid():
    envelope, lag = wave_shape(5)
    assert envelope is None
    np.testing.assert_array_equal(lag, np.arange(5))
    np.testing.assert_array_equal(targets(), targets(amplitude_shape=(), phase_shape=(0.0,)))


def test_linear_shapes_grow_the_amplitude_and_the_lag_toward_the_tail():
    envelope, lag = wave_shape(5, (0.5,), (0.5,))
    np.testing.assert_allclose(envelope, [0.5, 0.75, 1.0, 1.25, 1.5])
    gaps = np.diff(lag)
    np.testing.assert_allclose(gaps, 1 + 0.5 * np.array([-0.75, -0.25, 0.25, 0.75]))
    shaped = targets(amplitude_shape=(0.5,), phase_shape=(0.5,))
    psi = GAIT["omega"] * SnakeConfig().control_dt * np.arange(3)[:, None]
    expected = GAIT["amplitude"] * envelope * np.sin(psi - GAIT["phase_offset"] * lag)
    np.testing.assert_allclose(shaped, expected)


@pytest.mark.parametrize("bad", [(math.nan,), (11.0,), "ab", 0.5, (0.1,) * 9])
def test_a_bad_shape_is_named(bad):
    with pytest.raises(ValueError, match="amplitude_shape=.*accepted"):
        SnakeConfig(amplitude_shape=bad)


def test_the_penalty_is_zero_only_at_the_target_speed_with_every_start_reached():
    score = {"speed_mps": 0.36, "reach_rate": 1.0, "cost_of_transport": 0.07}
    assert wave_mod.penalized(score, 0.35) == (0.07, True)
    value, feasible = wave_mod.penalized({**score, "speed_mps": 0.40}, 0.35)
    assert not feasible and value == pytest.approx(0.07 + 0.40 / 0.35 - 1 - 0.03)
    value, feasible = wave_mod.penalized({**score, "reach_rate": 0.8}, 0.35)
    assert not feasible and value == pytest.approx(0.27)


def fake_scorer(calls):
    """A score whose CoT is least at A 0.3, phi 0.6, with speed proportional to omega."""

    def score(config, gait, seeds, reset_noise=0.05):
        calls.append(len(seeds))
        a, phi = gait["amplitude"], gait["phase_offset"]
        shape = gait["amplitude_shape"] + gait["phase_shape"]
        cot = 0.05 + (a - 0.3) ** 2 + (phi - 0.6) ** 2 + 0.1 * sum(v**2 for v in shape)
        return {"speed_mps": 0.5 * gait["omega"], "reach_rate": 1.0, "cost_of_transport": cot}

    return score


@pytest.mark.parametrize("family", ["linear", "quadratic"])
def test_the_search_converges_on_the_optimum_and_a_resume_replays_its_journal(
    tmp_path, monkeypatch, family
):
    calls = []
    monkeypatch.setattr(wave_mod, "score_wave", fake_scorer(calls))
    monkeypatch.setattr(wave_mod, "BUDGET", 100)
    journal = tmp_path / "search.jsonl"
    x0 = [0.2, 0.5] + [0.0] * (len(wave_mod.FAMILIES[family]) - 2)
    args = (SnakeConfig(num_joints=5), 0.35, x0, 1.0, journal)
    first = wave_mod.search_speed(*args, log=lambda line: None)
    assert first["family"] == family and first["converged"]
    assert len(first["runs"]) >= wave_mod.MIN_RUNS and first["evaluations"] >= 100
    assert [r["population"] for r in first["runs"]][:2] == [8, 16]  # IPOP: twice the population
    assert all(any(k in r["stopped"] for k in ("tolx", "tolfun")) for r in first["runs"])
    assert first["gait"]["omega"] == pytest.approx(0.7)  # speed 0.35 = 0.5 omega
    assert first["search"]["cost_of_transport"] < 0.051
    assert 0 <= first["spread"] < 0.01  # the runs agree on the optimum
    assert len(first["gait"]["amplitude_shape"]) == (1 if family == "linear" else 2)
    assert len(calls) == 3 * first["evaluations"]  # two probes and a score per candidate

    lines = journal.read_text().splitlines()
    journal.write_text("\n".join(lines[:-3]) + "\n" + lines[-3][:10])  # lost 3, one torn
    calls.clear()
    again = wave_mod.search_speed(*args, log=lambda line: None)
    assert len(calls) == 3 * 3  # only the lost evaluations ran again
    assert json.dumps(again, sort_keys=True) == json.dumps(first, sort_keys=True)


def test_the_search_never_ends_above_its_starting_gait(tmp_path, monkeypatch):
    """The serpenoid gait it starts from is scored first: with every other candidate worse, the
    frontier point is that gait."""

    def score(config, gait, seeds, reset_noise=0.05):
        flat = gait["amplitude_shape"] == [0.0] and gait["phase_shape"] == [0.0]
        cot = 0.05 if flat else 0.08
        return {"speed_mps": 0.5 * gait["omega"], "reach_rate": 1.0, "cost_of_transport": cot}

    monkeypatch.setattr(wave_mod, "score_wave", score)
    monkeypatch.setattr(wave_mod, "BUDGET", 10)
    args = (SnakeConfig(num_joints=5), 0.35, [0.2, 0.5, 0.0, 0.0], 1.0, tmp_path / "j.jsonl")
    result = wave_mod.search_speed(*args, log=lambda line: None)
    assert (
        result["gait"]["amplitude_shape"] == [0.0] and result["search"]["cost_of_transport"] == 0.05
    )


def test_a_zero_init_actor_starts_at_zero_correction_from_any_observation():
    import torch
    from tensordict import TensorDict
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    from snake_trl.train.models import make_models

    cfg = SnakeConfig(num_joints=5, action_mode="residual", amplitude_shape=(0.4,))
    obs = 10 * torch.randn(4, cfg.observation_size, generator=torch.Generator().manual_seed(0))
    for zero, expect_zero in ((True, True), (False, False)):
        torch.manual_seed(0)
        actor, _ = make_models(cfg, zero_init=zero)
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            action = actor(TensorDict({"observation": obs}, [4]))["action"]
        assert (action.abs().max().item() == 0.0) is expect_zero


def test_the_frontier_gathers_every_result_and_skips_one_that_does_not_parse(tmp_path, capsys):
    score = {"speed_mps": 0.35, "cost_of_transport": 0.06, "reach_rate": 1.0}
    gait = wave_mod.wave_gait([0.15, 0.5, 0.2, -0.1], 0.5)
    for speed in (0.40, 0.35):
        result = {"num_joints": 17, "target_speed": speed, "gait": gait, "search": score}
        result.update(report=score, held_out=score)
        name = f"result_{wave_mod.task_name(17, speed)}.json"
        (tmp_path / name).write_text(json.dumps(result))
    (tmp_path / "result_n17_v0.50.json").write_text("{")
    data = tmp_path / "wave_frontier.json"
    starts = {"report": range(20), "held_out": range(1000, 1020)}
    wave_mod.gather_frontier("python recipes/frontier.py --family wave", tmp_path, data, starts)
    assert "result_n17_v0.50.json does not parse; skipped" in capsys.readouterr().err
    gathered = json.loads(data.read_text())
    assert gathered["_made_by"] == (
        "python recipes/frontier.py --family wave --joints 17 --speeds 0.35,0.40"
    )
    assert gathered["_held_out"] == "starts 1000-1019"
    front = wave_mod.load_wave_frontier(17, data)
    assert [p["target_speed"] for p in front] == [0.35, 0.40]
    assert front[0]["gait"]["amplitude_shape"] == [0.2]
    with pytest.raises(ValueError, match="num_joints=10 has no wave frontier; accepted: \\[17\\]"):
        wave_mod.load_wave_frontier(10, data)


def test_an_interim_frontier_takes_a_running_search_s_best_feasible_gait_where_it_is_lower(
    tmp_path,
):
    import importlib.util

    spec = importlib.util.spec_from_file_location("interim", "experiments/interim_frontier.py")
    interim = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(interim)
    gait = wave_mod.wave_gait([0.15, 0.5, 0.2, -0.1], 0.5)
    rows = [  # (run, CoT, feasible): the least is infeasible, so the feasible 0.055 wins
        (-1, 0.070, True),
        (0, 0.050, False),
        (0, 0.055, True),
        (1, 0.060, True),
    ]
    journal = tmp_path / "search_n17_v0.35.jsonl"
    with journal.open("w") as f:
        for k, (run, cot, feasible) in enumerate(rows):
            record = {"run": run, "generation": k, "index": 0, "u": [0.5] * 4, "feasible": feasible}
            record.update(gait={**gait, "amplitude": cot}, value=cot)
            record["score"] = {"cost_of_transport": cot, "speed_mps": 0.35, "reach_rate": 1.0}
            f.write(json.dumps(record) + "\n")
        f.write('{"run": 1, "gener')  # a torn last line is left out
    point = wave_mod.journal_point(journal, 0.35)
    assert point["gait"]["amplitude"] == 0.055 and point["evaluations"] == 4
    assert point["converged"] is False and "generation 2, candidate 0" in point["stopped"]
    assert wave_mod.search_error([point]) is None, "no finished restarts: not measured"
    committed = {"search": {"cost_of_transport": 0.0652}, "gait": gait}
    data = {"17": {"0.35": committed, "0.40": committed}}
    assert interim.interim(data, tmp_path) == ["17 joints, 0.35 m/s: search CoT 0.0652 -> 0.0550"]
    assert data["17"]["0.35"]["gait"]["amplitude"] == 0.055 and data["17"]["0.40"] is committed
    data["17"]["0.35"] = {"search": {"cost_of_transport": 0.05}, "gait": gait}
    assert interim.interim(data, tmp_path) == [], "a journal no better than the point is not used"


def test_the_equation_policy_plays_the_same_wave_in_every_mode():
    from snake_trl import SnakeEnv, serpenoid_policy

    shape = {"amplitude_shape": (0.5,), "phase_shape": (-0.3,), **GAIT}
    rollouts = {}
    for mode in ("serpenoid", "joints", "residual"):
        env = SnakeEnv(num_joints=5, action_mode=mode, seed=0, **shape)
        try:
            rollouts[mode] = env.rollout(20, serpenoid_policy(env))["next", "joint_angle"]
        finally:
            env.close()
    plain = SnakeEnv(num_joints=5, action_mode="serpenoid", seed=0, **GAIT)
    try:
        serpenoid = plain.rollout(20, serpenoid_policy(plain))["next", "joint_angle"]
    finally:
        plain.close()
    # the actions are float32 (and "joints" computes the angles from float32 time), which the
    # contacts amplify a little over 20 steps; the shape itself moves the joints by far more
    for mode in ("joints", "residual"):
        np.testing.assert_allclose(rollouts[mode], rollouts["serpenoid"], atol=2e-3)
    assert (rollouts["serpenoid"] - serpenoid).abs().max() > 1e-2


def wave_targets(mode, action, steps=3, **kwargs):
    cfg = SnakeConfig(num_joints=6, action_mode=mode, **kwargs)
    batch = SnakeBatch(cfg, 2)
    try:
        batch.reset()
        return np.stack([batch.joint_targets(np.tile(action, (2, 1))) for _ in range(steps)])
    finally:
        batch.close()


def test_the_wave_mode_plays_the_serpenoid_at_zero_slopes_and_the_shaped_wave_otherwise():
    a, w, phi = GAIT.values()
    serpenoid = wave_targets("serpenoid", [a, w, phi])
    np.testing.assert_array_equal(wave_targets("wave", [a, w, phi, 0.0, 0.0]), serpenoid)
    shaped = wave_targets("serpenoid", [a, w, phi], amplitude_shape=(0.4,), phase_shape=(-0.3,))
    np.testing.assert_allclose(wave_targets("wave", [a, w, phi, 0.4, -0.3]), shaped, atol=1e-12)
    # the config's higher terms stay; the action's slopes replace its linear ones
    higher = {"amplitude_shape": (0.1, 0.2), "phase_shape": (0.0, -0.1)}
    expected = wave_targets(
        "serpenoid", [a, w, phi], amplitude_shape=(0.4, 0.2), phase_shape=(-0.3, -0.1)
    )
    got = wave_targets("wave", [a, w, phi, 0.4, -0.3], **higher)
    np.testing.assert_allclose(got, expected, atol=1e-12)


def test_the_smooth_wave_starts_at_the_configs_gait_and_observes_its_parameters():
    shape = {"amplitude_shape": (0.4,), "phase_shape": (-0.3,), **GAIT}
    start = [*GAIT.values(), 0.4, -0.3]
    held = wave_targets("smooth_wave", start, **shape)
    np.testing.assert_allclose(held, wave_targets("serpenoid", list(GAIT.values()), **shape))
    cfg = SnakeConfig(num_joints=6, action_mode="smooth_wave", **shape)
    assert cfg.observation_size == 9 + 5 and len(cfg.action_low) == 5
    batch = SnakeBatch(cfg, 1)
    try:
        obs = batch.reset()["observation"]
        np.testing.assert_allclose(obs[0, 9:], start)
    finally:
        batch.close()

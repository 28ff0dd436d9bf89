import json

import numpy as np
import pytest
import torch
from conftest import ROOT
from tensordict import TensorDict

from snake_trl import SnakeConfig
from snake_trl.errors import ConfigError
from snake_trl.train import evolution
from snake_trl.train.models import JointFeedback, make_feedback_policy

CFG = SnakeConfig(
    num_joints=5,
    action_mode="residual",
    include_joint_state=True,
    amplitude=0.2,
    omega=0.6,
    phase_offset=0.5,
    amplitude_shape=(0.4,),
    residual_limit=0.1,
)


def observation(n=4, seed=0):
    return torch.randn(n, CFG.observation_size, generator=torch.Generator().manual_seed(seed))


def test_zero_feedback_is_a_zero_correction_and_each_gain_acts_on_its_own_signal():
    obs = observation()
    policy = make_feedback_policy(CFG)
    assert policy(TensorDict({"observation": obs}, [4]))["action"].abs().max().item() == 0.0

    angle = obs[:, 9:14]
    softer = make_feedback_policy(CFG, [0, 0, -0.05, 0, 0, 0, 0, 0])  # g_a = -0.05 everywhere
    action = softer(TensorDict({"observation": obs}, [4]))["action"]
    torch.testing.assert_close(action, (-0.05 * angle).clamp(-0.1, 0.1))

    # the wave term is the config's wave at the observed phase: A e_i sin(psi - phi L_i)
    psi = torch.tensor([0.3, 1.1, 2.0, -0.7])
    obs[:, -2], obs[:, -1] = torch.sin(psi), torch.cos(psi)
    envelope = 1 + 0.4 * torch.linspace(-1, 1, 5)
    wave = 0.2 * envelope * torch.sin(psi[:, None] - 0.5 * torch.arange(5.0))
    tracking = make_feedback_policy(CFG, [0.3, 0, 0, 0, 0, 0, 0, 0])
    action = tracking(TensorDict({"observation": obs}, [4]))["action"]
    torch.testing.assert_close(action, (0.3 * wave).clamp(-0.1, 0.1))


def test_the_correction_is_clipped_to_the_residual_limit():
    big = make_feedback_policy(CFG, [0, 0, 0, 0, 0, 0, 5.0, 0])  # 5 rad per metre of offset
    obs = observation()
    obs[:, 5] = torch.tensor([-1.0, -0.01, 0.01, 1.0])
    action = big(TensorDict({"observation": obs}, [4]))["action"]
    torch.testing.assert_close(action[:, 0], torch.tensor([-0.1, -0.05, 0.05, 0.1]))


@pytest.mark.parametrize(
    "bad", [{"action_mode": "omega"}, {"include_joint_state": False}, {"action_mode": "wave"}]
)
def test_feedback_needs_a_residual_env_with_the_joint_state(bad):
    cfg = SnakeConfig(**{**CFG.to_dict(), **bad})
    with pytest.raises(ConfigError, match="JointFeedback needs .*accepted: action_mode in"):
        JointFeedback(cfg)


def test_a_feedback_checkpoint_loads_as_its_policy(tmp_path):
    from snake_trl.train.checkpoints import load_policy, save_atomic

    policy = make_feedback_policy(CFG, np.arange(8) / 10)
    path = tmp_path / "last.pt"
    ckpt = {"policy": "joint_feedback", "actor": policy.module.state_dict()}
    save_atomic({**ckpt, "env_kwargs": CFG.to_dict()}, path)
    loaded = load_policy(path)
    obs = TensorDict({"observation": observation()}, [4])
    torch.testing.assert_close(loaded(obs.clone())["action"], policy(obs.clone())["action"])


def test_the_objective_holds_the_speed_at_or_just_above_the_wave_gaits():
    score = {"speed_mps": 0.36, "reach_rate": 1.0, "cost_of_transport": 0.06}
    assert evolution.objective(score, 0.36) == (0.06, True)
    assert evolution.objective(score, 0.355) == (0.06, True)
    value, feasible = evolution.objective(score, 0.37)  # slower than the wave gait
    assert not feasible and value == pytest.approx(0.06 + 1 - 0.36 / 0.37)
    value, feasible = evolution.objective(score, 0.30)  # 20% faster: past the 3% allowed
    assert not feasible and value == pytest.approx(0.06 + 0.36 / 0.30 - 1.03)
    assert not evolution.objective({**score, "reach_rate": 0.75}, 0.36)[1]


def fake_evaluate(calls):
    """A score whose CoT is least at parameters (0.1, -0.2, 0...) (in SCALE units), at the
    reference speed everywhere but where the first gain is negative (slower there)."""
    target = np.zeros(8)
    target[:2] = [0.1, -0.2]

    def evaluate(parameters):
        calls.append(1)
        u = np.asarray(parameters) / evolution.SCALE
        speed = 0.35 if u[0] >= 0 else 0.34
        cot = 0.06 + float(((u - target) ** 2).sum())
        return {"speed_mps": speed, "reach_rate": 1.0, "cost_of_transport": cot, "frames": 10}

    return evaluate


def test_the_search_improves_on_the_wave_gait_and_a_resume_replays_its_journal(tmp_path):
    calls, journal = [], tmp_path / "search.jsonl"
    first = evolution.evolve(fake_evaluate(calls), journal, seed=3, generations=6, log=print)
    assert first["score"]["cost_of_transport"] < first["reference"]["cost_of_transport"]
    assert first["score"]["speed_mps"] == 0.35  # the slower half of the space is infeasible
    assert len(calls) == first["evaluations"] == 1 + 6 * evolution.POPSIZE
    assert first["frames"] == 10 * first["evaluations"]

    lines = journal.read_text().splitlines()
    journal.write_text("\n".join(lines[:-2]) + "\n" + lines[-2][:10])  # lost 2, one torn
    calls.clear()
    again = evolution.evolve(fake_evaluate(calls), journal, seed=3, generations=6, log=print)
    assert len(calls) == 2
    assert json.dumps(again, sort_keys=True) == json.dumps(first, sort_keys=True)


def test_a_rerun_with_other_settings_is_refused_but_may_change_the_generations(
    tmp_path, monkeypatch
):
    from snake_trl.recipes import es_snake

    run = tmp_path / "es_feedback__wave_residual_v035__s0"
    run.mkdir()
    (run / "config.json").write_text(json.dumps({"recipe": "es_snake", "popsize": 6, "seed": 0}))
    shape = {"feedback": {"terms": 2, "quadrature": False}}
    with pytest.raises(ConfigError, match="searched with other settings \\(popsize"):
        es_snake.run_seed({"recipe": "es_snake", "popsize": 8, "seed": 0, **shape}, run)
    with pytest.raises(ConfigError, match="other settings \\(feedback.terms\\)"):
        es_snake.run_seed(
            {
                "recipe": "es_snake",
                "popsize": 6,
                "seed": 0,
                "feedback": {"terms": 3, "quadrature": False},
            },
            run,
        )

    class Searched(Exception):
        pass

    def search(*args, **kwargs):
        raise Searched

    monkeypatch.setattr(evolution, "evolve", search)  # more generations: the journal replays
    more = {"recipe": "es_snake", "popsize": 6, "seed": 0, "generations": 9}
    more.update(preset="wave_residual_v035", train_starts=[0])
    # a run made before the policy had a shape resumes as the eight-gain one it is
    (run / "config.json").write_text(json.dumps({**more, "generations": 6}))
    more.update(shape)
    with pytest.raises(Searched):
        es_snake.run_seed(more, run)
    assert json.loads((run / "config.json").read_text())["generations"] == 9


def test_a_start_from_a_run_of_another_env_is_refused(tmp_path):
    """``--init`` takes a seed's run of the same preset: gains searched on 17 joints are not
    this 10-joint body's start (its name alone would match)."""
    import argparse
    import shutil

    from snake_trl.recipes import es_snake

    committed = ROOT / "artifacts/wave_learning/es_feedback/es_feedback__wave_residual_v035__s0"
    preset = tmp_path / "w10.toml"
    preset.write_text('base = "wave_residual_v035"\nnum_joints = 10\n')
    shutil.copytree(committed, tmp_path / "init" / "es_feedback__w10__s0")
    args = argparse.Namespace(init=tmp_path / "init", preset=str(preset), terms=2, quadrature=True)
    with pytest.raises(ConfigError, match="searched another env than --preset"):
        es_snake.init_from(args, 0)
    args.init, args.preset = committed.parent, "wave_residual_v035"
    assert es_snake.init_from(args, 0)["checkpoint"] == str(committed / "last.pt")
    ckpt = torch.load(committed / "last.pt", weights_only=True)  # a run that saved no search
    run = tmp_path / "bare" / "es_feedback__wave_residual_v035__s0"
    run.mkdir(parents=True)
    torch.save({k: v for k, v in ckpt.items() if k != "search"}, run / "last.pt")
    args.init = run.parent
    with pytest.raises(ConfigError, match="holds no es_snake search's parameters"):
        es_snake.init_from(args, 0)


def test_a_torn_run_config_is_refused_before_the_search(tmp_path):
    from snake_trl.recipes import es_snake

    (tmp_path / "config.json").write_text('{"seed": 0')
    with pytest.raises(ConfigError, match="config.json is not a JSON object; accepted: the run's"):
        es_snake.run_seed({"seed": 0}, tmp_path)


def test_a_richer_feedback_adds_a_phase_shift_and_a_curvature_along_the_body():
    obs = observation()
    psi = torch.tensor([0.3, 1.1, 2.0, -0.7])
    obs[:, -2], obs[:, -1] = torch.sin(psi), torch.cos(psi)
    s = torch.linspace(-1, 1, 5)
    envelope, lag = 1 + 0.4 * s, 0.5 * torch.arange(5.0)
    # the quadrature gain: the wave a quarter period ahead, A e_i cos(psi - phi L_i)
    shifted = make_feedback_policy(CFG, [0, 0, 0, 0.3, 0, 0], terms=1, quadrature=True)
    action = shifted(TensorDict({"observation": obs}, [4]))["action"]
    torch.testing.assert_close(
        action, (0.3 * 0.2 * envelope * torch.cos(psi[:, None] - lag)).clamp(-0.1, 0.1)
    )
    # the third term: an angle gain of s^2, zero mid-body and largest at the ends
    curved = make_feedback_policy(CFG, [0, 0, 0, 0, 0, -0.05, 0, 0, 0, 0, 0], terms=3)
    action = curved(TensorDict({"observation": obs}, [4]))["action"]
    torch.testing.assert_close(action, (-0.05 * s**2 * obs[:, 9:14]).clamp(-0.1, 0.1))
    assert len(evolution.scale(3, True)) == 4 * 3 + 2 and evolution.scale().tolist() == [
        0.5,
        0.5,
        0.5,
        0.5,
        0.02,
        0.02,
        0.1,
        0.1,
    ]


def test_an_embedded_feedback_acts_as_the_smaller_one_and_starts_the_search(tmp_path):
    small = np.array([0.1, -0.2, -0.05, 0.03, 0.004, -0.002, 0.3, -0.1])
    big = evolution.embed(small, (2, False), (3, True))
    obs = TensorDict({"observation": observation()}, [4])
    before = make_feedback_policy(CFG, small)(obs.clone())["action"]
    after = make_feedback_policy(CFG, big, terms=3, quadrature=True)(obs.clone())["action"]
    torch.testing.assert_close(after, before)
    with pytest.raises(ValueError, match="cannot embed"):
        evolution.embed(big, (3, True), (2, False))

    # a warm start is itself a candidate: with no generation, the search returns it
    calls, start = [], np.zeros(8)
    start[:2] = np.array([0.1, -0.2]) * evolution.SCALE[:2]  # fake_evaluate's optimum
    out = evolution.evolve(fake_evaluate(calls), tmp_path / "j.jsonl", 0, 0, start=start)
    assert out["parameters"] == pytest.approx(start.tolist()) and out["evaluations"] == 2

"""Equation gaits over perturbed starts, and the frontier's interpolation."""

import math

import numpy as np
import pytest
import torch

from snake_trl import SnakeEnv, evaluate, serpenoid_policy
from snake_trl.sim.config import SnakeConfig
from snake_trl.sim.starts import perturbed_start
from snake_trl.studies import frontier as library
from snake_trl.studies.frontier import frontier_cot, pareto_front
from snake_trl.studies.scores import play_serpenoid


def test_a_perturbed_start_is_the_first_reset_of_an_env_with_that_seed(make_env):
    for seed in (0, 7):
        env = make_env(5, seed=seed, reset_noise=0.05)
        first = env.reset()["joint_angle"].double()
        assert torch.allclose(first, torch.from_numpy(perturbed_start(5, 0.05, seed)), atol=1e-7)
    assert perturbed_start(5, 0.0, 3) is None


@pytest.mark.slow
def test_playing_a_gait_open_loop_matches_the_env_and_its_policy(make_env):
    """Parameters exact in float32 give the env's float32 action path the same episode."""
    gait = {"amplitude": 0.25, "omega": 1.5, "phase_offset": 0.5}
    start = perturbed_start(5, 0.05, 2)
    direct = play_serpenoid(SnakeConfig(num_joints=5), **gait, start=start)
    env = make_env(5, action_mode="serpenoid", reset_noise=0.05, seed=2)
    (via_env,) = evaluate(env, serpenoid_policy(env, **gait))
    for key in ("episode_steps", "reached", "speed_mps", "mean_abs_power_w", "cost_of_transport"):
        assert direct[key] == pytest.approx(via_env[key], rel=1e-5), key


def test_the_pareto_front_keeps_what_nothing_beats_on_both():
    points = [
        {"speed_mps": 0.3, "cost_of_transport": 0.10},
        {"speed_mps": 0.3, "cost_of_transport": 0.20},  # as fast, dearer
        {"speed_mps": 0.5, "cost_of_transport": 0.15},
        {"speed_mps": 0.4, "cost_of_transport": 0.16},  # slower and dearer than 0.5
        {"speed_mps": 0.2, "cost_of_transport": 0.05},
    ]
    front = pareto_front(points)
    assert [(p["speed_mps"], p["cost_of_transport"]) for p in front] == [
        (0.2, 0.05),
        (0.3, 0.10),
        (0.5, 0.15),
    ]
    assert frontier_cot(0.4, front) == pytest.approx(0.125)
    assert frontier_cot(0.2, front) == 0.05
    assert math.isnan(frontier_cot(0.6, front)) and math.isnan(frontier_cot(0.1, front))
    assert np.isnan(frontier_cot(0.3, []))


def _trial(speed, cot, reach=1.0):
    return {"speed_mps": speed, "cost_of_transport": cot, "reach_rate": reach}


def test_the_front_moves_by_its_banded_fall_or_its_fastest_speed():
    from snake_trl.studies.frontier import BAND, READ_STEP, front_move

    before = [_trial(0.3, 0.10), _trial(0.5, 0.20)]
    assert front_move(before, before) == 0.0 and front_move([], before) == math.inf
    # a 10% cheaper front everywhere moves it 10%; a 3% faster gait, 3%
    assert front_move(before, [_trial(0.3, 0.09), _trial(0.5, 0.18)]) == pytest.approx(0.1)
    assert front_move(before, [*before, _trial(0.515, 0.3)]) == pytest.approx(0.03)
    # a cheaper gait at one speed lowers the interpolation near it only: its fall, averaged over
    # the 11 readings of a band of 0.1 m/s, is under its 40% fall at its own speed
    assert (BAND, READ_STEP) == (0.1, 0.01)
    dip = [_trial(0.3, 0.10), _trial(0.4, 0.09), _trial(0.5, 0.20)]
    assert front_move(before, dip) == pytest.approx(0.2962, abs=1e-4)
    # a gait above the line between two front gaits raises the interpolation beside it: that
    # rise counts as no fall (read with its sign, it would cancel half the fall beside it: 2.8%)
    raised = [_trial(0.3, 0.10), _trial(0.39, 0.13), _trial(0.5, 0.20)]
    assert front_move(before, raised) == pytest.approx(0.0753, abs=1e-4)
    assert front_move(before, [*raised[:2], _trial(0.395, 0.19), raised[2]]) == pytest.approx(
        0.0522, abs=1e-4
    )
    # a cheaper gait faster than the slowest reads as the front below its speed
    faster = [_trial(0.35, 0.05), _trial(0.5, 0.20)]
    assert front_move(before, faster) == pytest.approx(0.4981, abs=1e-4)
    assert front_move(before, []) == math.inf


def test_the_stopping_rule_waits_for_a_window_of_trials_that_leaves_the_front_in_place():
    from snake_trl.studies.frontier import round_moves, search_converged

    # after one first trial, a round that halves the front's cost, one that only adds a slower
    # and dearer gait, one a miss, and one a 3% faster gait
    rows = [_trial(0.3, 0.10), _trial(0.3, 0.05), _trial(0.25, 0.5), _trial(0.2, 0.01, reach=0.8)]
    rows += [_trial(0.309, 0.3)]
    moves = round_moves(rows[:4], first=1, size=1, window=1)
    assert moves == pytest.approx([0.5, 0.0, 0.0])  # the miss moves nothing
    assert not search_converged(moves[:1]) and search_converged(moves)
    assert round_moves(rows, first=1, size=1, window=1)[-1] == pytest.approx(0.03)
    assert not search_converged(round_moves(rows, first=1, size=1, window=1))
    # the move is over the last `window` trials, counted from the first trials on: infinite
    # until a window of them has run, then the halving is in every window that holds it
    wide = round_moves(rows[:4], first=1, size=1, window=2)
    assert wide == pytest.approx([math.inf, 0.5, 0.0]) and search_converged(wide)
    # only whole rounds after the first trials count, so a copied history alone has none
    assert round_moves(rows, first=5, size=1) == [] and not search_converged([])
    assert round_moves(rows, first=1, size=3, window=3) == pytest.approx([0.5])


def test_the_trials_near_the_front_are_the_ones_more_starts_could_put_on_it():
    from snake_trl.studies.frontier import near_front

    points = [
        _trial(0.3, 0.100),
        _trial(0.3, 0.104),  # 4% above the front at its speed: near
        _trial(0.25, 0.104),  # slower, and 4% above the cheapest gait at least as fast: near
        _trial(0.4, 0.150),
        _trial(0.35, 0.160),  # 6.7% above the 0.4 m/s gait, which is faster: not near
    ]
    near = near_front(points)
    assert [(p["speed_mps"], p["cost_of_transport"]) for p in near] == [
        (0.25, 0.104),
        (0.3, 0.100),
        (0.3, 0.104),
        (0.4, 0.150),
    ]
    assert len(near_front(points, within=0.1)) == 5 and len(near_front(points, within=0.0)) == 2


def test_the_committed_frontier_is_a_front():
    from snake_trl.studies.frontier import load_frontier, load_near_frontier

    front = load_frontier(17)
    speeds = [p["speed_mps"] for p in front]
    costs = [p["cost_of_transport"] for p in front]
    assert len(front) >= 5 and speeds == sorted(speeds)
    assert all(a < b for a, b in zip(costs, costs[1:], strict=False)), "dearer as it gets faster"
    assert all(p["reach_rate"] == 1.0 and p["starts"] >= 5 for p in front)
    assert 0 < frontier_cot(0.5, front) < 1
    near = load_near_frontier(17)
    assert all(p in near for p in front), "the front is near itself"
    with pytest.raises(ValueError, match=r"num_joints=3 has no frontier; accepted: \[10, 17\]"):
        load_frontier(3)


def test_play_gait_plays_the_config_s_gait_unless_told_otherwise():
    from snake_trl.sim.serpenoid import play_gait

    config = SnakeConfig(num_joints=5, target_distance=0.5, max_episode_steps=600)
    plain = play_gait(config)
    assert plain == play_gait(config), "one deterministic episode"
    env = SnakeEnv(**config.to_dict(), seed=0)
    assert plain == evaluate(env, serpenoid_policy(env))[0]
    faster = play_gait(config, omega=1.5)
    assert faster == play_gait(SnakeConfig(**{**config.to_dict(), "omega": 1.5}))
    assert plain["reached"] and faster["time_to_target_s"] < plain["time_to_target_s"]


def test_a_summary_over_starts_skips_misses_and_gives_a_retreat_no_spread():
    import warnings

    from snake_trl.sim.keys import GAIT_METRICS as SCORE_KEYS
    from snake_trl.sim.metrics import summarize_starts

    def episode(reached, time_s, cot):
        e = {key: 1.0 for key in SCORE_KEYS}
        return e | {"reached": reached, "time_to_target_s": time_s, "cost_of_transport": cot}

    episodes = [episode(True, 30.0, 0.1), episode(True, 32.0, 0.2), episode(False, math.nan, 0.3)]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        out = summarize_starts(episodes)
        retreat = summarize_starts([*episodes, episode(False, math.nan, math.inf)])
    assert out["reach_rate"] == pytest.approx(2 / 3) and out["starts"] == 3
    assert out["time_to_target_s"] == 31.0  # the miss has no time
    assert out["time_to_target_s_std"] == pytest.approx(math.sqrt(2))
    assert out["cost_of_transport"] == pytest.approx(0.2)
    assert retreat["cost_of_transport"] == math.inf and math.isnan(retreat["cost_of_transport_std"])


def test_the_serpenoid_fit_finds_a_wave_and_explains_none_of_noise():
    import numpy as np

    from snake_trl.studies.gaitfit import serpenoid_fit

    t = np.arange(600) / 30
    wave = 0.2 * np.sin(0.55 * t[:, None] - 0.4 * np.arange(17)[None, :])
    fit = serpenoid_fit(t, wave)
    assert (
        abs(fit["omega"] - 0.55) < 1e-9 and fit["r2"] > 0.999 and abs(fit["amplitude"] - 0.2) < 1e-6
    )
    growing = np.linspace(0.1, 0.3, 17)  # a wave whose amplitude grows and lag shrinks
    lag = np.cumsum(np.linspace(0.6, 0.2, 17)) - 0.6
    shaped = serpenoid_fit(t, growing * np.sin(0.55 * t[:, None] - lag[None, :]))
    assert np.allclose(shaped["amplitudes"], growing, atol=1e-6)
    assert np.allclose(shaped["lags"], lag, atol=1e-6), "the lag behind joint 1, unwrapped"
    noise = np.random.default_rng(0).normal(size=wave.shape)
    assert serpenoid_fit(t, noise)["r2"] < 0.05
    assert 0.5 < serpenoid_fit(t, wave + 0.1 * noise)["r2"] < 0.9
    still = serpenoid_fit(t, np.zeros_like(wave))  # a body that never moved its joints
    assert still["amplitudes"] == [0.0] * 17 and np.isnan(still["lags"]).all()


def test_the_optimized_gaits_are_chosen_by_their_mean_over_perturbed_starts(monkeypatch):
    from snake_trl.studies import frontier

    def trial(number, omega, energy, time, reached=True):
        gait = {"amplitude": 0.2, "omega": omega, "phase_offset": 0.4}
        return (
            gait
            | {"trial": number, "reached": reached, "energy_per_m_j": energy}
            | {"time_to_target_s": time}
        )

    # over the starts: omega 0.3 (cheapest in its one episode) misses from one start, 0.4
    # always reaches; 2.0 is fastest over the starts although 1.8 was in its one episode
    over_starts = {0.3: (0.8, 0.05, 40.0), 0.4: (1.0, 0.07, 30.0), 1.8: (1.0, 0.3, 12.0)}
    over_starts |= {2.0: (1.0, 0.35, 11.0), 0.35: (1.0, 0.06, 35.0)}

    def gait_starts(config, gait, starts, cache):
        reach, cot, time = over_starts[gait["omega"]]
        hits = round(reach * len(starts))
        return [
            {"reached": k < hits, "speed_mps": 0.3, "cost_of_transport": cot}
            | {"time_to_target_s": time if k < hits else math.nan}
            | {"mean_power_w": 1.0, "mean_abs_power_w": 2.0}
            for k in range(len(starts))
        ]

    monkeypatch.setattr(frontier, "gait_starts", gait_starts)
    rows = [trial(0, 0.3, 10.0, 40.0), trial(1, 0.4, 12.0, 30.0), trial(2, 1.8, 50.0, 10.0)]
    rows += [trial(3, 2.0, 55.0, 11.0), trial(4, 0.35, 5.0, 20.0, reached=False)]
    picks = frontier.choose_optimized(5, rows, top=2, cache=None)  # 5 joints: no frontier
    assert picks["efficient"]["omega"] == 0.4 and picks["efficient"]["reach_rate"] == 1.0
    assert picks["efficient"]["trial"] == 1 and picks["efficient"]["candidates"] == 2
    assert picks["fastest"]["omega"] == 2.0
    assert frontier.choose_optimized(5, rows, top=1, cache=None)["efficient"]["omega"] == 0.3
    # where a frontier exists, its cheapest gait is a candidate too, and here the best
    over_starts[0.45] = (1.0, 0.065, 33.0)
    front = [trial(7, 0.45, math.nan, math.nan) | {"source": "frontier"}]
    monkeypatch.setattr(frontier, "frontier_gaits", lambda n: front)
    picks = frontier.choose_optimized(17, rows, top=2, cache=None)
    assert picks["efficient"]["omega"] == 0.45 and picks["efficient"]["source"] == "frontier"
    assert picks["efficient"]["candidates"] == 3 and picks["fastest"]["omega"] == 2.0


def _earlier_study(path):
    """A first search of 5 joints in the journal `path`: trials 0, 2 and 3 finished, 1 failed,
    4 left running by a kill."""
    import optuna
    from optuna.storages import JournalStorage
    from optuna.storages.journal import JournalFileBackend

    from snake_trl.studies.frontier import SPACE

    storage = JournalStorage(JournalFileBackend(str(path)))
    study = optuna.create_study(
        study_name="frontier_n05", storage=storage, directions=["maximize", "minimize"]
    )
    space = {k: optuna.distributions.FloatDistribution(*bounds) for k, bounds in SPACE.items()}
    for k in range(4):
        scores = {"reach_rate": 1.0, "speed_mps": 0.3 + 0.01 * k, "cost_of_transport": 0.1}
        study.add_trial(
            optuna.trial.create_trial(
                params={"amplitude": 0.2, "omega": 0.5 + 0.1 * k, "phase_offset": 0.4},
                distributions=space,
                state=optuna.trial.TrialState.FAIL if k == 1 else optuna.trial.TrialState.COMPLETE,
                values=None if k == 1 else [0.3 + 0.01 * k, 0.1],
                user_attrs=scores | STDS,
            )
        )
    study.ask()  # trial 4, running when the search was killed
    return storage


STDS = {"speed_mps_std": 0.01, "cost_of_transport_std": 0.01, "starts": 5}


def _flat_scores(monkeypatch):
    from snake_trl.recipes import frontier

    def score(config, amplitude, omega, phase_offset, seeds):  # a front that cannot move
        return {"reach_rate": 1.0, "speed_mps": 0.3, "cost_of_transport": 0.1} | STDS

    monkeypatch.setattr("snake_trl.studies.scores.score_serpenoid", score)
    monkeypatch.setattr(library, "ROUND", 2)
    monkeypatch.setattr(library, "WINDOW", 4)
    return frontier


def test_the_widened_search_goes_on_from_the_first_one_and_stops_by_its_rule(tmp_path, monkeypatch):
    import json

    frontier = _flat_scores(monkeypatch)
    log = tmp_path / "study_n05.log"
    _earlier_study(log)
    result = library.search_frontier(5, 50, seed=0, out=tmp_path)
    # every copied trial keeps its number (the failed and the killed one too); after the 3 that
    # finished, the rule waits for a full window of 4 trials (the first round's move is
    # infinite), and the second round's window, which moved nothing, meets it
    rows = result["rows"]
    assert [r["trial"] for r in rows] == [0, 2, 3, 5, 6, 7, 8]
    assert [r["omega"] for r in rows[:3]] == pytest.approx([0.5, 0.7, 0.8])
    assert result["converged"] and result["moves"] == [math.inf, 0.0]
    size = log.stat().st_size
    again = library.search_frontier(5, 50, seed=0, out=tmp_path)
    assert len(again["rows"]) == 7 and log.stat().st_size == size, "a finished search adds nothing"
    (tmp_path / "fresh").mkdir()
    capped = library.search_frontier(
        5, 3, seed=0, out=tmp_path / "fresh"
    )  # no earlier study: the grid
    assert len(capped["rows"]) == 3 and not capped["converged"] and capped["moves"] == []
    frontier.write_outputs({5: result}, "cmd", tmp_path, tmp_path / "front.json")
    data = json.loads((tmp_path / "front.json").read_text())
    assert data["5"]["converged"] and data["5"]["trials"] == 7 and data["5"]["near"]
    assert "| 5 | 7 | 7 | yes |" in (tmp_path / "README.md").read_text()


def test_a_search_killed_while_copying_the_first_one_finishes_the_copy(tmp_path, monkeypatch):
    import optuna

    from snake_trl.studies.frontier import earlier_trials

    _flat_scores(monkeypatch)
    storage = _earlier_study(tmp_path / "study_n05.log")
    wide = optuna.create_study(
        study_name="frontier_n05_wide", storage=storage, directions=["maximize", "minimize"]
    )
    wide.add_trials(earlier_trials(storage, "frontier_n05")[:2])  # killed after two of five
    result = library.search_frontier(5, 50, seed=0, out=tmp_path)
    assert [r["trial"] for r in result["rows"]] == [0, 2, 3, 5, 6, 7, 8]
    assert result["moves"] == [math.inf, 0.0], "the rounds count from the copy's 3 finished trials"


def test_rounds_without_a_feasible_gait_or_with_a_move_that_is_no_number_have_moved():
    from snake_trl.studies.frontier import round_moves, search_converged

    missed = [_trial(0.3, 0.1, reach=0.4)] * 6
    assert round_moves(missed, size=2, window=2) == [math.inf] * 3
    assert not search_converged([math.inf] * 3)
    # a front whose speeds are no whole number of reading steps apart still moves 0
    rows = [_trial(0.3, 0.1), _trial(1.7013, 0.3), _trial(0.3, 0.2)]
    assert round_moves(rows, first=2, size=1, window=1) == [0.0]


TRIAL = {"num_joints": 5, "trial": 0, "phase": "grid", "amplitude": 0.3, "omega": 0.7}
TRIAL |= {"phase_offset": 0.7, "reached": True, "time_to_target_s": 30.0, "speed_mps": 0.3}
TRIAL |= {"mean_power_w": 1.0, "mean_abs_power_w": 4.0, "cost_of_transport": 0.1}
TRIAL |= {"energy_per_m_j": 2.0, "distance_m": 10.0}


def fake_search_count(n, trials, seed, folder):  # module level: the pool's workers import it
    from snake_trl.infra.files import write_csv_atomic

    if n == 7:
        raise RuntimeError("a count that fails")
    write_csv_atomic([TRIAL | {"num_joints": n}], folder / f"trials_n{n:02d}.csv")
    return folder / f"trials_n{n:02d}.csv"


def fake_choice(n, rows, top, cache):
    return {"n": n, "trials": len(rows)}


@pytest.mark.slow  # two process pools
def test_the_optimized_gaits_are_searched_once_per_count_and_chosen_into_the_data(
    tmp_path, monkeypatch
):
    """``baselines --optimize``: a count whose trials are on disk is not searched again, a
    count that fails costs only itself, and every searched count's choice is written with the
    command that made it. The search and the choice are faked (each plays 17-joint episodes)."""
    import json

    from snake_trl.infra.files import write_csv_atomic
    from snake_trl.studies import optimized

    out, data = tmp_path / "searched", tmp_path / "optimized.json"
    out.mkdir()
    write_csv_atomic([TRIAL], out / "trials_n05.csv")  # searched before
    monkeypatch.setattr(optimized, "search_count", fake_search_count)
    monkeypatch.setattr(optimized, "choose_optimized", fake_choice)
    result = optimized.optimize([5, 6, 7], 1, 2, 0, 1, out, data, "the command")
    assert sorted(p.name for p in out.glob("trials_n*.csv")) == ["trials_n05.csv", "trials_n06.csv"]
    assert json.loads(data.read_text()) == result
    assert result == {
        "_made_by": "the command",
        "5": fake_choice(5, [1], 0, 0),
        "6": fake_choice(6, [1], 0, 0),
    }


def test_a_frontier_figure_of_a_search_with_no_front_yet_is_drawn(tmp_path):
    from snake_trl.studies.plots import serpenoid_frontier_figure

    fields = "amplitude,omega,phase_offset,reach_rate,speed_mps,cost_of_transport\n"
    (tmp_path / "trials_n05.csv").write_text(fields + "0.2,0.5,0.4,0.5,0.1,0.3\n")  # one miss
    serpenoid_frontier_figure({"5": {"front": []}}, tmp_path, tmp_path / "frontier.png")
    assert (tmp_path / "frontier.png").stat().st_size > 0


def test_an_open_loop_gait_is_played_as_given_beyond_the_agent_s_action_box():
    # the paper's omega_range is [0, 2] rad/s, the agent's box; the frontier searches omega to 3
    config = SnakeConfig.from_preset("paper", num_joints=5, max_episode_steps=120)
    edge, beyond = (play_serpenoid(config, 0.3, w, 0.6) for w in (2.0, 2.5))
    assert beyond["cost_of_transport"] != pytest.approx(edge["cost_of_transport"], rel=1e-3)
    assert config.omega_range == (0.0, 2.0), "the config itself is left as it was"
    # an env playing the config's gait as its action refuses what its box would clip
    with pytest.raises(ValueError, match=r"omega=2.5 is outside omega_range=\(0, 2\)"):
        SnakeConfig.from_preset("paper", omega=2.5)
    SnakeConfig.from_preset("paper", omega=2.5, action_mode="residual")  # no omega action there

import json
import math

import numpy as np
import pytest

from snake_trl.sim.config import preset_folder
from snake_trl.studies.compare import compare, front_ratio
from snake_trl.studies.scores import cached_episodes


def episodes(speed, cot, time=None, power=5.0, starts=10, spread=0.02, seed=0, reached=True):
    """Episodes over `starts` starts around the given means."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(starts):
        jitter = 1 + spread * rng.standard_normal()
        out.append(
            {
                "reached": reached,
                "speed_mps": speed * jitter,
                "cost_of_transport": cot * jitter,
                "time_to_target_s": (10 / speed if time is None else time) / jitter,
                "mean_power_w": power,
                "mean_abs_power_w": power * jitter,
            }
        )
    return out


FRONT = [episodes(0.30, 0.070, seed=1), episodes(0.40, 0.090, seed=2)]
HAND = episodes(0.30, 0.160, power=8.7, seed=3)


def test_a_gait_on_the_frontier_has_a_ratio_near_one_and_half_the_cost_a_ratio_near_half():
    on = compare([episodes(0.35, 0.080, seed=s) for s in range(5)], HAND, {"f": FRONT}, 400)
    ratio = on["cot_ratio_f"]
    assert ratio["low"] < 1.0 < ratio["high"] and abs(ratio["mean"] - 1) < 0.03
    assert ratio["outside"] == 0
    half = compare([episodes(0.35, 0.040, seed=s) for s in range(5)], HAND, {"f": FRONT}, 400)
    assert half["cot_ratio_f"]["high"] < 0.55
    assert half["power_ratio"]["mean"] == pytest.approx(5.0 / 8.7, rel=0.03)
    assert half["time_ratio"]["high"] < 1.0  # faster than the hand-tuned gait


def test_the_interval_carries_the_references_own_spread():
    learned = [episodes(0.35, 0.080, spread=0.001, seed=s) for s in range(5)]
    tight = [episodes(0.30, 0.070, spread=0.001, seed=1), episodes(0.40, 0.090, spread=0.001)]
    loose = [episodes(0.30, 0.070, spread=0.1, seed=1), episodes(0.40, 0.090, spread=0.1)]
    width = {
        name: compare(learned, HAND, {"f": front}, 400)["cot_ratio_f"]
        for name, front in (("tight", tight), ("loose", loose))
    }
    assert (width["loose"]["high"] - width["loose"]["low"]) > 5 * (
        width["tight"]["high"] - width["tight"]["low"]
    )


def test_a_frontier_s_optimisation_error_widens_the_upper_end_of_its_ratio():
    from snake_trl.studies.wave import search_error

    learned = [episodes(0.35, 0.080, seed=s) for s in range(5)]
    plain = compare(learned, HAND, {"f": FRONT}, 200)["cot_ratio_f"]
    runs = [{"best": 0.050}, {"best": 0.052}]  # two restarts 4% apart
    error = search_error([{"spread": 0.002, "runs": runs}, {"spread": 0.001, "runs": runs}])
    assert error == pytest.approx(0.04)
    wide = compare(learned, HAND, {"f": FRONT}, 200, search_error={"f": error})["cot_ratio_f"]
    assert wide["high"] == pytest.approx(plain["high"] / 0.96) and wide["low"] == plain["low"]
    assert wide["mean"] == plain["mean"] and wide["search_error"] == error
    assert search_error([{"gait": {}}]) is None, "a point searched before restarts were kept"
    assert plain["search_error"] is None


def test_seeds_outside_the_frontier_are_counted_not_dropped_silently():
    learned = [episodes(0.35, 0.08, seed=0), episodes(0.50, 0.1, seed=1)]
    ratio = compare(learned, HAND, {"f": FRONT}, 100)["cot_ratio_f"]
    assert ratio["outside"] == 1 and math.isnan(ratio["per_seed"][1])


def test_a_seed_within_the_tolerance_of_an_end_point_is_set_against_it():
    point = [episodes(0.36, 0.065, spread=0.0)]
    near = [episodes(0.352, 0.0585, spread=0.0), episodes(0.30, 0.05, spread=0.0)]
    ratio = compare(near, HAND, {"wave": point}, 100)["cot_ratio_wave"]
    assert ratio["per_seed"][0] == pytest.approx(0.9) and math.isnan(ratio["per_seed"][1])
    assert ratio["at_end"] == 1 and ratio["outside"] == 1


def test_the_reports_ratio_cells_redraw_the_frontier_where_its_points_have_episodes():
    from snake_trl.studies.tables import ratio_cell

    def point(eps):
        return {
            "speed_mps": float(np.mean([e["speed_mps"] for e in eps])),
            "cost_of_transport": float(np.mean([e["cost_of_transport"] for e in eps])),
            "episodes": eps,
        }

    records = [
        {**point(e), "episodes": e}
        for e in (episodes(0.35, 0.080, spread=0.001, seed=s) for s in range(5))
    ]
    loose = [point(episodes(0.30, 0.070, spread=0.1, seed=1)), point(episodes(0.40, 0.09))]
    boot = front_ratio(records, loose)
    bare = [{k: v for k, v in p.items() if k != "episodes"} for p in loose]
    assert front_ratio(records, bare) is None  # no episodes: the interval over seeds alone
    over_seeds = [float(x) for x in ratio_cell(records, bare).split("[")[1][:-2].split(", ")]
    assert boot["high"] - boot["low"] > 3 * (over_seeds[1] - over_seeds[0])
    assert (
        ratio_cell(records, loose) == f"{boot['mean']:.2f} [{boot['low']:.2f}, {boot['high']:.2f}]x"
    )
    # an equation gait's episodes are one gait over the starts
    assert front_ratio(episodes(0.35, 0.08, spread=0.05), loose)["per_seed"][0] > 0


def test_starts_must_match():
    with pytest.raises(ValueError, match="same starts"):
        compare([episodes(0.35, 0.08, starts=5)], HAND, {"f": FRONT})


def test_a_cache_that_does_not_parse_is_recomputed(tmp_path):
    path, calls = tmp_path / "c.json", []

    def compute():
        calls.append(1)
        return episodes(0.3, 0.07, starts=2)

    first = cached_episodes(path, {"k": 1}, compute)
    assert cached_episodes(path, {"k": 1}, compute) == first and len(calls) == 1
    path.write_text('{"key": ')
    assert cached_episodes(path, {"k": 1}, compute) == first and len(calls) == 2
    assert cached_episodes(path, {"k": 2}, compute) == first and len(calls) == 3


def test_with_few_seeds_the_interval_is_at_least_the_t_interval_over_them():
    from snake_trl.studies.stats import mean_ci

    learned = [
        episodes(0.35, cot, spread=0.001, seed=s) for s, cot in enumerate((0.07, 0.08, 0.09))
    ]
    ratio = compare(learned, HAND, {"f": FRONT}, 400)["cot_ratio_f"]
    t = mean_ci(ratio["per_seed"])  # three seeds: t(0.975, 2) = 4.3 standard errors
    assert ratio["low"] <= t["low"] and ratio["high"] >= t["high"]
    assert ratio["high"] - ratio["low"] == pytest.approx(t["high"] - t["low"], rel=0.05)


def test_seeds_warm_started_from_their_own_runs_are_one_configuration(tmp_path):
    from snake_trl.studies.matched import _configuration

    for seed in (0, 1):
        run = tmp_path / f"es__s{seed}"
        run.mkdir()
        init = {
            "checkpoint": f"earlier/es__s{seed}/last.pt",
            "sha256": str(seed),
            "parameters": [seed],
        }
        (run / "config.json").write_text(json.dumps({"seed": seed, "popsize": 6, "init": init}))
    a, b = (_configuration(tmp_path / f"es__s{s}") for s in (0, 1))
    assert a == b == {"popsize": 6, "init": "earlier"}


def test_a_seed_that_went_backwards_from_a_start_is_left_out_not_flattered():
    from snake_trl.studies.claims import matched_speed

    backwards = episodes(0.35, 0.080, seed=7)
    backwards[0]["cost_of_transport"] = math.inf
    learned = [backwards, episodes(0.35, 0.080, seed=8), episodes(0.35, 0.082, seed=9)]
    ratio = compare(learned, HAND, {"f": FRONT}, 200)["cot_ratio_f"]
    assert ratio["per_seed"][0] == math.inf and all(math.isfinite(r) for r in ratio["per_seed"][1:])
    v = matched_speed([math.inf, *ratio["per_seed"][1:]], "PPO", ratio)
    assert v.numbers["ratio"]["n"] == 2 and v.numbers["infinite"] == 1
    # one seed is no interval, whatever its starts say
    one = compare(learned[1:2], HAND, {"f": FRONT}, 200)["cot_ratio_f"]
    assert matched_speed(one["per_seed"], "PPO", one).verdict == "n too small"


def test_the_serpenoid_references_come_from_the_front_re_scored_on_the_selection_starts(
    monkeypatch,
):
    from snake_trl.sim.config import SnakeConfig
    from snake_trl.studies import matched

    def gait(omega, speed, cot, seed):
        return {"amplitude": 0.2, "omega": omega, "phase_offset": 0.4, "kind": "frontier"} | {
            "episodes": episodes(speed, cot, starts=20, seed=seed)
        }

    # on its 5 search starts omega 0.5 was on the front; on 20 starts omega 0.6 beats it
    played = {
        ("hand", 17): [gait(0.55, 0.3, 0.16, 0)],
        ("frontier", 17): [gait(0.5, 0.30, 0.090, 1), gait(0.6, 0.31, 0.080, 2)],
    }
    searched = [{"amplitude": 0.2, "omega": 0.5, "phase_offset": 0.4, "speed_mps": 0.3}]
    held_out = []
    from snake_trl.studies import records

    near = [
        {k: g[k] for k in ("amplitude", "omega", "phase_offset")} for g in played[("frontier", 17)]
    ]
    monkeypatch.setattr(records, "load_near_frontier", lambda n: near)
    monkeypatch.setattr(matched, "baseline_episodes", lambda *a: played)
    monkeypatch.setattr(records, "load_frontier", lambda n: searched)
    monkeypatch.setattr(matched, "load_wave_frontier", lambda n, path=None: [])
    monkeypatch.setattr(
        matched,
        "gait_starts",
        lambda config, g, starts, cache: held_out.append(g["omega"]) or episodes(0.3, 0.1),
    )
    refs = matched.references(SnakeConfig(num_joints=17), [0.31], cache=None)
    assert refs["selection"]["serpenoid"] == [played[("frontier", 17)][1]["episodes"]]
    assert held_out == [0.55, 0.6], "the held-out starts play the hand-tuned gait and omega 0.6"
    played.pop(("frontier", 17))  # not re-scored: the searched front serves
    held_out.clear()
    refs = matched.references(SnakeConfig(num_joints=17), [0.31], cache=None)
    assert held_out == [0.5, 0.55, 0.5], "omega 0.5 on both start sets, and the hand-tuned gait"
    assert len(refs["held_out"]["serpenoid"]) == 1


def test_the_seed_studys_held_out_check_plays_every_gait_on_the_held_out_starts(monkeypatch):
    from snake_trl.studies import matched
    from snake_trl.studies.tables import held_out_table

    front = [
        {"amplitude": a, "omega": w, "phase_offset": 0.5, "speed_mps": v}
        for a, w, v in ((0.1, 0.3, 0.2), (0.1, 0.5, 0.30), (0.1, 0.7, 0.40), (0.1, 0.9, 0.6))
    ]
    played = []

    def policy(run, seeds, cache):
        played.append(("policy", run, tuple(seeds)))
        return episodes(0.35, 0.16 if str(run).startswith("ppo") else 0.08, seed=int(run[-1]))

    def gait(config, g, seeds, cache):
        played.append(("gait", g["omega"], tuple(seeds)))
        speed = {0.3: 0.2, 0.5: 0.30, 0.7: 0.40, 0.9: 0.6, 0.48: 0.30}[g["omega"]]
        return episodes(speed, {0.48: 0.16}.get(g["omega"], 0.2 * speed + 0.01), starts=10)

    monkeypatch.setattr(matched, "policy_starts", policy)
    monkeypatch.setattr(matched, "gait_starts", gait)
    hand = {"amplitude": 0.2, "omega": 0.48, "phase_offset": 0.4}
    runs = {"PPO": ["ppo0", "ppo1", "ppo2"], "TRPO": ["trpo0", "trpo1", "trpo2"], "X": []}
    out = matched.held_out_check(runs, hand, front, None, "cache")
    assert set(out) == {"PPO", "TRPO"}  # a label without runs has no row
    assert {seeds for *_, seeds in played} == {tuple(matched.HELD_OUT_STARTS)}
    # the front's gaits around the seeds' 0.35 m/s, not the one at 0.2 or 0.6 m/s
    assert sorted(w for kind, w, _ in played if kind == "gait") == [0.48, 0.5, 0.7]
    ppo, trpo = out["PPO"]["cot_ratio_serpenoid"], out["TRPO"]["cot_ratio_serpenoid"]
    assert ppo["mean"] == pytest.approx(2.0, rel=0.02) and trpo["mean"] == pytest.approx(
        1.0, rel=0.02
    )
    assert out["PPO"]["power_ratio"]["mean"] == pytest.approx(1.0, rel=0.03)

    class Study:
        held_out = out

    table = "\n".join(held_out_table(Study))
    assert "held-out starts 1000-1019" in table and "| PPO | 3 |" in table
    assert "| 2.00 [" in table and "| 1.00 [" in table  # the CoT ratios, as the README quotes
    assert held_out_table(type("Empty", (), {"held_out": {}})) == []
    # a seed beyond the front's speeds is counted in the cell; with no front there is no ratio
    runs["PPO"].append("ppo9")
    fast = episodes(0.9, 0.3, seed=9)
    monkeypatch.setattr(
        matched, "policy_starts", lambda r, s, c: fast if r == "ppo9" else policy(r, s, c)
    )
    Study.held_out = matched.held_out_check(runs, hand, front, None, "cache")
    assert Study.held_out["PPO"]["cot_ratio_serpenoid"]["outside"] == 1
    assert "x (1 outside its speeds) |" in "\n".join(held_out_table(Study))
    Study.held_out = matched.held_out_check(runs, hand, [], None, "cache")
    assert "cot_ratio_serpenoid" not in Study.held_out["PPO"]
    assert "outside the frontier's speeds |" in "\n".join(held_out_table(Study))


def test_gaits_played_in_parallel_come_back_in_order_and_cached(tmp_path, monkeypatch):
    from snake_trl.sim.config import SnakeConfig
    from snake_trl.studies import matched, scores

    config = SnakeConfig(num_joints=5, max_episode_steps=20)  # a short episode a start
    tasks = [
        ({"amplitude": 0.3, "omega": w, "phase_offset": 0.4}, range(k, k + 2))
        for k, w in enumerate((0.5, 1.0, 1.5))
    ]
    parallel = matched.play_gaits(config, tasks, tmp_path / "a", jobs=2)
    serial = matched.play_gaits(config, tasks, tmp_path / "b")
    same = json.dumps(parallel) == json.dumps(serial)  # NaN times: no target in 20 steps
    assert same, "each gait's episodes in the order of the tasks"
    assert len({e["speed_mps"] for s in serial for e in s}) == 6, "every episode its own"
    monkeypatch.setattr(scores, "serpenoid_starts", lambda *a: pytest.fail("played again"))
    again = matched.play_gaits(config, tasks, tmp_path / "a")
    assert json.dumps(again) == json.dumps(parallel), "read back"


@pytest.mark.slow
def test_the_study_plays_every_seed_and_residual_base_once_and_chooses_on_selection_starts(
    tmp_path, monkeypatch
):
    """`recipes/matched_speed.py` end to end on two tiny residual seeds: both start sets, the
    equation gait the residual corrects beside them, the wave gaits alone, the choice on the
    selection starts, and a re-run that plays nothing again. The equation gaits are faked (a
    17-joint episode is seconds); the policies are played."""
    from conftest import run_script
    from snake_trl.recipes import matched_speed

    from snake_trl import SnakeConfig
    from snake_trl.studies import matched

    sweep = tmp_path / "sweep"
    for seed in (0, 1):
        run_script(
            "ppo_snake.py",
            "env.preset=energy_residual",
            "env.overrides.num_joints=5",
            "env.overrides.max_episode_steps=20",
            "env.num_workers=1",
            "env.num_envs=4",
            "collector.frames_per_batch=64",
            "collector.total_frames=64",
            "loss.epochs=1",
            "loss.mini_batch_size=64",
            "logger.progress_bar=false",
            f"seed={seed}",
            f"logger.run_dir={sweep / f'ppo_snake__energy_residual__s{seed}'}",
        )
    gaits = tmp_path / "baselines" / "gaits"
    gaits.mkdir(parents=True)
    hand = {"kind": "hand", "num_joints": 17, "amplitude": 0.2, "omega": 0.48}
    hand |= {"phase_offset": 0.4, "starts": 20, "reset_noise": 0.05}
    (gaits / "hand__n17.json").write_text(
        json.dumps(hand | {"episodes": episodes(0.3, 0.16, starts=20)})
    )
    played = []

    def play(config, tasks, cache, jobs=1):
        played.extend((t[0]["omega"], t[1][0]) for t in tasks)
        return [episodes(0.02 * (1 + g["omega"]), 2.0, starts=len(s)) for g, s in tasks]

    monkeypatch.setattr(matched, "play_gaits", play)
    out = tmp_path / "out"
    args = [str(sweep), "--out", str(out), "--jobs", "1", "--baselines", str(gaits.parent)]
    matched_speed.main(args)
    summary = json.loads((out / "summary.json").read_text())
    rows = summary["configurations"]
    name = "sweep/ppo_snake__energy_residual"
    assert rows[name]["held_out"]["seeds"] == 2 and rows[name]["selection"]["starts"] == 20
    base = rows[f"{name}: its equation gait, zero correction"]
    assert base["held_out"]["seeds"] == 1
    omega = SnakeConfig.from_preset("energy_residual").omega  # its gait, on both start sets
    assert {(omega, 0), (omega, 1000)} <= set(played)
    assert sum(k.startswith("wave gait at ") for k in rows) == len(matched.load_wave_frontier(17))
    assert summary["chosen"]["configuration"] == name
    assert summary["chosen"]["run"].endswith(("__s0", "__s1"))
    for figure in ("table.md", "matched_speed.png", "learning_curves.png"):
        assert (out / figure).stat().st_size > 0, figure
    cached = sorted((out / "scores").iterdir())
    assert len(cached) == 2 * 2, "two seeds over two start sets"
    stamps = [p.stat().st_mtime_ns for p in cached]
    matched_speed.main(args)
    assert [p.stat().st_mtime_ns for p in cached] == stamps, "unchanged runs are not re-played"
    # another wave frontier file (an interim one): its points are the references, and said so
    data = json.loads(preset_folder().joinpath("wave_frontier.json").read_text())
    data["17"] = {"0.35": data["17"]["0.35"]}
    (tmp_path / "front.json").write_text(json.dumps(data))
    matched_speed.main([*args, "--wave-frontier", str(tmp_path / "front.json")])
    rows = json.loads((out / "summary.json").read_text())["configurations"]
    assert [k for k in rows if k.startswith("wave gait at ")] == [
        "wave gait at 0.35 m/s, no learning"
    ]
    assert f"The wave frontier is {tmp_path / 'front.json'}'s." in (out / "table.md").read_text()


@pytest.mark.parametrize(
    "text",
    [
        "{",
        "[1, 2, 3]",
        '{"17": [1, 2]}',
        '{"17": {"0.35": {"target_speed": 0.35, "gait": {"amplitude": 0.1}}}}',
    ],
)
def test_a_wave_frontier_file_that_is_no_frontier_is_refused_before_any_work(tmp_path, text):
    from conftest import run_in_process

    (tmp_path / "front.json").write_text(text)
    (tmp_path / "sweep").mkdir()
    proc = run_in_process(
        "matched_speed.py",
        str(tmp_path / "sweep"),
        "--out",
        str(tmp_path / "o"),
        "--wave-frontier",
        str(tmp_path / "front.json"),
    )
    assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
    said = proc.stderr.strip().splitlines()[-1]
    assert "--wave-frontier: wave frontier" in said
    assert "is not readable JSON" in said or "accepted: a" in said, said
    assert not (tmp_path / "o").exists()

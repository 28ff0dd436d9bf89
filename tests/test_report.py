import json
import math
from pathlib import Path

import numpy as np
import pytest
from conftest import run_script

from snake_trl.studies.stats import (
    holm,
    linear_trend,
    mean_ci,
    proportion_ci,
    ratio_ci,
    spread_p,
    welch_diff,
    welch_p,
)


def test_mean_ci_matches_a_hand_computed_example():
    # 1..5: mean 3, s = sqrt(2.5) = 1.5811, se = s / sqrt(5) = 0.70711, t(0.975, 4) = 2.776445
    ci = mean_ci([1, 2, 3, 4, 5])
    assert ci["n"] == 5 and ci["mean"] == 3.0
    assert ci["std"] == pytest.approx(1.5811388, rel=1e-7)
    assert ci["half_width"] == pytest.approx(2.776445 * 0.7071068, rel=1e-6)
    assert (ci["low"], ci["high"]) == pytest.approx((1.036757, 4.963243), rel=1e-6)


def test_mean_ci_drops_nan_and_needs_two_values():
    assert mean_ci([2.0, math.nan, 4.0])["n"] == 2
    single = mean_ci([7.0, math.nan])
    assert single["mean"] == 7.0 and math.isnan(single["low"])
    with pytest.raises(ValueError, match=r"confidence=1.5 is out of range; accepted: \(0, 1\)"):
        mean_ci([1, 2], confidence=1.5)


def test_proportion_ci_is_wilson():
    # Wilson 95% for 10/10: low = n / (n + z^2) = 10 / 13.8415 = 0.72247
    ci = proportion_ci(10, 10)
    assert ci["mean"] == 1.0 and ci["high"] == 1.0
    assert ci["low"] == pytest.approx(10 / (10 + 1.959964**2), rel=1e-5)
    with pytest.raises(ValueError, match="successes=3, trials=2"):
        proportion_ci(3, 2)


def test_spread_p():
    # deviations from the median are |x - 2| = 1, 0, 1 on both sides: no difference at all
    assert spread_p([1, 2, 3], [11, 12, 13]) == pytest.approx(1.0)
    tight, wide = [10.0, 10.1, 9.9, 10.05, 9.95], [10.0, 20.0, 0.0, 15.0, 5.0]
    assert spread_p(tight, wide) < 0.05 < spread_p(tight, [10.0, 10.2, 9.8, 10.1, 9.9])
    assert math.isnan(spread_p([1.0, math.nan], [2, 3]))


def test_welch_p():
    assert welch_p([1, 2, 3], [1, 2, 3]) == pytest.approx(1.0)
    assert welch_p([1, 2, 3], [11, 12, 13]) < 1e-3
    assert math.isnan(welch_p([1], [2, 3]))


def test_ratio_ci_carries_the_denominators_uncertainty():
    rng = np.random.default_rng(3)
    learned, hand = rng.normal(0.68, 0.03, 10), rng.normal(0.30, 0.02, 20)
    r = ratio_ci(learned, hand)
    assert r["ratio"] == pytest.approx(learned.mean() / hand.mean())
    assert r["low"] < r["ratio"] < r["high"]

    def welch_width(a, b):  # the difference's interval over the denominator's mean
        d = welch_diff(a, b)
        return (d["high"] - d["low"]) / np.mean(b)

    # at a ratio above 1 the denominator's spread counts R^2 times: wider than Welch over it
    assert r["high"] - r["low"] > welch_width(learned, hand)
    # at a ratio of 1 the two agree
    other = rng.permutation(hand)[:12]
    other += hand.mean() - other.mean()  # the same mean
    same = ratio_ci(other, hand)
    assert same["high"] - same["low"] == pytest.approx(welch_width(other, hand), rel=1e-6)
    # a denominator with no spread leaves only the numerator's: narrower
    narrow = ratio_ci(learned, np.full(20, hand.mean()))
    assert narrow["high"] - narrow["low"] < r["high"] - r["low"]
    assert math.isnan(ratio_ci([1.0], [1.0, 2.0])["low"])


def test_holm():
    # sorted 0.01, 0.03, 0.04 -> 3 * 0.01, 2 * 0.03, max(0.06, 1 * 0.04); NaN is not a test
    adjusted = holm([0.01, 0.04, math.nan, 0.03])
    assert adjusted[0] == pytest.approx(0.03) and math.isnan(adjusted[2])
    assert adjusted[1] == pytest.approx(0.06) and adjusted[3] == pytest.approx(0.06)
    assert holm([0.6, 0.9]) == [1.0, 1.0]


def test_linear_trend():
    # slope = Sxy / Sxx = 4 / 5; residuals -0.3, 0.9, -0.9, 0.3: se = sqrt(1.8 / 2 / 5);
    # t = 0.8 / se = 1.886 on 2 df, whose two-sided p is 1 - t / sqrt(t^2 + 2) = 0.2
    trend = linear_trend([0, 1, 2, 3], [0, 2, 1, 3])
    half = 4.302653 * math.sqrt(0.18)
    assert trend["slope"] == pytest.approx(0.8) and trend["n"] == 4
    assert trend["high"] == pytest.approx(0.8 + half, rel=1e-5)
    assert trend["p"] == pytest.approx(0.2)
    assert math.isnan(linear_trend([0, 1, math.nan], [1, 2, 3])["slope"])
    with pytest.raises(ValueError, match="confidence=1.5"):
        linear_trend([0, 1, 2], [0, 1, 2], confidence=1.5)


STARTS = 4


def _episodes(time_s, power_w, reached=True, omega=(1.0, 1.0), spread=0.0):
    """`STARTS` episodes of a gait on the paper's body (18 spheres of 1 kg, a 10 m target)."""
    out = []
    for k in range(STARTS):
        t, w = time_s + spread * (k - 1.5), power_w + spread * (k - 1.5)
        out.append(
            {
                "reached": reached,
                "time_to_target_s": t if reached else math.nan,
                "speed_mps": 10 / t,
                "mean_power_w": w / 3,
                "mean_abs_power_w": w,
                "cost_of_transport": w * t / (18 * 9.81 * 10),
                "action_early": [omega[0]],
                "action_late": [omega[1]],
            }
        )
    return out


def _fake_run(root, cache, recipe, seed, time_s, power_w, num_joints=None, preset="paper", **kw):
    """A finished sweep run whose final policy's scores over the starts are already cached."""
    import torch

    from snake_trl import GYM_ID, SnakeConfig
    from snake_trl.sim.starts import RESET_NOISE
    from snake_trl.studies.gaitfit import SHAPE_STARTS, WINDOW_PERIODS
    from snake_trl.studies.scores import sha256

    joints = "" if num_joints is None else f"__n{num_joints:02d}"
    run = root / f"{recipe}__{preset}{joints}__s{seed}"
    scalars = run / "logs" / "scalars"
    for sub in ("train", "charts"):
        (scalars / sub).mkdir(parents=True)
    frames = np.arange(2000, 100_001, 2000)
    returns = 100 * (1 - np.exp(-frames / 20_000)) + seed
    np.savetxt(scalars / "train/episode_return.csv", np.c_[frames, returns], delimiter=",")
    np.savetxt(scalars / "charts/collect_s.csv", np.c_[frames, np.full(50, 10.0)], delimiter=",")
    np.savetxt(scalars / "charts/update_s.csv", np.c_[frames, np.full(50, 1.0)], delimiter=",")
    (run / "eval.json").write_text(json.dumps({"frames": 100_000, "summary": {}}))
    spec = {"recipe": recipe, "preset": preset, "seed": seed, "num_joints": num_joints}
    attempts = [{"status": "failed", "seconds": 100}, {"status": "ok", "seconds": 500}]
    status = {"status": "ok", "spec": spec, "seconds": 500, "attempts": attempts}
    (run / "status.json").write_text(json.dumps(status))
    mode = "serpenoid" if preset == "paper_serpenoid" else "omega"
    env = SnakeConfig(num_joints=num_joints or 17, action_mode=mode).to_dict()
    label = {"ppo_snake": "PPO", "trpo_snake": "TRPO"}[recipe]
    torch.save({"actor": {}, "env_kwargs": env, "label": label}, run / "last.pt")
    scores = {"sha256": sha256(run / "last.pt"), "env": GYM_ID, "reset_noise": RESET_NOISE}
    scores["episodes"] = _episodes(time_s, power_w, **kw)
    cache.mkdir(parents=True, exist_ok=True)
    (cache / f"{root.name}__{run.name}.json").write_text(json.dumps(scores))
    # from the straight start it trained on: one episode, a second sooner
    straight = {**scores, "reset_noise": 0.0, "episodes": _episodes(time_s - 1, power_w, **kw)[:1]}
    (cache / f"{root.name}__{run.name}_noise0.json").write_text(json.dumps(straight))
    start = {"r2": 0.7 + seed / 100, "lag_rms": 0.6, "phi": 0.4, "omegas": [1.0]}  # its shape
    shape = {"r2": start["r2"], "lag_rms": 0.6, "phi": 0.4, "starts": [start] * len(SHAPE_STARTS)}
    key = {
        "sha256": scores["sha256"],
        "reset_noise": RESET_NOISE,
        "starts": list(SHAPE_STARTS),
        "window_periods": WINDOW_PERIODS,
    }
    shaped = {"key": key, "shape": shape}
    (cache / f"{root.name}__{run.name}__shape.json").write_text(json.dumps(shaped))


def _gait(folder, kind, n, omega, time_s, power_w, reached=True):
    data = {"kind": kind, "num_joints": n, "amplitude": 0.2, "omega": omega}
    data.update(phase_offset=0.4, starts=STARTS, reset_noise=0.05)
    data["episodes"] = _episodes(time_s, power_w, reached=reached, spread=0.2)
    (folder / f"{kind}__n{n:02d}__{omega}.json").write_text(json.dumps(data))


@pytest.mark.slow
def test_report_is_rendered_from_run_directories(tmp_path):
    out, report = tmp_path / "report", tmp_path / "REPORT.md"
    cache = out / "scores"
    sweep = tmp_path / "paper_seeds"
    for seed, (t, w) in enumerate([(13.0, 40.0), (14.0, 41.0), (15.0, 39.0)]):
        _fake_run(sweep, cache, "ppo_snake", seed, t, w, omega=(1.0, 1.0 + seed / 10))
    for seed, (t, w) in enumerate([(10.0, 46.0), (10.5, 47.0), (11.0, 45.0)]):
        _fake_run(sweep, cache, "trpo_snake", seed, t, w, omega=(1.8, 1.5 - seed / 20))
    (sweep / "ppo_snake__paper__s9").mkdir()  # unfinished: no status, ignored
    joints = tmp_path / "joints"
    for seed in (0, 1):
        _fake_run(joints, cache, "ppo_snake", seed, 20.0, 10.0 + seed, num_joints=10)
    modes = tmp_path / "modes"
    for seed, t in enumerate((30.0, 32.0)):
        _fake_run(modes, cache, "ppo_snake", seed, t, 20.0, preset="paper_serpenoid")
    baselines = tmp_path / "baselines"
    (baselines / "gaits").mkdir(parents=True)
    for n in (10, 17):
        _gait(baselines / "gaits", "hand", n, 0.48, 33.0, 10.0)
        _gait(baselines / "gaits", "efficient", n, 0.4, 38.0, 4.0, reached=n == 17)
    _gait(baselines / "gaits", "fastest", 17, 2.0, 10.6, 55.0)
    for omega, t, w in ((1.0, 16.0, 30.0), (1.7, 11.0, 35.0)):
        _gait(baselines / "gaits", "omega", 17, omega, t, w)
    from snake_trl import SnakeConfig
    from snake_trl.studies.gaitfit import constant_returns_key

    # the constant omegas on the training env, best 1.6 rad/s at 90 (the runs' late returns
    # are about 99 to 101): PPO's returns approach it
    config = SnakeConfig(action_mode="omega")
    constant = [
        {"omega": w, "episode_return": r, "episode_steps": 400, "speed_mps": 0.7, "reached": True}
        for w, r in ((0.5, 50.0), (1.6, 90.0))
    ]
    cached = {"key": constant_returns_key(config), "episodes": constant}
    (cache / "constant_n17_omega.json").write_text(json.dumps(cached))
    readme = tmp_path / "README.md"
    readme.write_text(
        "# x\n\n<!-- results: made by python recipes/report.py -->\nold\n<!-- /results -->\nend\n"
    )
    run_script(
        "report.py",
        *("--seeds-sweep", str(sweep), "--joints-sweep", str(joints)),
        *("--modes-sweep", str(modes), "--baselines", str(baselines)),
        *("--starts", str(STARTS), "--out", str(out), "--report", str(report)),
        *("--readme", str(readme), "--no-trajectories", "--no-held-out"),
    )
    assert not (out / "held_out.json").exists()
    results = readme.read_text()
    assert results.startswith("# x\n\n<!-- results") and results.endswith(
        "<!-- /results -->\nend\n"
    )
    assert "old" not in results and "| PPO | 3 | 14.00 [11.52, 16.48] |" in results
    assert "| TRPO | 3 |" in results and "| PPO, serpenoid mode | 2 |" in results
    assert "| hand-tuned serpenoid (omega 0.48) | 4 | 33.00 [" in results
    assert "The starts are 0-3, the first of the baselines' starts 0-19 on which" in results
    text = report.read_text()
    assert "Seed study: PPO 3, TRPO 3 finished runs." in text
    # each seed from its straight training start: 12, 13 and 14 s
    assert "| PPO, from the straight start | 3 | 100% [44%, 100%] | 13.00 [10.52, 15.48] |" in text
    # PPO's per-seed times 13, 14, 15: mean 14, half width t(0.975, 2) * 1 / sqrt(3) = 2.484
    assert "| PPO | 3 | 100% [44%, 100%] | 14.00 [11.52, 16.48] |" in text
    # the hand-tuned gait over its starts: 32.7, 32.9, 33.1, 33.3 s
    assert (
        "| hand-tuned serpenoid (A 0.200, omega 0.480, phi 0.400) | 4 | 100% [51%, 100%] |" in text
    )
    verdicts = {
        row.split(" | ")[0][2:]: row.split(" | ")[3]
        for row in text.splitlines()
        if row.startswith("| ") and len(row.split(" | ")) == 5
    }
    assert (
        verdicts["PPO is 7.5% faster than the equation controller"]
        == "faster: yes; 7.5%: excluded; 16.7%: excluded"
    )
    assert verdicts["PPO uses less power than the equation controller (absolute)"] == "no"
    # the fits' 0.60, 0.61, 0.62 of the variance: significantly short of a serpenoid's 90%
    assert verdicts["PPO's gait is a serpenoid (a travelling sinusoid)"] == "no"
    # TRPO 3.5 s sooner (interval [-5.6, -1.4]) at 6 W more: the paper's direction, significantly
    assert verdicts["TRPO arrives sooner but uses more power than PPO"] == "yes"
    # TRPO's omega falls from 1.8 to 1.5, 1.45, 1.4 over an episode: it decelerates
    assert verdicts["(ours) TRPO accelerates its frequency during an episode"] == "no"
    assert verdicts["(ours) PPO accelerates its frequency during an episode"] == "not shown"
    # the fake curves rise by about 1.9 over the last fifth, inside a 5% margin of the curve's
    # range (about 4.3): converged
    assert verdicts["PPO converges within 100k frames"] == "yes"
    assert (
        verdicts["PPO's returns approach the best a constant gait gets (the paper: 100)"] == "yes"
    )
    assert "## At matched speed" in text and "| PPO | 3 | 0.717 [" in text
    # constant omega 1.7: 11 s at 35 W against PPO's 14 s at 40 W, both intervals clear of PPO's
    assert "| 1.70 | 100% [51%, 100%] |" in text and "on all three: 1.70 rad/s" in text
    assert "## Joint count, 10 to 17 (Fig. 8)" in text
    # q_average at 10 joints: signed 10/3 and 11/3 W over 10 joints
    assert "| 10 | 2 | 0.350 [" in text
    # the 10-joint optimized gait reaches from none of its 4 starts (Wilson: 0% to 49%)
    (row,) = [line for line in text.splitlines() if line.startswith("| 10 | 2 | 0.350 [")]
    assert row.split(" | ")[6] == "0% [0%, 49%]"
    assert "| serpenoid | 2 |" in text and "| omega | 3 |" in text
    # serpenoid mode at 0.31-0.33 m/s and CoT 0.34-0.36: far above the frontier at that speed
    (row,) = [line for line in text.splitlines() if line.startswith("| serpenoid | 2 |")]
    assert row.endswith("x |") and float(row.split(" | ")[-1].split()[0]) > 2
    # compute: 3 + 3 + 2 + 2 distinct runs of two attempts, 600 s each
    assert "10 runs, 20 attempts in all" in text and "1.67 h of run wall-clock" in text
    assert "trajectories_ppo.png" not in text  # --no-trajectories: no figure, and no link to one
    for name in ("reward_curves.png", "speed_cot.png", "joints.png", "action_modes.png"):
        assert (out / name).stat().st_size > 10_000
    assert len((out / "runs.csv").read_text().splitlines()) == 1 + 3 + 3 + 2 + 2
    assert len((out / "baselines.csv").read_text().splitlines()) == 1 + 7


def test_fmt_ci_says_when_there_is_no_interval():
    from snake_trl.studies.stats import fmt_ci

    assert fmt_ci(mean_ci([1.0, 2.0, 3.0])) == "2.00 [-0.48, 4.48]"
    assert fmt_ci(mean_ci([1.5])) == "1.50 (n=1)"
    assert fmt_ci(mean_ci([math.nan])) == "–"
    assert fmt_ci(mean_ci([1.0, 2.0, 3.0]), unit="x") == "2.00 [-0.48, 4.48]x"
    too_few = "2.00x (n=3, too few for an interval)"
    assert fmt_ci(mean_ci([1.0, 2.0, 3.0]), positive=True, unit="x") == too_few
    assert fmt_ci(mean_ci([1.5]), unit="x") == "1.50x (n=1)"


def test_the_rescored_frontier_is_a_pareto_front_of_the_gaits_that_always_reach():
    from snake_trl.studies.records import rescored_front

    def gait(omega, time_s, power_w, reached=True):
        g = {"amplitude": 0.2, "omega": omega, "phase_offset": 0.4}
        return g | {"episodes": _episodes(time_s, power_w, reached=reached)}

    # 1.0 is slower and cheaper per metre than 1.5; 1.2 is beaten by 1.0 on both; 2.0 misses
    gaits = [gait(1.0, 20.0, 10.0), gait(1.2, 21.0, 12.0), gait(1.5, 12.0, 30.0)]
    gaits.append(gait(2.0, 10.0, 5.0, reached=False))
    near = [{k: g[k] for k in ("amplitude", "omega", "phase_offset")} for g in gaits]
    front = rescored_front({("frontier", 17): gaits}, near=near)
    assert [p["omega"] for p in front] == [1.0, 1.5]
    assert rescored_front({}) == []
    # a gait the frontier file lists as near that was not re-scored: no front, and a warning
    with pytest.warns(UserWarning, match="1 of the 5 gaits near the 17-joint frontier"):
        partial = [*near, {"amplitude": 0.3, "omega": 1.1, "phase_offset": 0.4}]
        assert rescored_front({("frontier", 17): gaits}, near=partial) == []
    # a re-scored gait the file no longer lists (a stale file) is left out
    front = rescored_front({("frontier", 17): gaits}, near=near[1:])
    assert [p["omega"] for p in front] == [1.2, 1.5]


def test_the_readme_results_table_is_replaced_between_its_markers():
    from snake_trl.studies.tables import README_MARKERS, with_results

    start, end = README_MARKERS
    readme = f"intro\n{start}\nold table\n{end}\noutro\n"
    assert with_results(readme, "| new |\n") == f"intro\n{start}\n| new |\n{end}\noutro\n"
    for broken in (
        "intro\n",
        f"{start}\n{start}\n{end}\n",
        f"{start}\nno end\n",
        f"{end}\n{start}\n",
    ):
        with pytest.raises(ValueError, match="the README needs one"):
            with_results(broken, "| new |\n")


def test_the_report_says_which_planned_sweep_runs_have_not_finished():
    from snake_trl.studies.paper import PLANNED_JOINTS, PLANNED_MODES
    from snake_trl.studies.records import Study
    from snake_trl.studies.report import pending_note

    joints = {n: [{}] * 3 for n in PLANNED_JOINTS}
    modes = {m: [{}] * 3 for m in PLANNED_MODES}
    assert pending_note(Study({}, {}, joints=joints, modes=modes)) == []
    joints[7], modes["serpenoid"] = [{}], [{}] * 4  # a fourth seed does not make up for 7
    del modes["joints"]
    text = "\n".join(pending_note(Study({}, {}, joints=joints, modes=modes)))
    assert "joint-count sweep is not finished**: 40 of 42 planned runs" in text
    assert "where fewer than 3: 7 (1))" in text
    assert "action-mode sweep is not finished**: 15 of 18 planned runs" in text
    assert "joints (0)" in text and "serpenoid (4)" not in text


def test_a_ratio_to_the_frontier_says_how_many_seeds_it_rests_on():
    from snake_trl.studies.tables import ratio_cell as _ratio_cell

    front = [
        {"speed_mps": 0.3, "cost_of_transport": 0.1},
        {"speed_mps": 0.5, "cost_of_transport": 0.2},
    ]
    seeds = [{"speed_mps": v, "cost_of_transport": 0.3} for v in (0.3, 0.4, 0.5, 0.6)]
    # ratios 3, 2 and 1.5 (mean 2.17); 0.6 m/s is beyond the frontier's fastest gait
    cell = _ratio_cell(seeds, front)
    assert cell.startswith("2.17 [") and cell.endswith("]x (3 of 4 inside the frontier's speeds)")
    assert _ratio_cell(seeds[:3], front).endswith("]x")
    assert _ratio_cell(seeds[3:], front) == "outside the frontier's speeds"


def test_a_label_the_paper_does_not_name_appears_in_the_report(tmp_path, monkeypatch):
    from snake_trl.sim.keys import GAIT_METRICS
    from snake_trl.studies import records
    from snake_trl.studies.report import final_metrics_section

    def record(run, cache, starts, reset_noise=0.05):  # a record, without playing its policy
        metrics = {key: 0.5 for key in GAIT_METRICS}
        return {"label": run.name.split("__")[0], "reach_rate": 1.0, "frames": 10, **metrics}

    for name in ("SAC__s0", "PPO__s0"):
        (tmp_path / "seeds" / name).mkdir(parents=True)
    monkeypatch.setattr(records, "finished_runs", lambda sweep: sorted(Path(sweep).iterdir()))
    monkeypatch.setattr(records, "run_record", record)
    monkeypatch.setattr(records, "run_shape", lambda run, cache: {"r2": 0.5, "lag_rms": 0.5})
    monkeypatch.setattr(records, "training_env", lambda run: {"action_mode": "joints"})
    monkeypatch.setattr(records, "baseline_episodes", lambda folder, starts: {})
    monkeypatch.setattr(records, "load_frontier", lambda n: [])
    study = records.load_study(tmp_path / "seeds", tmp_path, tmp_path, 20)
    assert list(study.runs) == ["PPO", "TRPO", "SAC"]
    assert [r["label"] for r in study.records["SAC"]] == ["SAC"]
    rows = [line.split(" | ")[:2] for line in final_metrics_section(study)]
    assert ["| SAC", "1"] in rows and ["| PPO", "1"] in rows and ["| TRPO", "1"] not in rows


def test_the_report_sets_each_wave_frontier_point_against_the_serpenoid_frontier():
    from snake_trl.studies.records import Study
    from snake_trl.studies.tables import wave_frontier_section

    spread = {"cost_of_transport_std": 0.003, "starts": 5}
    front = [
        {"speed_mps": 0.3, "cost_of_transport": 0.08, **spread},
        {"speed_mps": 0.5, "cost_of_transport": 0.1, **spread},
    ]
    scores = {"speed_mps": 0.4, "speed_mps_std": 0.01, "cost_of_transport": 0.072, "starts": 20}
    scores["cost_of_transport_std"] = 0.002
    point = {"target_speed": 0.4, "generations": 7, "stopped": "its rule", "report": scores}
    point["held_out"] = scores
    assert wave_frontier_section(Study({}, {}, front=front)) == []
    lines = wave_frontier_section(Study({}, {}, front=front, wave_front=[point]))
    row = next(line for line in lines if line.startswith("| 0.40 |"))
    assert "| 0.0900 | 0.800 [0.7" in row  # the serpenoid frontier at 0.4 m/s, and 0.072 / 0.09
    # another body's wave points are set against its serpenoid frontier on the search starts
    searched = {**scores, "cost_of_transport": 0.081}
    other = {**point, "search": searched}
    fast = {**other, "target_speed": 0.6, "search": {**searched, "speed_mps": 0.6}}
    study = Study(
        {}, {}, front=front, wave_front=[point], other_wave_fronts={10: ([other, fast], front)}
    )
    lines = wave_frontier_section(study)
    assert any(line.startswith("On 10 joints") for line in lines)
    rows = [line for line in lines if line.startswith(("| 0.40 |", "| 0.60 |"))]
    assert len(rows) == 3 and "| 0.0900 | 0.900 [0.8" in rows[1]  # 0.081 / 0.09 on starts 0-4
    assert "| outside its speeds | – |" in rows[2]


def test_the_report_says_whether_another_body_s_serpenoid_search_met_its_rule(monkeypatch):
    from snake_trl.studies import tables
    from snake_trl.studies.records import Study

    front = [{"speed_mps": 0.3, "cost_of_transport": 0.08}]
    study = Study({}, {}, front=front, other_wave_fronts={10: ([], front)})
    for converged, said in (
        (True, "its search met its stopping rule"),
        (False, "stopped at its trial cap (600 finished trials)"),
        (None, "searched without a stopping rule"),  # a frontier file from before the rule
    ):
        entry = {"trials": 600} if converged is None else {"converged": converged, "trials": 600}
        monkeypatch.setattr(tables, "frontier_data", lambda e=entry: {"10": e})
        (note,) = [line for line in tables.wave_frontier_section(study) if "On 10" in line]
        assert said in note


def test_a_replay_check_sees_a_moved_episode_and_its_effect_on_the_mean():
    from snake_trl.recipes.replay_check import compare_run

    cached = {"episodes": _episodes(14.0, 40.0, spread=0.2)}
    same = compare_run(cached, [dict(e) for e in cached["episodes"]])
    assert all(
        c == {"identical": 1.0, "largest_episode_change": 0.0, "mean_change": 0.0}
        for c in same.values()
    )
    moved = [dict(e) for e in cached["episodes"]]
    moved[0]["time_to_target_s"] *= 1.1  # one episode of the four 10% slower
    change = compare_run(cached, moved)["time_to_target_s"]
    assert change["identical"] == 0.75
    assert change["largest_episode_change"] == pytest.approx(0.1)
    assert change["mean_change"] == pytest.approx(0.1 * moved[0]["time_to_target_s"] / 1.1 / 56)


def test_the_learned_gait_against_the_wave_frontier_has_verdicts_that_can_go_either_way():
    from snake_trl.studies.tables import learned_below_wave

    def ratio(mean, low, high):
        return {"mean": mean, "low": low, "high": high, "per_seed": [mean] * 5}

    held = {
        "cot_ratio_wave": ratio(0.96, 0.93, 0.997),
        "cot_ratio_serpenoid": ratio(0.80, 0.75, 0.83),
        "time_ratio": ratio(0.83, 0.81, 0.85),
        "power_ratio": ratio(0.47, 0.45, 0.48),
    }
    summary = {"chosen": {"configuration": "es"}, "configurations": {"es": {"held_out": held}}}
    (text,) = learned_below_wave(summary)
    assert "0.960 [0.930, 0.997]x the wave frontier's" in text and "(5 seeds)" in text
    assert "upper end below 1.0x: **yes**" in text
    assert "at most 0.90x the wave frontier: **no**" in text
    assert "0.85x the serpenoid frontier: **yes**" in text and "absolute power): **yes**" in text
    held["cot_ratio_wave"] = ratio(0.975, 0.95, 0.99)  # upper end below 1, mean above 0.97
    (text,) = learned_below_wave(summary)
    assert "upper end below 1.0x: **no**" in text
    held["cot_ratio_wave"] = ratio(0.85, 0.82, 0.89)
    held["cot_ratio_serpenoid"] = ratio(0.80, 0.75, 0.86)  # mean below, upper end above 0.85
    held["time_ratio"] = ratio(0.85, 0.83, 0.87)
    (text,) = learned_below_wave(summary)
    assert "upper end below 1.0x: **yes**" in text
    assert "at most 0.90x the wave frontier: **yes**" in text
    assert "0.85x the serpenoid frontier: **no**" in text
    assert "absolute power): **no**" in text, "0.87 is above the 0.855 time bound"
    assert "open-loop equivalent is not measured" in text
    held["open_loop"] = {"cot_ratio_wave": ratio(0.89, 0.86, 0.92)}
    held["paired_cot_ratio"] = ratio(0.97, 0.95, 1.01)  # learning's own gain not shown
    text, *gains = learned_below_wave(summary)
    assert "open-loop equivalent (the same gait with no feedback) has 0.890 [0.860, 0.920]x" in text
    assert "the policy over it, start by start: 0.970 [0.950, 1.010]x" in text
    assert "Learning's own gain" in text and "upper end below 1.0x: **no**" in text
    assert "| es | 0.890 [0.860, 0.920] | 0.970 [0.950, 1.010] |" in gains
    held["paired_cot_ratio"] = ratio(0.95, 0.93, 0.98)
    assert (
        "open-loop equivalent, start by start, the interval's upper end below 1.0x: **yes**"
        in (learned_below_wave(summary)[0])
    )
    assert learned_below_wave(None) == [
        "Learned gaits against both frontiers on the held-out starts: "
        "[`wave_learning/table.md`](wave_learning/table.md)."
    ]


def test_two_picks_of_one_kind_for_one_body_are_an_error_naming_them(tmp_path):
    from snake_trl.studies.records import baseline_episodes

    for kind, omega in (("efficient", 0.3), ("efficient", 0.46), ("omega", 0.5), ("omega", 0.6)):
        data = {"kind": kind, "num_joints": 17, "omega": omega, "starts": 20}
        data |= {"reset_noise": 0.05, "episodes": []}
        (tmp_path / f"{kind}_{omega}.json").write_text(json.dumps(data))
    with pytest.raises(
        ValueError, match=r"2 optimized efficient gaits for 17 joints \(efficient_0.3"
    ):
        baseline_episodes(tmp_path, 20)
    for path in tmp_path.glob("efficient_0.3.json"):
        path.unlink()
    out = baseline_episodes(tmp_path, 20)  # a sweep kind holds many gaits per body
    assert len(out[("efficient", 17)]) == 1 and len(out[("omega", 17)]) == 2


def test_the_ratio_interval_from_summaries_is_the_one_from_the_samples():
    from scipy import stats

    from snake_trl.studies.stats import summary_ratio_ci

    rng = np.random.default_rng(4)
    a, b = rng.normal(0.07, 0.003, 20), rng.normal(0.08, 0.004, 5)
    s = summary_ratio_ci(a.mean(), a.std(ddof=1), 20, b.mean(), b.std(ddof=1), 5)
    assert s == pytest.approx(ratio_ci(a, b))
    # by hand: R = 2, var(R) = (0.5^2 / 10 + 2^2 0.2^2 / 10) / 1 = 0.041 on Welch's 17.17 dof
    r = summary_ratio_ci(2.0, 0.5, 10, 1.0, 0.2, 10)
    dof = 0.041**2 / ((0.025**2 + 0.016**2) / 9)
    half = stats.t.ppf(0.975, dof) * math.sqrt(0.041)
    assert r == pytest.approx({"ratio": 2.0, "low": 2.0 - half, "high": 2.0 + half})
    assert 0.42 < half < 0.43
    assert math.isnan(summary_ratio_ci(1.0, 0.1, 1, 1.0, 0.1, 5)["low"])
    assert math.isnan(summary_ratio_ci(1.0, math.nan, 5, 1.0, 0.1, 5)["ratio"])


def test_a_wave_point_against_the_serpenoid_front_carries_both_spreads():
    from snake_trl.studies.stats import summary_ratio_ci
    from snake_trl.studies.tables import _against

    front = [
        {"speed_mps": 0.3, "cost_of_transport": 0.07, "cost_of_transport_std": 0.002, "starts": 5},
        {"speed_mps": 0.4, "cost_of_transport": 0.09, "cost_of_transport_std": 0.006, "starts": 5},
    ]
    wave = {"speed_mps": 0.35, "cost_of_transport": 0.064, "cost_of_transport_std": 0.001}
    cot, ratio = _against({**wave, "starts": 20}, front).split(" | ")
    assert cot == "0.0800" and ratio.startswith("0.800 [")
    low, high = (float(v) for v in ratio[len("0.800 [") : -1].split(", "))
    # the front's spread at 0.35 m/s is read as 0.004 over its 5 starts
    expected = summary_ratio_ci(0.064, 0.001, 20, 0.08, 0.004, 5)
    assert (low, high) == (round(expected["low"], 3), round(expected["high"], 3))
    assert low < 0.76 and high > 0.84
    tight = _against({**wave, "starts": 20}, [{**p, "cost_of_transport_std": 0.0} for p in front])
    t_low, t_high = (float(v) for v in tight.split(" | ")[1][len("0.800 [") : -1].split(", "))
    assert high - low > 3 * (t_high - t_low)
    assert _against({**wave, "speed_mps": 0.5, "starts": 20}, front) == "outside its speeds | –"


def test_a_score_cache_records_the_machines_that_played_it(tmp_path, monkeypatch):
    """A cache extended or recomputed on another machine says so in the report: a replay
    elsewhere is a new sample (replay_check), never silently the same result."""
    from snake_trl.infra import files
    from snake_trl.studies import scores

    run = tmp_path / "sweep" / "run__s0"
    run.mkdir(parents=True)
    (run / "last.pt").write_bytes(b"weights")
    here = {"cpu": "A", "cpu_flags": "f00d", "cores": 2, "torch": "2.13.0", "threads": 2}
    here["pybullet"] = "3.2.7"
    monkeypatch.setattr(scores, "machine", lambda: here)
    monkeypatch.setattr(files, "machine", lambda: here)
    monkeypatch.setattr(scores, "policy_episodes", lambda c, seeds, r: [{"k": k} for k in seeds])
    cache = tmp_path / "scores"
    assert scores.run_scores(run, cache, 2)["episodes"] == [{"k": 0}, {"k": 1}]
    files.cached_json(cache / "gait.json", {"g": 1}, lambda: [1], "episodes")
    (cache / "old.json").write_text(json.dumps({"episodes": []}))  # from before the field
    elsewhere = {**here, "cpu": "B"}
    monkeypatch.setattr(scores, "machine", lambda: elsewhere)
    scores.run_scores(run, cache, 2)  # served from the cache: still machine A's alone
    assert json.loads((cache / "sweep__run__s0.json").read_text())["made_on"] == [here]
    assert scores.run_scores(run, cache, 3)["episodes"][2] == {"k": 2}  # extended on B
    assert json.loads((cache / "sweep__run__s0.json").read_text())["made_on"] == [here, elsewhere]
    (text,) = [
        line for line in scores.provenance_section(cache, tmp_path / "none") if "A (" in line
    ]
    assert "The 3 cached score files" in text
    assert "A (flags f00d), 2 cores, torch 2.13.0 on 2 threads, pybullet 3.2.7: 2" in text
    assert "B (flags f00d), 2 cores" in text and f"{scores.UNRECORDED}: 1" in text
    (cache / "torn.json").write_text('{"key": ')  # a cache that does not parse is counted
    assert "unreadable: 1" in " ".join(scores.provenance_section(cache, tmp_path / "none"))
    replay = tmp_path / "replay.json"
    check = {"machine": elsewhere, "command": "python recipes/replay_check.py x", "starts": 20}
    same = {m: {"identical": 1.0} for m in ("time_to_target_s", "cost_of_transport")}
    moved = {**same, "cost_of_transport": {"identical": 0.05}}
    runs = [{"cache": "a", **same}, {"cache": "b", **moved}]
    replay.write_text(json.dumps({**check, "largest_mean_change": 0.0307, "runs": runs}))
    text = " ".join(scores.provenance_section(cache, replay))
    assert "1 of 2 cached runs gave every episode bit for bit, and a mean" in text
    assert "moved by up to 3.1%" in text


def test_a_replay_check_leaves_out_a_cache_it_cannot_read_and_counts_a_lost_mean_as_a_change(
    tmp_path,
):
    from snake_trl.recipes.replay_check import compare_run, run_cache

    episode = {"time_to_target_s": 30.0, "mean_abs_power_w": 4.0, "cost_of_transport": 0.06}
    good = {"sha256": "0" * 64, "run": "r", "reset_noise": 0.05, "episodes": [episode] * 2}
    edits = {
        "a time as text": {"episodes": [{**episode, "time_to_target_s": "abc"}] * 2},
        "no reset noise": {"reset_noise": None},
        "an episode as text": {"episodes": [episode, "x"]},
        "a metric gone": {"episodes": [{"time_to_target_s": 1.0}] * 2},
        "the run a number": {"run": 12},
    }
    path = tmp_path / "run.json"
    path.write_text(json.dumps(good))
    assert run_cache(path)["starts"] == [0, 1]
    for what, edit in edits.items():
        path.write_text(json.dumps({**good, **edit}))
        assert run_cache(path) is None, what
    key = {"sha256": "0" * 64, "reset_noise": 0.05, "starts": [0, 1]}
    played = tmp_path / "sweep__run__0-1.json"  # policy_starts' cache, and an open-loop one's
    played.write_text(json.dumps({"key": key, "episodes": [episode] * 2}))
    assert run_cache(played)["run"] == "sweep/run"
    opened = tmp_path / "sweep__run__open_loop__0-1.json"
    opened.write_text(json.dumps({"key": {**key, "fit": {}}, "episodes": [episode] * 2}))
    assert run_cache(opened) is None, "an open-loop equivalent is no policy's replay"
    nulls = {"episodes": [dict.fromkeys(episode)] * 2}  # every metric null: no mean to compare
    change = compare_run(nulls, [episode] * 2)
    assert all(c["mean_change"] == math.inf and c["identical"] == 0.0 for c in change.values())


def test_a_replay_check_that_replays_nothing_fails(tmp_path):
    import json

    from conftest import run_in_process

    run = tmp_path / "run"
    run.mkdir()
    (run / "last.pt").write_bytes(b"another checkpoint")
    cache = tmp_path / "scores"
    cache.mkdir()
    episode = {"time_to_target_s": 30.0, "mean_abs_power_w": 4.0, "cost_of_transport": 0.06}
    record = {"sha256": "0" * 64, "run": str(run), "reset_noise": 0.05, "episodes": [episode] * 3}
    (cache / "run.json").write_text(json.dumps(record))
    proc = run_in_process("replay_check.py", str(cache), "--starts", "3")
    assert proc.returncode == 1 and "its checkpoint is gone or changed; skipped" in proc.stderr
    assert proc.stderr.strip().splitlines()[-1] == (
        "error: no cached run was replayed (each checkpoint gone or changed)"
    )


def test_a_replay_check_reads_the_matched_speed_cache_too(tmp_path, monkeypatch, capsys):
    """`policy_starts`' cache (the matched-speed study's) names its run by the file name and
    its starts in its key: the check finds the checkpoint (here in a sweep outside the cache's
    folder, as a study of another folder's sweeps keeps it) and replays those starts."""
    from snake_trl.recipes import replay_check

    from snake_trl.studies import scores

    run = tmp_path / "a" / "sweep" / "ppo_snake__paper__s0"
    run.mkdir(parents=True)
    (run / "last.pt").write_bytes(b"a checkpoint")
    cache = tmp_path / "b" / "scores"
    episode = {"reached": True, "time_to_target_s": 30.0, "mean_abs_power_w": 5.0}
    episode |= {k: 1.0 for k in scores.EPISODE_KEYS if k not in episode}
    played = []

    def fake(checkpoint, seeds, reset_noise=scores.RESET_NOISE):
        played.append((Path(checkpoint), list(seeds)))
        return [dict(episode) for _ in seeds]

    monkeypatch.setattr(scores, "policy_episodes", fake)
    scores.policy_starts(run, range(1000, 1003), cache)
    (name,) = [p.name for p in cache.iterdir()]
    assert name == "sweep__ppo_snake__paper__s0__1000-1002.json"
    monkeypatch.chdir(tmp_path)
    assert replay_check.main([str(cache), "--starts", "2"]) == 0
    assert played[-1] == (run / "last.pt", [1000, 1001])
    assert "100% identical" in capsys.readouterr().out
    other = tmp_path / "c" / "scores"  # another study's cache: each directory is sampled
    scores.policy_starts(run, range(1003), other)
    played.clear()
    assert replay_check.main([str(cache), str(other), "--starts", "2", "--runs", "1"]) == 0
    assert played == [(run / "last.pt", [1000, 1001]), (run / "last.pt", [0, 1])]


def test_the_constant_omega_is_chosen_on_the_report_starts_and_tested_on_held_out_ones(
    monkeypatch,
):
    """Of the omegas that beat PPO on the report's starts the cheapest is played from the
    held-out starts, where the verdict can go either way."""
    from types import SimpleNamespace

    from snake_trl import SnakeConfig
    from snake_trl.sim.keys import GAIT_METRICS
    from snake_trl.studies import matched

    def episodes(time, power, cot, n=5, jitter=0.01):
        base = dict.fromkeys(GAIT_METRICS, 1.0) | {"reached": True}
        return [
            base
            | {
                "time_to_target_s": time * (1 + jitter * k),
                "mean_abs_power_w": power * (1 + jitter * k),
                "cost_of_transport": cot * (1 + jitter * k),
            }
            for k in range(n)
        ]

    def gait(omega, *metrics):
        return {
            "omega": omega,
            "amplitude": 0.2,
            "phase_offset": 0.4,
            "episodes": episodes(*metrics),
        }

    ppo = [
        dict.fromkeys(GAIT_METRICS, 1.0)
        | {"reach_rate": 1.0, "time_to_target_s": 15 + d, "mean_abs_power_w": 48 + d}
        | {"cost_of_transport": 0.4 + d / 100}
        for d in (-0.1, 0.0, 0.1)
    ]
    held = {
        k: {"mean": v, "low": 0.98 * v, "high": 1.02 * v}
        for k, v in (
            ("time_to_target_s", 15.0),
            ("mean_abs_power_w", 48.0),
            ("cost_of_transport", 0.4),
        )
    }
    study = SimpleNamespace(
        baselines={
            ("omega", 17): [
                gait(0.5, 30, 9, 0.16),
                gait(1.4, 14, 31, 0.25),
                gait(1.6, 13, 36, 0.27),
            ]
        },
        records={"PPO": ppo},
        held_out={"PPO": held},
    )
    played = []

    def play(config, tasks, cache, jobs=1):
        played.append(tasks)
        return [episodes(14.0, 31.0, 0.25)]

    monkeypatch.setattr(matched, "play_gaits", play)
    check = matched.held_out_omega(study, SnakeConfig(), "cache")
    assert check["omega"] == 1.4 and check["beating"] == [1.4, 1.6] and check["beats"]
    ((gait_played, starts),) = played[0]
    assert gait_played["omega"] == 1.4 and list(starts) == list(matched.HELD_OUT_STARTS)
    monkeypatch.setattr(matched, "play_gaits", lambda *a, **k: [episodes(16.0, 31.0, 0.25)])
    assert not matched.held_out_omega(study, SnakeConfig(), "cache")["beats"], "slower there"
    study.baselines = {("omega", 17): [gait(0.5, 30, 9, 0.16)]}
    assert matched.held_out_omega(study, SnakeConfig(), "cache") is None

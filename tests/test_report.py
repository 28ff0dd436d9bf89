import json
import math

import numpy as np
import pytest
from conftest import run_script

from snake_trl.stats import holm, linear_trend, mean_ci, proportion_ci, spread_p, welch_p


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


def _fake_run(root, recipe, seed, time_s, power_w, reached=True, num_joints=None, preset="paper"):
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
    summary = {
        "reach_rate": 1.0 if reached else 0.0,
        "time_to_target_s": time_s if reached else math.nan,
        "speed_mps": 10 / time_s,
        "mean_power_w": power_w / 3,
        "mean_abs_power_w": power_w,
        "cost_of_transport": power_w * time_s / (18 * 9.81 * 10),
    }
    (run / "eval.json").write_text(json.dumps({"frames": 100_000, "summary": summary}))
    spec = {"recipe": recipe, "preset": preset, "seed": seed, "num_joints": num_joints}
    (run / "status.json").write_text(json.dumps({"status": "ok", "spec": spec, "seconds": 600}))


@pytest.mark.slow
def test_report_is_rendered_from_run_directories(tmp_path):
    sweep = tmp_path / "sweep"
    for seed, (t, w) in enumerate([(13.0, 40.0), (14.0, 41.0), (15.0, 39.0)]):
        _fake_run(sweep, "ppo_snake", seed, t, w)
    for seed, (t, w) in enumerate([(11.0, 46.0), (12.0, 47.0), (20.0, 45.0)]):
        _fake_run(sweep, "trpo_snake", seed, t, w, reached=seed != 2)
    (sweep / "ppo_snake__paper__s9").mkdir()  # unfinished: no status, ignored
    joints = tmp_path / "joints"
    # q_average = power / 3 / n: lowest at 6 joints, and 10 joints clearly above it
    for n, power in ((5, 10.0), (6, 6.0), (10, 20.0)):
        for seed in (0, 1):
            _fake_run(joints, "ppo_snake", seed, 20.0, power + seed, num_joints=n)
    modes = tmp_path / "modes"
    for seed, t in enumerate((10.0, 12.0)):
        _fake_run(modes, "ppo_snake", seed, t, 30.0, preset="paper_serpenoid")
    _fake_run(modes, "ppo_snake", 0, 30.0, 20.0, preset="paper_joints")
    out, report = tmp_path / "report", tmp_path / "REPORT.md"
    run_script(
        "report.py",
        "--joints-sweep",
        str(joints),
        "--modes-sweep",
        str(modes),
        "--sweep",
        str(sweep),
        "--out",
        str(out),
        "--report",
        str(report),
        "--no-trajectories",
    )
    text = report.read_text()
    assert "Finished runs: PPO 3, TRPO 3" in text
    # PPO time 13, 14, 15: mean 14, half width t(0.975, 2) * 1 / sqrt(3) = 2.484
    assert "| PPO | 3 | 100% [44%, 100%] | 14.00 [11.52, 16.48] |" in text
    # TRPO's unreached seed counts against its reach rate and not in its time
    assert "| TRPO | 3 | 67% [21%, 94%] | 11.50 [5.15, 17.85] |" in text
    assert "| TRPO arrives sooner but uses more power than PPO |" in text
    # q_average = signed power / joints. 5 joints: 10/15, 11/15 -> mean 0.700, s = 0.04714,
    # half width t(0.975, 1) * s / sqrt(2) = 12.706 * 0.03333 = 0.424; 6 joints: 6/18, 7/18
    # -> mean 0.361, half width 12.706 * 0.02778 = 0.353
    # and the total: 10/3, 11/3 -> 3.50, half width 12.706 * 0.16667 = 2.118
    assert "| 5 | 2 | 0.700 [0.276, 1.124] | 3.50 [1.38, 5.62] |" in text
    assert (
        "lowest PPO q_average at 6 joints (0.361 [0.008, 0.714] W), of 5, 6, 10, 17 joints;" in text
    )
    # 6 against 10 alone has Welch p = 0.019, but it is the smallest of 3 tests against 10
    # (5: 0.71, 17: 0.040), so Holm makes it 3 * 0.019 = 0.056: not significant
    assert (
        "| not shown | 1 of 3 other counts have a lower mean than 10; the strongest, 6 joints, "
        "has Holm-adjusted Welch p = 0.06 against 10 (3 tests);" in text
    )
    # the seed study's three PPO runs are the 17-joint point: q_average = 40 / 3 / 17 = 0.784
    assert "| 17 | 3 | 0.784 [" in text
    assert (out / "joints.png").is_file()
    assert len((out / "joint_runs.csv").read_text().splitlines()) == 1 + 6 + 3
    # action modes: omega is the seed study's PPO; serpenoid's times 10, 12 -> 11 +- 12.706 * 1
    assert "| omega | 3 | 100% [44%, 100%] | 14.00 [11.52, 16.48] |" in text
    assert "| serpenoid | 2 | 100% [34%, 100%] | 11.00 [-1.71, 23.71] |" in text
    assert "| joints | 1 | 100% [21%, 100%] | 30.00 (n=1) |" in text
    assert "highest mean speed: `serpenoid`" in text
    assert (out / "action_modes.png").is_file() and (out / "action_mode_curves.png").is_file()
    assert len((out / "action_mode_runs.csv").read_text().splitlines()) == 1 + 3 + 2 + 1
    rows = (out / "final_metrics.csv").read_text().splitlines()
    assert len(rows) == 1 + 6  # the seed study's runs only
    assert "15 runs of 100k frames" in text  # each distinct run once: 6 + 6 + 3
    assert (out / "reward_curves.png").stat().st_size > 10_000


def test_fmt_ci_says_when_there_is_no_interval():
    from snake_trl.stats import fmt_ci

    assert fmt_ci(mean_ci([1.0, 2.0, 3.0])) == "2.00 [-0.48, 4.48]"
    assert fmt_ci(mean_ci([1.5])) == "1.50 (n=1)"
    assert fmt_ci(mean_ci([math.nan])) == "–"

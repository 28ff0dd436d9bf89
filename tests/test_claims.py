"""Every claim function on small hand-made inputs, one per verdict branch."""

import math

import numpy as np
import pytest

from snake_trl.studies import claims, joint_claims
from snake_trl.studies.claims import FEW, NO, NOT_SHOWN, YES
from snake_trl.studies.stats import fmt_ci, mean_ci, welch_diff

HAND = [0.30, 0.31, 0.29, 0.30, 0.30]


def test_welch_diff_matches_scipy_and_orders_its_interval():
    from scipy import stats

    a, b = [1.0, 2.0, 3.0, 4.5], [2.0, 3.0, 5.0, 6.0, 7.0]
    d = welch_diff(a, b)
    assert d["p"] == pytest.approx(stats.ttest_ind(a, b, equal_var=False).pvalue)
    assert d["low"] < d["diff"] < d["high"] and d["diff"] == pytest.approx(-1.975)
    assert welch_diff([1.0], b)["low"] != welch_diff([1.0], b)["low"]  # NaN with one value


def test_a_positive_quantity_with_an_interval_below_zero_says_n_is_too_small():
    ci = mean_ci([0.1, 3.0, 7.0])
    assert ci["low"] < 0
    assert "too few" in fmt_ci(ci, positive=True)
    assert "[" in fmt_ci(ci) and "[" in fmt_ci(mean_ci([1.0, 1.1, 1.2]), positive=True)


@pytest.mark.parametrize(
    "learned, verdict",
    [
        ([0.75, 0.74, 0.76], f"faster: {YES}; 7.5%: excluded"),
        ([0.322, 0.323, 0.324], f"faster: {YES}; 7.5%: consistent"),
        ([0.2, 0.5, 0.3], f"faster: {NOT_SHOWN}; 7.5%: consistent"),
        ([0.20, 0.21, 0.19], f"faster: {NO}; 7.5%: excluded"),
        ([0.75], FEW),
    ],
)
def test_speedup(learned, verdict):
    assert claims.speedup(learned, HAND, 0.075).verdict == verdict


def test_speedup_tests_the_size_the_paper_s_own_speeds_imply():
    v = claims.speedup([0.35, 0.351, 0.349], [0.30, 0.301, 0.299], 0.075, 0.35 / 0.30 - 1)
    assert v.verdict == f"faster: {YES}; 7.5%: excluded; 16.7%: consistent"
    assert "imply 16.7%" in v.paper
    # twice as fast: both sizes lie below the interval
    fast = claims.speedup([0.60, 0.61, 0.59], [0.30, 0.301, 0.299], 0.075, 0.35 / 0.30 - 1)
    assert fast.verdict == f"faster: {YES}; 7.5%: excluded; 16.7%: excluded"
    # 7.5% faster: the text's size consistent, the implied one excluded
    text = claims.speedup([0.3225, 0.3226, 0.3224], [0.30, 0.301, 0.299], 0.075, 0.35 / 0.30 - 1)
    assert text.verdict.endswith("7.5%: consistent; 16.7%: excluded")


@pytest.mark.parametrize(
    "ppo, verdict",
    [([0.10, 0.11, 0.12], YES), ([0.30, 0.31, 0.29], NO), ([0.1, 0.4, 0.2], NOT_SHOWN)],
)
def test_more_efficient(ppo, verdict):
    trpo = [0.20, 0.21, 0.19]
    assert claims.more_efficient(ppo, trpo, (0.152, 0.201), "signed").verdict == verdict
    assert claims.more_efficient([0.1], trpo, (0.152, 0.201), "signed").verdict == FEW


@pytest.mark.parametrize(
    "learned, verdict",
    [([5.0, 5.2, 4.9], YES), ([14.0, 15.0, 14.5], NO), ([2.0, 14.0, 8.0], NOT_SHOWN), ([1], FEW)],
)
def test_power_saving(learned, verdict):
    hand = [10.0, 10.5, 9.5, 10.2]
    assert claims.power_saving(learned, hand, -0.38, "signed").verdict == verdict


@pytest.mark.parametrize(
    "ratios, verdict",
    [([0.8, 0.85, 0.9], YES), ([1.2, 1.3, 1.25], NO), ([0.9, 1.1, 1.0], NOT_SHOWN), ([0.8], FEW)],
)
def test_matched_speed(ratios, verdict):
    assert claims.matched_speed(ratios, "PPO").verdict == verdict


def test_matched_speed_does_not_count_a_seed_it_leaves_out_for_the_claim():
    # the finite ratios are well below 1, but a seed with an infinite CoT was left out
    v = claims.matched_speed([0.8, 0.85, 0.9, math.inf, math.nan], "PPO")
    assert v.verdict == NOT_SHOWN
    assert v.numbers["infinite"] == 1 and v.numbers["outside"] == 1 and "left out" in v.note


SOONER, LATER, SAME = [13.0, 13.2, 12.9], [15.0, 15.2, 14.9], [12.0, 16.0, 14.0]
MORE, LESS, EVEN = [15.0, 15.3, 15.1], [13.0, 13.2, 12.9], [12.0, 16.0, 14.0]
PPO_TIME, PPO_POWER = [14.0, 14.1, 13.9], [14.0, 14.1, 14.2]


@pytest.mark.parametrize(
    "time, signed, absolute, verdict",
    [
        (SOONER, MORE, MORE, YES),
        (SOONER, MORE, EVEN, YES),
        (SOONER, MORE, LESS, NO),  # any part significantly against the paper decides
        (LATER, MORE, MORE, NO),
        (SOONER, LESS, MORE, NO),
        (SAME, EVEN, LESS, NO),
        (SOONER, EVEN, EVEN, NOT_SHOWN),
        (SAME, MORE, MORE, NOT_SHOWN),
        ([13.0], MORE, MORE, FEW),
    ],
)
def test_sooner_but_more_power_is_symmetric(time, signed, absolute, verdict):
    v = claims.sooner_but_more_power((time, PPO_TIME), (signed, PPO_POWER), (absolute, PPO_POWER))
    assert v.verdict == verdict
    assert set(v.numbers) == {"time", "signed", "abs"}


@pytest.mark.parametrize(
    "ppo, trpo, verdict",
    [
        ([1.0, 1.1, 0.9], [3.0, 3.2, 2.9], YES),
        ([3.0, 3.2, 2.9], [1.0, 1.1, 0.9], NO),
        ([1.0, 3.0, 2.0], [2.0, 1.0, 3.0], NOT_SHOWN),
        ([1.0], [2.0, 3.0], FEW),
    ],
)
def test_consistency(ppo, trpo, verdict):
    assert claims.consistency(ppo, trpo, "mean drop").verdict == verdict


@pytest.mark.parametrize(
    "rises, verdict",
    [
        ([0.1, -0.2, 0.0, 0.1], YES),
        ([10.0, 11.0, 9.5], NO),
        ([-10.0, -11.0, -9.5], NO),  # falling by more than the margin is no convergence either
        ([0.5, 0.7, 0.6], YES),  # clear of 0 but inside the margin: converged for the margin
        ([1.5, 2.5, 3.5], NOT_SHOWN),  # clear of 0, but not wholly beyond the margin
        ([4.5, -7.0, 16.0], NOT_SHOWN),
        ([1.0], FEW),
    ],
)
def test_converges_is_an_equivalence_test(rises, verdict):
    v = claims.converges(rises, margin=2.0, label="PPO", budget=100_000)
    assert v.verdict == verdict
    assert "100k" in v.claim


CONSTANT = [
    {"omega": w, "episode_return": r, "episode_steps": 400, "speed_mps": 0.7, "reached": True}
    for w, r in ((0.5, -300.0), (1.6, 15.0), (2.0, 10.0))
]


@pytest.mark.parametrize(
    "values, verdict",
    [
        ([14.0, 15.0, 16.0], YES),  # lower end 12.5, within the margin 3 of the best, 15
        ([2.0, 3.0, 4.0], NO),  # upper end 5.5, below 15 - 3
        ([0.0, 15.0, 30.0], NOT_SHOWN),
        ([15.0], FEW),
    ],
)
def test_approaches_holds_the_return_against_the_best_constant_gait(values, verdict):
    v = claims.approaches(values, CONSTANT, 3.0, "PPO", 100.0)
    assert v.verdict == verdict
    assert "1.6 rad/s, returns 15.0 in 400 steps" in v.ours and "100" in v.claim


@pytest.mark.parametrize(
    "changes, verdict",
    [([0.3, 0.2, 0.25], YES), ([-0.3, -0.35, -0.4], NO), ([0.3, -0.3, 0.1], NOT_SHOWN), ([1], FEW)],
)
def test_accelerates(changes, verdict):
    assert claims.accelerates(changes, "TRPO").verdict == verdict


HAND_Q = {5: [0.12, 0.121, 0.119], 10: [0.17, 0.171, 0.169]}


@pytest.mark.parametrize(
    "learned, verdict",
    [
        ({5: [0.05, 0.06, 0.055], 10: [0.1, 0.11, 0.105]}, YES),
        ({5: [0.05, 0.06, 0.055], 10: [0.7, 0.71, 0.72]}, NO),
        ({5: [0.05, 0.06, 0.055], 10: [0.1, 0.3, 0.2]}, NOT_SHOWN),
        ({5: [0.05], 10: [0.1, 0.11]}, FEW),
    ],
)
def test_below_at_every_count(learned, verdict):
    assert joint_claims.below_at_every_count(learned, HAND_Q).verdict == verdict


def test_below_at_every_count_corrects_for_the_many_counts():
    # 14 counts where PPO sits on the hand-tuned gait but for one, marginally above it: a
    # single Welch test would say "no"; after Holm over 14 counts it is not shown
    hand = {n: [0.10, 0.11, 0.12, 0.10, 0.11, 0.12] for n in range(5, 19)}
    learned = {n: list(hand[n]) for n in hand}
    learned[7] = [v + 0.013 for v in hand[7]]
    single = welch_diff(learned[7], hand[7])
    assert single["low"] > 0 and single["p"] * 14 > 0.05  # significant alone, not after Holm
    v = joint_claims.below_at_every_count(learned, hand)
    assert v.verdict == NOT_SHOWN and v.numbers["adjusted_p"][7] > 0.05


@pytest.mark.parametrize(
    "values, verdict",
    [
        ({5: [0.20, 0.201, 0.199], 10: [0.2, 0.2005, 0.1995], 15: [0.201, 0.2, 0.2]}, YES),
        ({5: [0.118, 0.12, 0.119], 10: [0.16, 0.161, 0.159], 15: [0.2, 0.201, 0.199]}, NO),
        ({5: [0.1, 0.3, 0.2], 10: [0.15, 0.25, 0.35], 15: [0.3, 0.1, 0.2]}, NOT_SHOWN),
    ],
)
def test_flat_is_an_equivalence_test(values, verdict):
    assert joint_claims.flat(values, 0.1, "hand-tuned").verdict == verdict
    assert joint_claims.flat({5: [0.1]}, 0.1, "hand-tuned").verdict == FEW


def test_most_efficient_count():
    counts = range(5, 16)
    # a clear minimum at 10: every other count significantly above it
    valley = {n: [abs(n - 10) * 0.1 + 0.5 + e for e in (0.0, 0.01, -0.01)] for n in counts}
    v = joint_claims.most_efficient_count(valley)
    assert v.verdict == YES and len(v.numbers["above"]) == 10
    # power rising with the joint count: 5 to 9 are significantly below 10
    rising = {n: [0.03 * n + e for e in (0.0, 0.01, -0.01)] for n in counts}
    v = joint_claims.most_efficient_count(rising)
    assert v.verdict == NO and v.numbers["best"] == 5 and 5 in v.numbers["beats"]
    # noise only: another count has the lowest mean, but nothing is significant
    noise = {n: [0.5 + 0.3 * ((n * 7 + k * 3) % 5 - 2) for k in range(3)] for n in counts}
    v = joint_claims.most_efficient_count(noise)
    assert v.numbers["best"] != 10 and v.verdict == NOT_SHOWN
    # the lowest mean at 10 but its neighbours not significantly above it: a point estimate
    # is not enough
    bottom = {
        n: [0.5 + 0.1 * max(abs(n - 10) - 1, 0) + e for e in (0.0, 0.01, -0.01)] for n in counts
    }
    bottom[10] = [0.499, 0.509, 0.489]
    v = joint_claims.most_efficient_count(bottom)
    assert v.numbers["best"] == 10 and v.verdict == NOT_SHOWN
    assert joint_claims.most_efficient_count({5: [0.1], 10: [0.2]}).verdict == FEW
    assert joint_claims.most_efficient_count({5: [0.1, 0.2], 6: [0.3, 0.4]}).verdict == FEW


@pytest.mark.parametrize("slope, verdict", [(0.03, YES), (-0.03, NO), (0.0, NOT_SHOWN)])
def test_count_trend(slope, verdict):
    values = {n: [0.5 + slope * n + e for e in (0.0, 0.02, -0.02)] for n in range(5, 16)}
    assert joint_claims.count_trend(values).verdict == verdict
    assert joint_claims.count_trend({5: [0.1]}).verdict == FEW


@pytest.mark.parametrize(
    "trpo, verdict",
    [
        ([50e3, 51e3, 49e3], YES),
        ([90e3, 91e3, 89e3], NO),
        ([40e3, 100e3, 70e3], NOT_SHOWN),
    ],
)
def test_trains_sooner_counts_timesteps(trpo, verdict):
    ppo = [70e3, 71e3, 69e3]
    v = claims.trains_sooner(trpo, ppo, -0.25)
    assert v.verdict == verdict and "frames to a training return of -0.25: TRPO" in v.ours
    assert claims.trains_sooner([50e3], ppo, -0.25).verdict == FEW


def test_frames_to_a_return_are_read_from_the_binned_curve(tmp_path):
    from snake_trl.studies.curves import frames_to_return, return_threshold

    def run(name, returns):  # one logged training return per 1000 frames
        path = tmp_path / name / "logs" / "scalars" / "train"
        path.mkdir(parents=True)
        rows = "".join(f"{1000 * (k + 1)},{r}\n" for k, r in enumerate(returns))
        (path / "episode_return.csv").write_text(rows)
        return tmp_path / name

    fast = run("fast", [0.0] * 2 + [1.0] * 18)
    slow = run("slow", [0.0] * 15 + [1.0] * 5)
    threshold = return_threshold([fast, slow])
    assert 0.0 < threshold < 1.0
    assert frames_to_return(fast, threshold) < frames_to_return(slow, threshold)
    assert frames_to_return(slow, 2.0) == 20000.0, "never reached: the run's budget"


HAND_SHAPE = {
    "r2": 0.97,
    "lag_rms": 0.15,
    "starts": [{"r2": 0.96, "lag_rms": 0.18}, {"r2": 0.98, "lag_rms": 0.12}],
}


@pytest.mark.parametrize(
    "r2, lag, verdict",
    [
        ([0.97, 0.98, 0.975], [0.1, 0.12, 0.11], YES),
        ([0.97, 0.98, 0.975], [0.6, 0.7, 0.65], NO),  # a sinusoid, but not a travelling one
        ([0.6, 0.61, 0.59], [0.1, 0.12, 0.11], NO),
        ([0.5, 0.99, 0.97], [0.1, 0.12, 0.11], NOT_SHOWN),
    ],
)
def test_the_serpenoid_verdict_tests_the_shape_against_the_hand_tuned_gait(r2, lag, verdict):
    fits = [{"r2": a, "lag_rms": b, "phi": 0.4} for a, b in zip(r2, lag, strict=True)]
    v = claims.serpenoid_shape(fits, "PPO", HAND_SHAPE)
    assert v.verdict == verdict and "at its worst start 0.96 and 0.18 rad" in v.ours
    assert claims.serpenoid_shape(fits[:1], "PPO", HAND_SHAPE).verdict == FEW
    assert claims.serpenoid_shape(fits, "PPO", None).verdict == FEW


def test_the_shape_fit_tracks_a_changing_frequency_and_tells_a_standing_wave():
    from snake_trl.studies.gaitfit import serpenoid_fit, shape_fit

    t = np.arange(0, 40, 1 / 30)
    joints = np.arange(8)
    phase = 1.0 * t + 0.02 * t**2  # omega from 1.0 to 2.6 rad/s over the episode
    travelling = 0.3 * np.sin(phase[:, None] - 0.4 * joints)
    fit = shape_fit(t, travelling)
    assert fit["r2"] > 0.95 and fit["lag_rms"] < 0.05 and fit["phi"] == pytest.approx(0.4, 0.05)
    assert serpenoid_fit(t, travelling)["r2"] < 0.5, "one omega for the episode cannot fit it"
    assert fit["omegas"][0] < fit["omegas"][-1]
    standing = 0.3 * np.sin(phase)[:, None] * np.cos(1.2 * joints)  # nodes, no travel
    fit = shape_fit(t, standing)
    assert fit["r2"] > 0.95 and fit["lag_rms"] > 0.5

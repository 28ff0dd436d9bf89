"""The inputs of every claim the report tests: from a `Study` to `snake_trl.studies.claims`'
verdicts. The claims are pure functions of numbers; this module picks the numbers."""

from __future__ import annotations

from snake_trl.sim.config import SnakeConfig
from snake_trl.studies import claims, joint_claims
from snake_trl.studies.compare import front_ratio
from snake_trl.studies.curves import (
    frames_to_return,
    late_mean,
    late_rise,
    return_drops,
    return_range,
    return_threshold,
)
from snake_trl.studies.paper import PAPER_RESULTS, PAPER_SPEEDUP
from snake_trl.studies.records import (
    Study,
    action_change,
    frontier_ratios,
    per_joint,
    values,
)

CONVERGENCE_MARGIN = 0.05
"""A converged run's late rise lies within 5% of the range its mean training curve spans."""


FLAT_MARGIN = 0.10
"""A flat curve changes by less than 10% of its mean over the joint counts."""


def claim_verdicts(study: Study) -> list[claims.Verdict]:
    """Every claim the report tests, from the study; a claim lacking data is left out."""
    hand, out = study.hand["episodes"], []
    ppo, trpo = study.records.get("PPO", []), study.records.get("TRPO", [])
    saving = PAPER_RESULTS["PPO"]["mean_power_w"] / PAPER_RESULTS["serpenoid"]["mean_power_w"] - 1
    if ppo:
        implied = PAPER_RESULTS["PPO"]["speed_mps"] / PAPER_RESULTS["serpenoid"]["speed_mps"] - 1
        out.append(
            claims.speedup(
                values(ppo, "speed_mps"), values(hand, "speed_mps"), PAPER_SPEEDUP, implied
            )
        )
        for key, quantity in (("mean_power_w", "signed"), ("mean_abs_power_w", "absolute")):
            out.append(claims.power_saving(values(ppo, key), values(hand, key), saving, quantity))
    for label in study.runs:
        recs = study.records[label]
        if recs:
            ratios = frontier_ratios(recs, study.front)
            out.append(claims.matched_speed(ratios, label, front_ratio(recs, study.front)))
    if ppo and trpo:
        out.append(
            claims.sooner_but_more_power(
                *(
                    (values(trpo, k), values(ppo, k))
                    for k in ("time_to_target_s", "mean_power_w", "mean_abs_power_w")
                )
            )
        )
        paper = (PAPER_RESULTS["PPO"]["mean_power_w"], PAPER_RESULTS["TRPO"]["mean_power_w"])
        for key, quantity in (("mean_power_w", "signed"), ("mean_abs_power_w", "absolute")):
            out.append(claims.more_efficient(values(ppo, key), values(trpo, key), paper, quantity))
        threshold = return_threshold([*study.runs["TRPO"], *study.runs["PPO"]])
        frames = [[frames_to_return(d, threshold) for d in study.runs[a]] for a in ("TRPO", "PPO")]
        out.append(claims.trains_sooner(*frames, threshold))
        drops = [[return_drops(d) for d in study.runs[a]] for a in ("PPO", "TRPO")]
        out.append(claims.consistency(*drops, "mean fall of the binned training return"))
    for label in study.runs:
        runs = study.runs[label]
        if runs:
            margin = CONVERGENCE_MARGIN * return_range(runs)
            budget = max(r["frames"] for r in study.records[label])
            out.append(claims.converges([late_rise(d) for d in runs], margin, label, budget))
            if study.constant.get(label):
                late = [late_mean(d) for d in runs]
                goal = SnakeConfig().goal_reward
                constant = study.constant[label]
                out.append(claims.approaches(late, constant, margin, label, goal))
    for label, fits in study.fits.items():
        if fits:
            out.append(claims.serpenoid_shape(fits, label, study.hand_fit))
    for label in study.runs:
        changes = action_change(study.records[label])
        if changes:
            out.append(claims.accelerates(changes, label))
    counts = [n for n in study.joints if study.gait("hand", n)]
    if len(counts) > 1:
        learned = {n: values(study.joints[n], "q_average_w") for n in counts}
        hand_q = {n: per_joint(study.gait("hand", n)["episodes"], n) for n in counts}
        out.append(joint_claims.below_at_every_count(learned, hand_q))
        out.append(joint_claims.flat(hand_q, FLAT_MARGIN, "hand-tuned"))
        out.append(joint_claims.most_efficient_count(learned))
        out.append(joint_claims.count_trend(learned))
    return out

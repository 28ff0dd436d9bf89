"""The claims of the paper's Fig. 8, over joint counts: pure functions from values per count to
a `snake_trl.studies.claims.Verdict`, with Holm's correction wherever a verdict rests on many
counts' tests."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

from snake_trl.studies.claims import (
    FEW,
    LEVEL,
    NO,
    NOT_SHOWN,
    YES,
    Verdict,
    _signed,
    direction,
    equivalence,
)
from snake_trl.studies.stats import fmt_ci, holm, linear_trend, mean_ci, welch_diff


def below_at_every_count(
    learned: Mapping[int, Sequence[float]], hand: Mapping[int, Sequence[float]]
) -> Verdict:
    """PPO uses less power (q_average) than the hand-tuned controller at every joint count:
    per count, PPO's seeds against the hand-tuned gait's starts (Welch), with Holm's correction
    over the counts: "yes" when PPO is significantly below at every count, "no" when it is
    significantly above at some count, else "not shown"."""
    counts = sorted(set(learned) & set(hand))
    d = {n: welch_diff(learned[n], hand[n]) for n in counts}
    if not counts or any(math.isnan(v["low"]) for v in d.values()):
        verdict, adjusted, above, below = FEW, {}, [], []
    else:
        adjusted = dict(zip(counts, holm([d[n]["p"] for n in counts]), strict=True))
        above = [n for n in counts if d[n]["diff"] > 0 and adjusted[n] < LEVEL]
        below = [n for n in counts if d[n]["diff"] < 0 and adjusted[n] < LEVEL]
        verdict = NO if above else YES if len(below) == len(counts) else NOT_SHOWN
    return Verdict(
        "PPO uses less power than the hand-tuned controller at every joint count",
        "Fig. 8",
        f"PPO significantly below at {len(below)}, above at {len(above)} of {len(counts)} "
        f"counts" + (f" (above: {', '.join(map(str, above))})" if above else ""),
        verdict,
        f"q_average (signed power per joint), Welch tests per count, Holm-adjusted over the "
        f"{len(counts)} counts",
        {"diff": d, "adjusted_p": adjusted},
    )


def flat(values: Mapping[int, Sequence[float]], margin_fraction: float, label: str) -> Verdict:
    """`label`'s curve over joint counts is flat: the linear trend's change over the whole
    range lies within ±`margin_fraction` of the mean value."""
    x = [n for n, vs in values.items() for _ in vs]
    y = [v for vs in values.values() for v in vs]
    trend = linear_trend(x, y)
    span = max(values) - min(values) if values else 0
    mean = mean_ci(y)["mean"]
    margin = margin_fraction * abs(mean)
    low, high = trend["low"] * span, trend["high"] * span
    return Verdict(
        f"the {label} curve is flat over joint counts",
        "Fig. 8",
        f"change from {min(values, default=0)} to {max(values, default=0)} joints: "
        f"{trend['slope'] * span:+.3f} [{low:+.3f}, {high:+.3f}] W (linear trend, "
        f"{trend['n']} values), margin ±{margin:.3f} W",
        equivalence(low, high, margin),
        f"flat: the change lies within {margin_fraction:.0%} of the mean ({mean:.3f} W)",
        {"trend": trend, "margin": margin},
    )


def most_efficient_count(values: Mapping[int, Sequence[float]], claimed: int = 10) -> Verdict:
    """`claimed` (10) joints is the most efficient: lowest q_average over joint counts.

    Every other count is tested against `claimed` (Welch), with Holm's correction over that
    family: "yes" when every other count is significantly above `claimed`, "no" when some count
    is significantly below it, else "not shown". The linear trend is its own row
    (`count_trend`)."""
    claim = f"{claimed} joints is the most efficient"
    means = {n: mean_ci(v)["mean"] for n, v in values.items()}
    if claimed not in values or min((len(v) for v in values.values()), default=0) < 2:
        return Verdict(claim, "Fig. 8", "–", FEW, "needs 2 or more seeds per count", {})
    best = min(means, key=means.get)
    others = [n for n in sorted(values) if n != claimed]
    tests = {n: welch_diff(values[n], values[claimed]) for n in others}
    adjusted = dict(zip(others, holm([tests[n]["p"] for n in others]), strict=True))
    beats = [n for n in others if means[n] < means[claimed] and adjusted[n] < LEVEL]
    above = [n for n in others if means[n] > means[claimed] and adjusted[n] < LEVEL]
    verdict = NO if beats else YES if others and len(above) == len(others) else NOT_SHOWN
    lower = [n for n in others if means[n] < means[claimed]]
    note = (
        f"Holm-adjusted Welch tests of each of the {len(others)} other counts against "
        f"{claimed}: {len(above)} significantly above, {len(beats)} significantly below; "
        f"{len(lower)} have a lower mean"
    )
    if lower:
        strongest = min(lower, key=adjusted.get)
        note += f" (the strongest, {strongest} joints, adjusted p = {adjusted[strongest]:.2g})"
    return Verdict(
        claim,
        "Fig. 8",
        f"lowest mean q_average at {best} joints ({fmt_ci(mean_ci(values[best]), 3)} W); "
        f"{claimed} joints {fmt_ci(mean_ci(values[claimed]), 3)} W",
        verdict,
        note,
        {"best": best, "beats": beats, "above": above, "adjusted_p": adjusted},
    )


def count_trend(values: Mapping[int, Sequence[float]]) -> Verdict:
    """(Ours.) q_average rises with the joint count: the linear trend over every run, "yes"
    if its slope's interval lies above 0, "no" if below, else "not shown"."""
    x = [n for n, vs in values.items() for _ in vs]
    trend = linear_trend(x, [v for vs in values.values() for v in vs])
    sign = direction(trend["low"], trend["high"])
    verdict = FEW if math.isnan(trend["low"]) else _signed(sign, +1)
    return Verdict(
        "(ours) PPO's q_average rises with the joint count",
        "not a paper claim (Fig. 8 shows a minimum at 10)",
        f"{trend['slope']:+.3f} [{trend['low']:+.3f}, {trend['high']:+.3f}] W per added joint "
        f"(p = {trend['p']:.1g}, {trend['n']} runs)",
        verdict,
        "linear trend of each run's q_average in its joint count, 95% interval of the slope",
        {"trend": trend},
    )

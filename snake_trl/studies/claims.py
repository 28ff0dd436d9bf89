"""The paper's claims, each tested on our numbers and given a verdict.

Every function here is pure: it takes plain numbers (a value per seed, or per perturbed start of
an equation gait) and returns a `Verdict` that carries the numbers it was decided on. The
report (``recipes/report.py``) gathers the numbers from the run directories and renders the
verdicts; the tests feed these functions small hand-made inputs, one per verdict branch.

The verdicts are symmetric: a claim is "yes" when our data shows it significantly (95%
intervals), "no" when they show the opposite significantly, and "not shown" otherwise. A claim
of no change ("converges", "flat") is an equivalence claim: "yes" needs the whole interval inside
a stated margin, "no" an interval clear of zero and not inside the margin. Too few values for an
interval give "n too small".
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

from snake_trl.studies.stats import fmt_ci, mean_ci, ratio_ci, welch_diff

YES, NO, NOT_SHOWN, FEW = "yes", "no", "not shown", "n too small"
LEVEL = 0.05
"""The significance level of every test (its intervals are at 1 - LEVEL)."""


@dataclass(frozen=True)
class Verdict:
    """One row of the claims table: what the paper says, what we measured, and the verdict."""

    claim: str
    paper: str
    ours: str
    verdict: str
    note: str
    numbers: dict = field(default_factory=dict)
    """What the verdict was decided on (intervals as `mean_ci` / `welch_diff` dicts)."""

    def row(self) -> list[str]:
        return [self.claim, self.paper, self.ours, self.verdict, self.note]


def direction(low: float, high: float) -> int:
    """+1 if an interval lies above 0, -1 if below, 0 if it holds 0; NaN bounds give 0."""
    if low > 0:
        return 1
    if high < 0:
        return -1
    return 0


def equivalence(low: float, high: float, margin: float) -> str:
    """The verdict on "no change": an interval inside ±margin is yes, one wholly beyond the
    margin (a change larger than it, significantly) is no, anything else is not shown."""
    if math.isnan(low) or math.isnan(high):
        return FEW
    if -margin <= low and high <= margin:
        return YES
    return NO if low > margin or high < -margin else NOT_SHOWN


def _signed(sign: int, wanted: int) -> str:
    return YES if sign == wanted else NOT_SHOWN if sign == 0 else NO


def _pct(x: float) -> str:
    return f"{x:+.0%}"


RATIO_INTERVAL = (
    "the ratio of means' interval (`stats.ratio_ci`, delta method), which carries the "
    "hand-tuned gait's own uncertainty"
)


def _relative(learned: Sequence[float], hand: Sequence[float]) -> dict:
    """``mean(learned) / mean(hand) - 1`` with `ratio_ci`'s interval: ``diff``, ``low``,
    ``high``."""
    r = ratio_ci(learned, hand)
    return {"diff": r["ratio"] - 1, "low": r["low"] - 1, "high": r["high"] - 1}


def speedup(
    learned_speed: Sequence[float],
    hand_speed: Sequence[float],
    paper: float,
    implied: float | None = None,
) -> Verdict:
    """PPO is `paper` (7.5%) faster than the equation controller: the learned gaits' speeds
    (one per seed) against the hand-tuned gait's (one per perturbed start). The paper's own
    speeds imply another size (`implied`, 16.7% from 0.35 and 0.30 m/s); both are tested."""
    d = welch_diff(learned_speed, hand_speed)
    rel = _relative(learned_speed, hand_speed)
    sizes = [paper] + ([implied] if implied is not None else [])
    if math.isnan(d["low"]):
        verdict = FEW
    else:
        faster = _signed(direction(rel["low"], rel["high"]), +1)
        held = ["consistent" if rel["low"] <= x <= rel["high"] else "excluded" for x in sizes]
        verdict = f"faster: {faster}; " + "; ".join(
            f"{x:.1%}: {h}" for x, h in zip(sizes, held, strict=True)
        )
    paper_cell = f"{paper:.1%}"
    if implied is not None:
        paper_cell += f" in the text; its speeds (0.35 vs 0.30 m/s) imply {implied:.1%}"
    return Verdict(
        "PPO is 7.5% faster than the equation controller",
        paper_cell,
        f"{_pct(rel['diff'])} [{_pct(rel['low'])}, {_pct(rel['high'])}] (Welch p = {d['p']:.2g})",
        verdict,
        "mean speed per seed against the hand-tuned gait over its perturbed starts; the interval "
        f"is {RATIO_INTERVAL}; a size is consistent when the interval holds it, excluded when "
        "not",
        {"diff": d, "relative": rel},
    )


def power_saving(
    learned: Sequence[float], hand: Sequence[float], paper: float, quantity: str
) -> Verdict:
    """PPO uses `paper` (-38%) less power than the equation controller, in `quantity` (signed
    or absolute power): "less" is the verdict, the size is reported beside it."""
    d = welch_diff(learned, hand)
    rel = _relative(learned, hand)
    verdict = FEW if math.isnan(rel["low"]) else _signed(direction(rel["low"], rel["high"]), -1)
    return Verdict(
        f"PPO uses less power than the equation controller ({quantity})",
        f"{paper:+.0%} (signed power per joint, 0.152 vs 0.247 W)"
        + ("" if quantity == "signed" else "; the paper gives no absolute power"),
        f"{_pct(rel['diff'])} [{_pct(rel['low'])}, {_pct(rel['high'])}]",
        verdict,
        f"per-seed means against the hand-tuned gait's perturbed starts, {RATIO_INTERVAL}; the "
        "paper's reward has no energy term",
        {"diff": d, "relative": rel},
    )


def matched_speed(ratios: Sequence[float], label: str, boot: dict | None = None) -> Verdict:
    """A learned gait's cost of transport over the frontier's at its own speed, one ratio per
    seed: is the learned gait cheaper than the best equation gait as fast as it? With `boot`
    (`snake_trl.studies.compare.front_ratio`) the interval is that paired bootstrap's, which
    carries the frontier's own sampling error; else the interval over the seeds."""
    if boot is None:
        ci = mean_ci(ratios)
    else:  # the seeds it rests on: finite ratios (not outside the frontier, not backwards)
        n = sum(math.isfinite(v) for v in boot["per_seed"])
        nan = {"low": math.nan, "high": math.nan} if n < 2 else {}  # one seed: no interval
        ci = {**boot, "n": n, **nan}
    costly = sum(r == math.inf for r in ratios)  # a seed that went backwards from some start
    outside = sum(math.isnan(r) for r in ratios) if boot is None else boot["outside"]
    verdict = (
        FEW if math.isnan(ci["low"]) else _signed(direction(ci["low"] - 1, ci["high"] - 1), -1)
    )
    if verdict == YES and costly:
        verdict = NOT_SHOWN  # the seeds left out are the costliest: they cannot count for it
    note = "yes means a ratio significantly below 1"
    if boot is not None:
        note += "; the interval is a bootstrap over seeds and starts, the frontier's re-drawn too"
    if costly or outside:
        note += (
            f"; of {len(ratios)} seeds, {costly} with an infinite CoT (a start that went "
            f"backwards) and {outside} outside the frontier's speeds are left out of the interval"
        )
    return Verdict(
        f"(ours) {label} saves energy at its speed (against the equation-gait frontier)",
        "not tested in the paper (it compares gaits at different speeds)",
        f"CoT {fmt_ci(ci, 3, unit='x')} the frontier's at the same speed",
        verdict,
        note,
        {"ratio": ci, "infinite": costly, "outside": outside},
    )


def sooner_but_more_power(
    time: tuple[Sequence[float], Sequence[float]],
    signed: tuple[Sequence[float], Sequence[float]],
    absolute: tuple[Sequence[float], Sequence[float]],
) -> Verdict:
    """TRPO arrives sooner but uses more power than PPO; each pair is (TRPO, PPO) per seed.

    Each part is significant in the paper's direction, significant against it, or not shown:
    "no" if any part (time, signed or absolute power) is significantly against the paper, else
    "yes" if TRPO is significantly sooner with significantly more signed power (the paper's
    quantity), else "not shown"."""
    d = {
        k: welch_diff(*pair) for k, pair in (("time", time), ("signed", signed), ("abs", absolute))
    }
    if any(math.isnan(v["low"]) for v in d.values()):
        verdict = FEW
    else:
        sign = {k: direction(v["low"], v["high"]) for k, v in d.items()}
        if sign["time"] == 1 or sign["signed"] == -1 or sign["abs"] == -1:
            verdict = NO
        elif sign["time"] == -1 and sign["signed"] == 1:
            verdict = YES
        else:
            verdict = NOT_SHOWN

    def paired(v, unit):
        return f"{v['diff']:+.2f} [{v['low']:+.2f}, {v['high']:+.2f}] {unit}"

    return Verdict(
        "TRPO arrives sooner but uses more power than PPO",
        "26 s at 0.201 W vs 28.2 s at 0.152 W",
        f"TRPO minus PPO: time {paired(d['time'], 's')}, signed q {paired(d['signed'], 'W')}, "
        f"absolute power {paired(d['abs'], 'W')}",
        verdict,
        "Welch 95% intervals of the differences over seeds",
        d,
    )


def more_efficient(
    ppo: Sequence[float], trpo: Sequence[float], paper: tuple[float, float], quantity: str
) -> Verdict:
    """PPO is more energy-efficient than TRPO: its power per seed (`quantity`, signed or
    absolute) significantly below TRPO's is "yes", significantly above is "no"."""
    d = welch_diff(ppo, trpo)
    verdict = FEW if math.isnan(d["low"]) else _signed(direction(d["low"], d["high"]), -1)
    return Verdict(
        f"PPO is more energy-efficient than TRPO ({quantity} power)",
        f"{paper[0]:g} vs {paper[1]:g} W (signed power per joint)"
        + ("" if quantity == "signed" else "; the paper gives no absolute power"),
        f"PPO {fmt_ci(mean_ci(ppo))} W, TRPO {fmt_ci(mean_ci(trpo))} W; PPO minus TRPO "
        f"{d['diff']:+.2f} [{d['low']:+.2f}, {d['high']:+.2f}] W",
        verdict,
        "per-seed means over the perturbed starts, Welch 95% interval of the difference; the "
        "two gaits run at different speeds (the matched-speed rows compare them fairly)",
        {"diff": d},
    )


def serpenoid_shape(fits: Sequence[dict], label: str, hand: dict | None) -> Verdict:
    """`label`'s gait is a lateral undulation, a serpenoid (Fig. 4), tested on its shape
    (`snake_trl.studies.gaitfit.shape_fit`: window by window, so a frequency that changes over
    the episode is tracked), one fit per seed: the share of the joint angles' variance one
    travelling sinusoid explains, and how far the joints' phase lags are from a straight line
    along the body. The bars are the hand-tuned serpenoid's own, fitted the same way from the
    same starts, at its worst start: "yes" if both intervals lie on the serpenoid's side of
    them, "no" if either lies wholly beyond its bar."""
    r2, lag = mean_ci([f["r2"] for f in fits]), mean_ci([f["lag_rms"] for f in fits])
    phi = sum(f["phi"] for f in fits) / len(fits) if fits else math.nan
    if hand is None or math.isnan(r2["low"]) or math.isnan(lag["low"]):
        verdict, bars, reference = FEW, {}, ""
    else:
        bars = {
            "r2": min(s["r2"] for s in hand["starts"]),
            "lag_rms": max(s["lag_rms"] for s in hand["starts"]),
        }
        inside = r2["low"] >= bars["r2"] and lag["high"] <= bars["lag_rms"]
        beyond = r2["high"] < bars["r2"] or lag["low"] > bars["lag_rms"]
        verdict = YES if inside else NO if beyond else NOT_SHOWN
        reference = (
            f"; the hand-tuned serpenoid's {hand['r2']:.2f} and {hand['lag_rms']:.2f} rad, at "
            f"its worst start {bars['r2']:.2f} and {bars['lag_rms']:.2f} rad"
        )
    return Verdict(
        f"{label}'s gait is a serpenoid (a travelling sinusoid)",
        'Fig. 4 ("the agent can follow the moving pattern")',
        f"window by window, a sinusoid explains {fmt_ci(r2, 2)} of the joint angles' variance "
        f"and the joints' lags are {fmt_ci(lag, 2)} rad off a straight line along the body "
        f"(its slope {phi:.2f} rad per joint){reference}",
        verdict,
        "each seed's deterministic episodes from starts 0-4, fitted over windows of two periods "
        "(the frequency tracked over the episode); a serpenoid: both at least as good as the "
        "hand-tuned serpenoid's worst start",
        {"r2": r2, "lag_rms": lag, "bars": bars},
    )


def trains_sooner(trpo: Sequence[float], ppo: Sequence[float], threshold: float) -> Verdict:
    """TRPO trains faster than PPO in the paper's sense, fewer timesteps: each run's frames
    until its binned training return first reaches `threshold` (TRPO's, PPO's; a run that never
    does counts at its budget, which favours neither); "yes" if TRPO's are significantly
    fewer."""
    d = welch_diff(trpo, ppo)
    verdict = FEW if math.isnan(d["low"]) else _signed(direction(d["low"], d["high"]), -1)
    k = {key: d[key] / 1000 for key in ("diff", "low", "high")}
    return Verdict(
        "TRPO takes fewer timesteps to train than PPO",
        '"the TRPO agent takes less time" (Sec. IV; 100k against PPO\'s 145k timesteps)',
        f"thousands of frames to a training return of {threshold:.2f}: TRPO "
        f"{fmt_ci(mean_ci([v / 1000 for v in trpo]), 1)}, PPO "
        f"{fmt_ci(mean_ci([v / 1000 for v in ppo]), 1)}; TRPO minus PPO {k['diff']:+.1f} "
        f"[{k['low']:+.1f}, {k['high']:+.1f}]",
        verdict,
        "the threshold is 90% of the way up the two algorithms' mean binned return curve; "
        "Welch 95% interval; wall-clock per run is left out (runs shared a loaded machine)",
        {"diff": d},
    )


def consistency(ppo: Sequence[float], trpo: Sequence[float], what: str) -> Verdict:
    """PPO is more consistent during training than TRPO ("TRPO can get results worse than the
    previous episode"): `what` per seed (e.g. the mean drop of the training return between
    consecutive bins), lower is more consistent."""
    d = welch_diff(ppo, trpo)
    verdict = FEW if math.isnan(d["low"]) else _signed(direction(d["low"], d["high"]), -1)
    return Verdict(
        "PPO is more consistent than TRPO during training",
        "stated, no numbers",
        f"{what}: PPO {fmt_ci(mean_ci(ppo))}, TRPO {fmt_ci(mean_ci(trpo))}; PPO minus TRPO "
        f"{d['diff']:+.2f} [{d['low']:+.2f}, {d['high']:+.2f}]",
        verdict,
        "per seed, over training; yes means PPO's significantly smaller",
        {"diff": d},
    )


def converges(rises: Sequence[float], margin: float, label: str, budget: int) -> Verdict:
    """`label` converges within `budget` frames: the rise of the training return over the
    last stretch (one per seed) lies within ±`margin`."""
    ci = mean_ci(rises)
    return Verdict(
        f"{label} converges within {budget // 1000}k frames",
        "stated (Figs. 6-7; the PPO plot runs to 145k steps)",
        f"late rise of the training return {fmt_ci(ci, 1)}, margin ±{margin:.1f}",
        equivalence(ci["low"], ci["high"], margin),
        "converged: the rise's interval lies inside the margin; not converged: it lies wholly "
        "beyond the margin (still rising, or falling)",
        {"rise": ci, "margin": margin},
    )


def approaches(
    values: Sequence[float], constant: Sequence[dict], margin: float, label: str, goal: float
) -> Verdict:
    """The late training return of `label` (one per seed) approaches the best return any
    constant action gets on its training env (`constant`: one episode per constant omega,
    `snake_trl.studies.gaitfit.constant_returns`): "yes" when the interval's lower end is at
    least that return minus `margin`, "no" when its upper end is below that.

    The paper's figure shows returns near the goal reward `goal`; that cannot be tested as
    such, since the goal is paid once and each step of the episode costs about 1 net, so
    the return is far below `goal` for every gait of the action space."""
    ci = mean_ci(values)
    best = max(constant, key=lambda e: e["episode_return"])
    bar = best["episode_return"] - margin
    if math.isnan(ci["low"]):
        verdict = FEW
    else:
        verdict = YES if ci["low"] >= bar else NO if ci["high"] < bar else NOT_SHOWN
    return Verdict(
        f"{label}'s returns approach the best a constant gait gets (the paper: {goal:g})",
        "Figs. 6-7",
        f"late training return {fmt_ci(ci, 1)}; the best constant omega, {best['omega']:g} "
        f"rad/s, returns {best['episode_return']:.1f} in {best['episode_steps']} steps "
        f"({best['speed_mps']:.2f} m/s); margin ±{margin:.1f}",
        verdict,
        f"approach: the interval's lower end within the margin of the best constant gait's "
        f"return or above; {goal:g} is out of reach (paid once at the goal, while each step "
        "costs about 1 net); the training return is the exploring policy's (its actions "
        "sampled), the constant gait's a deterministic episode",
        {"return": ci, "best": best, "margin": margin},
    )


def accelerates(changes: Sequence[float], label: str) -> Verdict:
    """`label` accelerates its frequency over an episode: the late minus early mean omega of
    the deterministic episode, one per seed."""
    ci = mean_ci(changes)
    verdict = FEW if math.isnan(ci["low"]) else _signed(direction(ci["low"], ci["high"]), +1)
    return Verdict(
        f"(ours) {label} accelerates its frequency during an episode",
        "not a paper claim (read off Figs. 4-5)",
        f"omega, last third minus first third of the episode: {fmt_ci(ci, 2)} rad/s",
        verdict,
        "per seed, the deterministic episodes from the perturbed starts",
        {"change": ci},
    )

"""Confidence intervals for results over seeds."""

from __future__ import annotations

import math

import numpy as np
from scipy import stats


def _check_confidence(confidence: float):
    if not 0 < confidence < 1:
        raise ValueError(f"confidence={confidence!r} is out of range; accepted: (0, 1)")


def mean_ci(values, confidence: float = 0.95) -> dict:
    """Mean and Student-t confidence interval of the finite `values` (NaNs are dropped).

    Returns ``mean``, ``std`` (sample, ddof=1), ``low``, ``high``, ``half_width`` and ``n``
    (how many finite values there were). With fewer than 2 values the interval is NaN.
    """
    _check_confidence(confidence)
    x = np.asarray(values, dtype=np.float64)
    x = x[np.isfinite(x)]
    n = len(x)
    mean = float(x.mean()) if n else math.nan
    if n < 2:
        return {
            "mean": mean,
            "std": math.nan,
            "low": math.nan,
            "high": math.nan,
            "half_width": math.nan,
            "n": n,
        }
    std = float(x.std(ddof=1))
    half = float(stats.t.ppf((1 + confidence) / 2, n - 1) * std / math.sqrt(n))
    return {
        "mean": mean,
        "std": std,
        "low": mean - half,
        "high": mean + half,
        "half_width": half,
        "n": n,
    }


def fmt_ci(ci: dict, digits: int = 2, positive: bool = False, unit: str = "") -> str:
    """`mean_ci`'s result as "mean [low, high]", "mean (n=1)" or "–" with no values; a `unit`
    ends the interval, or the mean when there is none ("1.2 [1.1, 1.3]x", "1.2x (n=1)").

    With ``positive`` (a quantity that cannot be negative: a time, a power, a cost of transport),
    an interval reaching below 0 says only that n is too small, and is shown as such."""
    n = ci.get("n", "?")  # a bootstrap interval (`snake_trl.studies.compare`) keeps no n
    if n == 0 or not math.isfinite(ci["mean"]):
        return "–"
    mean = f"{ci['mean']:.{digits}f}"
    if math.isnan(ci["low"]):
        return f"{mean}{unit} (n={n})"
    if positive and ci["low"] < 0:
        return f"{mean}{unit} (n={n}, too few for an interval)"
    return f"{mean} [{ci['low']:.{digits}f}, {ci['high']:.{digits}f}]{unit}"


def proportion_ci(successes: int, trials: int, confidence: float = 0.95) -> dict:
    """A success rate and its Wilson score interval (sound at 0/n and n/n, unlike mean_ci)."""
    if trials < 1 or not 0 <= successes <= trials:
        raise ValueError(
            f"successes={successes!r}, trials={trials!r}; accepted: 0 <= successes <= trials, "
            "trials >= 1"
        )
    ci = stats.binomtest(successes, trials).proportion_ci(confidence, method="wilson")
    return {"mean": successes / trials, "low": float(ci.low), "high": float(ci.high), "n": trials}


def welch_p(a, b) -> float:
    """Two-sided Welch t-test p-value for a difference in means (finite values only)."""
    a, b = (np.asarray(v, dtype=np.float64) for v in (a, b))
    a, b = a[np.isfinite(a)], b[np.isfinite(b)]
    if len(a) < 2 or len(b) < 2:
        return math.nan
    return float(stats.ttest_ind(a, b, equal_var=False).pvalue)


def welch_diff(a, b, confidence: float = 0.95) -> dict:
    """The difference of means ``mean(a) - mean(b)`` with its Welch (unequal variances) Student-t
    interval: ``diff``, ``low``, ``high``, the two-sided ``p`` of no difference, ``n_a``, ``n_b``
    (finite values only); NaN with fewer than 2 values on a side."""
    _check_confidence(confidence)
    a, b = (np.asarray(v, dtype=np.float64) for v in (a, b))
    a, b = a[np.isfinite(a)], b[np.isfinite(b)]
    out = {"diff": math.nan, "low": math.nan, "high": math.nan, "p": math.nan}
    out.update(n_a=len(a), n_b=len(b))
    if len(a) < 2 or len(b) < 2:
        return out
    va, vb = a.var(ddof=1) / len(a), b.var(ddof=1) / len(b)
    diff = float(a.mean() - b.mean())
    se = math.sqrt(va + vb)
    if se == 0:
        return {**out, "diff": diff, "low": diff, "high": diff, "p": 1.0 if diff == 0 else 0.0}
    dof = (va + vb) ** 2 / (va**2 / (len(a) - 1) + vb**2 / (len(b) - 1))
    half = float(stats.t.ppf((1 + confidence) / 2, dof) * se)
    p = float(2 * stats.t.sf(abs(diff) / se, dof))
    return {**out, "diff": diff, "low": diff - half, "high": diff + half, "p": p}


def ratio_ci(a, b, confidence: float = 0.95) -> dict:
    """The ratio of means ``mean(a) / mean(b)`` of two independent samples with its interval
    by the delta method, ``var(R) = (var(mean a) + R^2 var(mean b)) / mean(b)^2``, on Welch's
    degrees of freedom: it carries the denominator's uncertainty, which the difference's
    interval divided by ``mean(b)`` treats as exact (the two agree at a ratio of 1). Returns
    ``ratio``, ``low``, ``high`` (finite values only; NaN with fewer than 2 on a side)."""
    a, b = (np.asarray(v, dtype=np.float64) for v in (a, b))
    a, b = a[np.isfinite(a)], b[np.isfinite(b)]
    if len(a) < 2 or len(b) < 2:
        _check_confidence(confidence)
        return {"ratio": math.nan, "low": math.nan, "high": math.nan}
    sides = [(v.mean(), v.std(ddof=1), len(v)) for v in (a, b)]
    return summary_ratio_ci(*sides[0], *sides[1], confidence=confidence)


def summary_ratio_ci(
    mean_a: float,
    sd_a: float,
    n_a: int,
    mean_b: float,
    sd_b: float,
    n_b: int,
    confidence: float = 0.95,
) -> dict:
    """`ratio_ci` from each side's mean, standard deviation and count."""
    _check_confidence(confidence)
    if n_a < 2 or n_b < 2 or not all(map(math.isfinite, (mean_a, sd_a, mean_b, sd_b))):
        return {"ratio": math.nan, "low": math.nan, "high": math.nan}
    ratio = float(mean_a / mean_b)
    va, vb = sd_a**2 / n_a, ratio**2 * sd_b**2 / n_b
    if va + vb == 0:
        return {"ratio": ratio, "low": ratio, "high": ratio}
    dof = (va + vb) ** 2 / (va**2 / (n_a - 1) + vb**2 / (n_b - 1))
    half = float(stats.t.ppf((1 + confidence) / 2, dof) * math.sqrt(va + vb) / abs(mean_b))
    return {"ratio": ratio, "low": ratio - half, "high": ratio + half}


def spread_p(a, b) -> float:
    """Two-sided p-value for a difference in spread: the Brown-Forsythe test (Levene's test on
    deviations from the median), robust to non-normal values (finite values only)."""
    a, b = (np.asarray(v, dtype=np.float64) for v in (a, b))
    a, b = a[np.isfinite(a)], b[np.isfinite(b)]
    if len(a) < 2 or len(b) < 2:
        return math.nan
    return float(stats.levene(a, b, center="median").pvalue)


def holm(pvalues) -> list[float]:
    """Holm-Bonferroni adjusted p-values for a family of tests, in the order given.

    Adjusted p-values below a level keep the family-wise error rate at that level. NaNs stay NaN
    and do not count towards the family's size.
    """
    p = np.asarray(pvalues, dtype=np.float64)
    out = np.full(len(p), math.nan)
    finite = np.flatnonzero(np.isfinite(p))
    order = finite[np.argsort(p[finite], kind="stable")]
    m, running = len(order), 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * p[i]))
        out[i] = running
    return out.tolist()


def linear_trend(x, y, confidence: float = 0.95) -> dict:
    """Least-squares slope of `y` on `x`: ``slope``, its Student-t interval ``low``/``high``,
    the two-sided ``p`` of a zero slope and ``n`` (finite pairs); NaN with fewer than 3 pairs."""
    _check_confidence(confidence)
    x, y = (np.asarray(v, dtype=np.float64) for v in (x, y))
    keep = np.isfinite(x) & np.isfinite(y)
    x, y = x[keep], y[keep]
    n = len(x)
    if n < 3:
        return {"slope": math.nan, "low": math.nan, "high": math.nan, "p": math.nan, "n": n}
    fit = stats.linregress(x, y)
    half = float(stats.t.ppf((1 + confidence) / 2, n - 2) * fit.stderr)
    slope = float(fit.slope)
    return {
        "slope": slope,
        "low": slope - half,
        "high": slope + half,
        "p": float(fit.pvalue),
        "n": n,
    }


def binned(rows: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Mean value of `rows` (frames, value) in each frame bin; NaN where a bin is empty."""
    index = np.digitize(rows[:, 0], edges[1:-1], right=True)
    return np.array(
        [
            rows[index == b, 1].mean() if (index == b).any() else np.nan
            for b in range(len(edges) - 1)
        ]
    )

"""The range checks of every config value, in one message form: the key, the value and what is
accepted (``motor_force=-1 is out of range; accepted: a finite number in (0, inf)``)."""

from __future__ import annotations

import math
from numbers import Integral, Real

from snake_trl.errors import ConfigError


def check(key: str, value, low=None, high=None, *, low_open=False, high_open=False, integer=False):
    """Raise `ConfigError` unless `value` is a finite number (an integer if `integer`) between
    `low` and `high` (None: unbounded; the ends are closed unless `low_open` / `high_open`)."""
    kind = Integral if integer else Real
    ok = isinstance(value, kind) and not isinstance(value, bool) and math.isfinite(value)
    if ok and low is not None:
        ok = value > low if low_open else value >= low
    if ok and high is not None:
        ok = value < high if high_open else value <= high
    if not ok:
        left = "(" if low_open or low is None else "["
        right = ")" if high_open or high is None else "]"
        lo, hi = "-inf" if low is None else low, "inf" if high is None else high
        kind = "an integer" if integer else "a finite number"
        raise ConfigError(
            f"{key}={value!r} is out of range; accepted: {kind} in {left}{lo}, {hi}{right}"
        )


def positive(group: str, **values):
    """`check` each of `values` against (0, inf)."""
    for name, value in values.items():
        check(f"{group}.{name}", value, 0, low_open=True)


def counts(group: str, **values):
    """`check` each of `values` is an integer >= 1."""
    for name, value in values.items():
        check(f"{group}.{name}", value, 1, integer=True)


def check_numbers(key: str, value, length: int) -> tuple[float, ...]:
    """`value` as a tuple of `length` finite floats, or a `ConfigError` naming it."""
    try:
        numbers = tuple(float(v) for v in value if not isinstance(v, (bool, str)))
        ok = len(numbers) == len(value) == length and all(map(math.isfinite, numbers))
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ConfigError(f"{key}={value!r} is not accepted; accepted: {length} finite numbers")
    return numbers


MAX_SHAPE_TERMS = 8


def check_shape(key: str, value) -> tuple[float, ...]:
    """`value` as a tuple of at most `MAX_SHAPE_TERMS` finite floats in [-10, 10]."""
    try:
        numbers = tuple(float(v) for v in value if not isinstance(v, (bool, str)))
        ok = len(numbers) == len(value) <= MAX_SHAPE_TERMS
        ok = ok and all(math.isfinite(v) and abs(v) <= 10 for v in numbers)
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ConfigError(
            f"{key}={value!r} is not accepted; accepted: a list of at most {MAX_SHAPE_TERMS} "
            "finite numbers in [-10, 10] (Legendre coefficients; empty for the serpenoid)"
        )
    return numbers


def check_range(key: str, value) -> tuple[float, float]:
    """`value` as a finite ``(low, high)`` pair with low < high."""
    try:
        low, high = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ConfigError(f"{key}={value!r} is not a (low, high) pair of numbers") from None
    if not (math.isfinite(low) and math.isfinite(high) and low < high):
        raise ConfigError(f"{key}={value!r} is out of range; accepted: finite low < high")
    return low, high

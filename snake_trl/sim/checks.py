"""The range checks of every config value, in one message form: the key, the value and what is
accepted (``motor_force=-1 is out of range; accepted: a finite number in (0, inf)``)."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from numbers import Integral, Real

from snake_trl.errors import ConfigError

FLOAT32_MAX = 3.4028234663852886e38
"""The largest float32: the env's tensors are float32, so a config number beyond it is not
finite where it is used."""


def _finite(value) -> bool:
    """A finite number within float32's range (a bool is no number here)."""
    return (
        isinstance(value, Real)
        and not isinstance(value, bool)
        and math.isfinite(value)
        and abs(value) <= FLOAT32_MAX
    )


def check(key: str, value, low=None, high=None, *, low_open=False, high_open=False, integer=False):
    """Raise `ConfigError` unless `value` is a finite number (an integer if `integer`; a float
    within float32's range) between `low` and `high` (None: unbounded; the ends are closed
    unless `low_open` / `high_open`)."""
    ok = _finite(value) if not integer else isinstance(value, Integral)
    ok = ok and not isinstance(value, bool)
    if ok and low is not None:
        ok = value > low if low_open else value >= low
    if ok and high is not None:
        ok = value < high if high_open else value <= high
    if not ok:
        left = "(" if low_open or low is None else "["
        right = ")" if high_open or high is None else "]"
        lo, hi = "-inf" if low is None else low, "inf" if high is None else high
        kind = "an integer" if integer else "a finite number"
        beyond = not integer and isinstance(value, Real) and abs(value) > FLOAT32_MAX
        float32 = f" (float32: |x| <= {FLOAT32_MAX:.3g})" if beyond and math.isfinite(value) else ""
        raise ConfigError(
            f"{key}={value!r} is out of range; accepted: {kind} in {left}{lo}, {hi}{right}"
            + float32
        )


def unused(group, names: tuple[str, ...], needs: str) -> None:
    """Raise `ConfigError` if one of the fields `names` of the dataclass `group` is away from
    its default while `needs` (another setting, as ``key=value``) is not so: a setting that
    would be ignored is refused, not dropped."""
    prefix = type(group).__name__.removesuffix("Config").lower()
    for f in dataclasses.fields(group):
        value = getattr(group, f.name)
        if f.name in names and value != f.default:
            shown = [str(v).lower() if isinstance(v, bool) else repr(v) for v in (value, f.default)]
            raise ConfigError(
                f"{prefix}.{f.name}={shown[0]} has no effect without {needs}; accepted: "
                f"{needs}, or {prefix}.{f.name} left at its default {shown[1]}"
            )


def positive(group: str, **values):
    """`check` each of `values` against (0, inf)."""
    for name, value in values.items():
        check(f"{group}.{name}", value, 0, low_open=True)


def counts(group: str, **values):
    """`check` each of `values` is an integer >= 1."""
    for name, value in values.items():
        check(f"{group}.{name}", value, 1, integer=True)


def _items(value) -> list | None:
    """`value`'s items if it is a sequence (a tuple, a list, an array; not text, a mapping or
    a set, whose iteration would be taken for one), else None."""
    if isinstance(value, (str, bytes, Mapping, set, frozenset)) or not hasattr(value, "__len__"):
        return None
    try:
        return list(value)
    except TypeError:
        return None


def _numbers(value) -> tuple[float, ...] | None:
    """`value` as a tuple of floats if it is a sequence of finite numbers, else None."""
    items = _items(value)
    if items is None or not all(_finite(v) for v in items):
        return None
    return tuple(float(v) for v in items)


def check_numbers(key: str, value, length: int) -> tuple[float, ...]:
    """`value` as a tuple of `length` finite floats, or a `ConfigError` naming it."""
    numbers = _numbers(value)
    ok = numbers is not None and len(numbers) == length
    if not ok:
        raise ConfigError(f"{key}={value!r} is not accepted; accepted: {length} finite numbers")
    return numbers


MAX_SHAPE_TERMS = 8


def check_shape(key: str, value) -> tuple[float, ...]:
    """`value` as a tuple of at most `MAX_SHAPE_TERMS` finite floats in [-10, 10]."""
    numbers = _numbers(value)
    ok = numbers is not None and len(numbers) <= MAX_SHAPE_TERMS
    ok = ok and all(abs(v) <= 10 for v in numbers)
    if not ok:
        raise ConfigError(
            f"{key}={value!r} is not accepted; accepted: a list of at most {MAX_SHAPE_TERMS} "
            "finite numbers in [-10, 10] (Legendre coefficients; empty for the serpenoid)"
        )
    return numbers


def check_range(key: str, value) -> tuple[float, float]:
    """`value` as a finite ``(low, high)`` pair with low < high (a list, tuple or array of two
    numbers within float32's range)."""
    pair = _items(value)
    numbers = pair is not None and all(
        isinstance(v, Real) and not isinstance(v, bool) for v in pair
    )
    if not numbers or len(pair) != 2:
        raise ConfigError(f"{key}={value!r} is not a (low, high) pair of numbers")
    if not (all(map(_finite, pair)) and pair[0] < pair[1]):
        raise ConfigError(
            f"{key}={value!r} is out of range; accepted: finite low < high "
            f"(float32: |x| <= {FLOAT32_MAX:.3g})"
        )
    return float(pair[0]), float(pair[1])

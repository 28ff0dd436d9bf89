"""A sweep's grid: recipe x preset x joint count x seed as `RunSpec` s (`expand_grid`), the
checks of its arguments, and the integer and number lists of the commands' grid flags
(`parse_ints`, `parse_grid`, at most `MAX_VALUES` values). Imports neither torch nor torchrl."""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class RunSpec:
    """One run of a sweep: ``recipes/{recipe}.py`` on `preset`, optionally with `num_joints`."""

    recipe: str
    preset: str
    seed: int
    num_joints: int | None = None
    args: tuple[str, ...] = ()
    """Extra ``group.field=value`` arguments, the same for every run of the sweep."""

    @property
    def name(self) -> str:
        joints = "" if self.num_joints is None else f"__n{self.num_joints:02d}"
        return f"{self.recipe}__{Path(self.preset).stem}{joints}__s{self.seed}"

    def recipe_args(self, run_dir: Path) -> list[str]:
        args = [f"seed={self.seed}", f"env.preset={self.preset}"]
        if self.num_joints is not None:
            args.append(f"env.overrides.num_joints={self.num_joints}")
        return [*args, *self.args, f"logger.run_dir={run_dir}", "logger.progress_bar=false"]


TRAINING_RECIPES = ("ppo_snake", "trpo_snake")
"""The recipes a sweep runs: those whose settings are config groups (a ``Config`` dataclass)."""


def check_sweep_args(folder: Path, recipes: Sequence[str], overrides: Sequence[str], joints: bool):
    """A `ValueError` for `recipes` that are not `TRAINING_RECIPES` of `folder`, or
    `overrides` of what the sweep sets for each run itself (its seed, preset, directory and
    resume, and the joint count where `joints` are swept): such an override would win over
    the sweep's own, so that a ``__s0`` run trained seed 5."""
    training = [r for r in TRAINING_RECIPES if (Path(folder) / f"{r}.py").is_file()]
    missing = [r for r in recipes if r not in training]
    if missing:
        raise ValueError(
            f"--recipes {missing} are not training recipes in {folder}; "
            f"accepted: {', '.join(training)}"
        )
    fixed = ("seed=", "env.preset=", "logger.run_dir=", "logger.progress_bar=", "resume=")
    fixed += ("env.overrides.num_joints=",) if joints else ()
    clash = [a for a in overrides if a.startswith(fixed)]
    if clash:
        raise ValueError(
            f"overrides {clash} set what the sweep sets for each run; accepted: --seeds, "
            "--presets, --joints and --out instead (in a config= file the sweep's own win)"
        )


def expand_grid(
    recipes: Sequence[str],
    presets: Sequence[str],
    seeds: Sequence[int],
    joints: Sequence[int] = (),
    args: Sequence[str] = (),
) -> list[RunSpec]:
    """Every combination, recipe slowest and seed fastest; empty `joints` keeps each preset's."""
    for name, axis in (("recipes", recipes), ("presets", presets), ("seeds", seeds)):
        if not axis:
            raise ValueError(f"{name}=[] is empty; accepted: at least one value")
    bad = [n for n in joints if isinstance(n, bool) or not isinstance(n, int) or n < 2]
    if bad:
        raise ValueError(f"joints={bad} are out of range; accepted: integers >= 2")
    specs = [
        RunSpec(recipe, preset, int(seed), n, tuple(args))
        for recipe, preset, n, seed in itertools.product(recipes, presets, joints or [None], seeds)
    ]
    repeated = _repeated([s.name for s in specs])
    if repeated:
        raise ValueError(
            f"the grid repeats the run {', '.join(repeated)} (a recipe, preset, joint count or "
            "seed given twice); accepted: each once"
        )
    return specs


MAX_VALUES = 10_000
"""`parse_ints` refuses lists longer than this: no sweep has that many runs on one axis."""


def parse_ints(text: str, low: int = 0, high: int = 2**32 - 1) -> list[int]:
    """``"0-9"``, ``"5,10,17"`` or ``"5-8,12"`` -> a list of ints, each in [low, high]."""
    out = []
    try:
        for part in text.split(","):
            first, _, last = part.partition("-")
            first, last = int(first), int(last or first)
            if not low <= first <= last <= high:
                raise ValueError(
                    f"{part!r} is out of range; accepted: integers in [{low}, {high}], "
                    "a range written low-high"
                )
            if len(out) + last - first + 1 > MAX_VALUES:
                raise ValueError(f"{text!r} has over {MAX_VALUES} values; accepted: fewer")
            out.extend(range(first, last + 1))
    except ValueError as err:
        if "accepted" in str(err):
            raise
        raise ValueError(f"{text!r} is not accepted; accepted: e.g. 0-9 or 5,10,17") from None
    repeated = _repeated(out)
    if repeated:
        raise ValueError(
            f"{text!r} repeats {', '.join(map(str, repeated))}; accepted: each value once"
        )
    return out


def _repeated(values: list) -> list:
    """The values that occur more than once in `values`, sorted."""
    seen, repeated = set(), set()
    for v in values:
        (repeated if v in seen else seen).add(v)
    return sorted(repeated)


def parse_grid(low: float, high: float, step: float, name: str) -> list[float]:
    """The values ``low, low + step, ..., high`` (rounded to 6 decimals) of the flag `name`,
    at most `MAX_VALUES` of them; a bad or too-fine grid is a `ValueError` naming it."""

    if not (math.isfinite(low) and math.isfinite(high) and step > 0 and low <= high):
        raise ValueError(
            f"{name} {low:g} {high:g} {step:g} is not accepted; accepted: finite LOW <= HIGH "
            "and STEP > 0"
        )
    span = (high - low) / step
    if not math.isfinite(span) or span + 1 > MAX_VALUES:
        raise ValueError(f"{name} makes over {MAX_VALUES} values; accepted: at most {MAX_VALUES}")
    count = math.floor(span + 0.5) + 1
    if count > MAX_VALUES:
        raise ValueError(f"{name} makes {count} values; accepted: at most {MAX_VALUES}")
    return [round(low + k * step, 6) for k in range(count)]

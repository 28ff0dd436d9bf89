"""Markdown cells of the report's tables, and the README's results table."""

from __future__ import annotations

import math

from snake_trl.sim.keys import GAIT_METRICS
from snake_trl.studies.matched import front_ratio
from snake_trl.studies.records import Study, frontier_ratios, values
from snake_trl.studies.stats import fmt_ci, mean_ci

POSITIVE = {"time_to_target_s", "mean_abs_power_w", "cost_of_transport"}


DIGITS = {"cost_of_transport": 3, "speed_mps": 3}


def cell(ci: dict, key: str) -> str:
    return fmt_ci(ci, DIGITS.get(key, 2), positive=key in POSITIVE)


def ratio_cell(records: list[dict], front: list[dict]) -> str:
    """The cost of transport over the frontier's at the same speed: with the paired bootstrap
    of `snake_trl.studies.matched.front_ratio` (it carries the frontier's sampling error) where
    the frontier's points have their episodes, else over the seeds (or starts) alone; saying
    how many lie inside the frontier's speeds when not all."""
    boot = front_ratio(records, front)
    if boot is None:
        ratio = mean_ci(frontier_ratios(records, front))
        inside, total = ratio["n"], len(records)
    else:
        total = len(boot["per_seed"])
        inside = total - boot["outside"]
        ratio = {**boot, "n": inside}
    if not inside or not math.isfinite(ratio["mean"]):
        return "outside the frontier's speeds"
    cell = f"{fmt_ci(ratio, 2, positive=True)}x"
    if inside < total:
        cell += f" ({inside} of {total} inside the frontier's speeds)"
    return cell


def rate(rr: dict) -> str:
    return f"{rr['mean']:.0%} [{rr['low']:.0%}, {rr['high']:.0%}]"


README_MARKERS = ("<!-- results: made by python recipes/report.py -->", "<!-- /results -->")
"""The README's results table lies between these two lines; `recipes/report.py` rewrites it."""


def results_table(study: Study) -> str:
    """The README's results table: every learned gait (per seed) and equation gait (per start)
    of the 17-joint body, with the cost of transport against the frontier's at the same speed."""
    keys = ("time_to_target_s", "mean_abs_power_w", "cost_of_transport")
    lines = [
        f"| 17 joints, {study.starts} perturbed starts | n | "
        + " | ".join(GAIT_METRICS[k] for k in keys)
        + " | CoT / frontier's at the same speed |",
        "|---|---|" + "---|" * (len(keys) + 1),
    ]
    rows = [(f"PPO, {m} mode" if m != "omega" else "PPO", r) for m, r in study.modes.items()]
    rows = rows or [("PPO", study.records["PPO"])]
    rows.insert(1, ("TRPO", study.records["TRPO"]))
    for kind, name in (("hand", "hand-tuned serpenoid"), ("efficient", "optimized serpenoid")):
        gait = study.gait(kind)
        if gait:
            rows.append((f"{name} (omega {gait['omega']:.2f})", gait["episodes"]))
    for name, recs in rows:
        if not recs:
            continue
        s = {k: mean_ci(values(recs, k)) for k in keys}
        cells = [cell(s[k], k) for k in keys] + [ratio_cell(recs, study.front)]
        lines.append(f"| {name} | {len(recs)} | " + " | ".join(cells) + " |")
    lines += [
        "",
        "Mean [95% interval]: a learned gait's over its n seeds (each seed its mean over the "
        "starts), an equation gait's over its n starts.",
    ]
    return "\n".join(lines) + "\n"


def with_results(readme: str, table: str) -> str:
    """`readme` with its results table (between `README_MARKERS`) replaced by `table`."""
    start, end = README_MARKERS
    if readme.count(start) != 1 or readme.count(end) != 1 or readme.find(end) < readme.find(start):
        raise ValueError(f"the README needs one {start!r} line and one {end!r} line after it")
    head, rest = readme.split(start)
    return f"{head}{start}\n{table}{end}{rest.split(end, 1)[1]}"

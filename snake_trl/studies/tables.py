"""Markdown cells of the report's tables, the README's results table, and the wave
frontier's tables."""

from __future__ import annotations

import math

import numpy as np

from snake_trl.sim.keys import GAIT_METRICS
from snake_trl.studies.compare import front_ratio
from snake_trl.studies.frontier import frontier_cot, frontier_data
from snake_trl.studies.matched import gain_table
from snake_trl.studies.paper import HEADLINE_POWER, HEADLINE_TIME
from snake_trl.studies.records import Study, frontier_ratios, values
from snake_trl.studies.stats import fmt_ci, mean_ci, summary_ratio_ci

POSITIVE = {"time_to_target_s", "mean_abs_power_w", "cost_of_transport"}


DIGITS = {"cost_of_transport": 3, "speed_mps": 3}


def cell(ci: dict, key: str) -> str:
    return fmt_ci(ci, DIGITS.get(key, 2), positive=key in POSITIVE)


def ratio_cell(records: list[dict], front: list[dict]) -> str:
    """The cost of transport over the frontier's at the same speed: with the paired bootstrap
    of `snake_trl.studies.compare.front_ratio` (it carries the frontier's sampling error) where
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
    cell = fmt_ci(ratio, 2, positive=True, unit="x")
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
        "starts), an equation gait's over its n starts. The starts are "
        f"0-{study.starts - 1}, "
        + ("" if study.starts == 20 else "the first of the baselines' starts 0-19 ")
        + "on which the hand-tuned omega was picked and the frontier's gaits found again; the "
        "report's "
        "held-out check plays the seed study on starts 1000-1019, which no choice saw.",
    ]
    return "\n".join(lines) + "\n"


def held_out_table(study: Study) -> list[str]:
    """The seed study on the held-out starts (`Study.held_out`), against the hand-tuned gait and
    the serpenoid frontier played there too."""
    if not study.held_out:
        return []
    lines = [
        "On the held-out starts 1000-1019, which no choice saw (on the starts above the "
        "hand-tuned omega was picked and the front found again), each seed, the hand-tuned gait "
        "and the front's gaits that span the seeds' episode speeds are played again "
        "(`snake_trl.studies.matched.held_out_check`; mean [95% interval: a paired bootstrap "
        "over seeds and starts that re-draws the references, widened to the Student-t interval "
        "over the seeds where that is wider]):",
        "",
        "| gait | seeds | time to target (s) | absolute power (W) | speed (m/s) "
        "| time / hand-tuned | abs power / hand-tuned | CoT / serpenoid frontier |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for label, s in study.held_out.items():
        cells = [fmt_ci(s["time_to_target_s"], 2), fmt_ci(s["mean_abs_power_w"], 1)]
        cells += [
            fmt_ci(s["speed_mps"], 3),
            fmt_ci(s["time_ratio"], 3),
            fmt_ci(s["power_ratio"], 3),
        ]
        ratio = s.get("cot_ratio_serpenoid")
        if ratio is None or not math.isfinite(ratio["mean"]):
            cells.append("outside the frontier's speeds")
        else:
            outside = f" ({ratio['outside']} outside its speeds)" if ratio["outside"] else ""
            cells.append(f"{fmt_ci(ratio, 2)}x{outside}")
        lines.append(f"| {label} | {s['seeds']} | " + " | ".join(cells) + " |")
    return [*lines, ""]


def with_results(readme: str, table: str) -> str:
    """`readme` with its results table (between `README_MARKERS`) replaced by `table`."""
    start, end = README_MARKERS
    if readme.count(start) != 1 or readme.count(end) != 1 or readme.find(end) < readme.find(start):
        raise ValueError(f"the README needs one {start!r} line and one {end!r} line after it")
    head, rest = readme.split(start)
    return f"{head}{start}\n{table}{end}{rest.split(end, 1)[1]}"


def wave_frontier_section(study: Study) -> list[str]:
    """The travelling-wave frontier beside the serpenoid's, point by point: the paper's body
    on the report's starts, any other body on the search starts."""
    if not study.wave_front and not study.other_wave_fronts:
        return []
    lines = [
        "## The travelling-wave frontier",
        "",
        "The serpenoid is not the best equation gait on this body. A travelling wave whose "
        "amplitude grows and whose lag changes linearly along the body "
        "(`snake_trl.studies.wave`, `envs/wave_frontier.json`, made by "
        "`recipes/wave_frontier.py` of commit 3cc1caa) is searched by CMA-ES at each target "
        "speed for the "
        "least cost of transport over the search starts 0-4, its mean speed within 3% of the "
        "target and every start reached, until it improved by less than 1% over 4 generations "
        "(`python recipes/frontier.py --family wave` now searches each point to convergence); "
        "each point is then "
        "scored over the report's starts 0-19 and over the held-out starts 1000-1019, which no "
        "search saw. Mean ± standard deviation over the starts; the serpenoid frontier is "
        "interpolated at the wave gait's own speed on the report's starts, and the ratio's 95% "
        "interval (delta method) carries both sides' spread over their starts.",
        "",
    ]
    if study.wave_front:
        lines += [
            "| target (m/s) | search | speed (m/s), starts 0-19 | CoT, starts 0-19 "
            "| serpenoid frontier's CoT there | ratio | speed (m/s), held out | CoT, held out |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for p in study.wave_front:
            report, held = p["report"], p["held_out"]
            lines.append(
                f"| {p['target_speed']:.2f} | {_search(p)} | {_speed(report)} | {_cot(report)} | "
                f"{_against(report, study.front)} | {_speed(held)} | {_cot(held)} |"
            )
        lines += ["", *learned_below_wave(study.matched), ""]
    for n, (wave, serpenoid_front) in sorted(study.other_wave_fronts.items()):
        searched = frontier_data().get(str(n), {})
        rule = {
            True: "its search met its stopping rule",
            False: f"its search stopped at its trial cap ({searched.get('trials')} finished "
            "trials) before its stopping rule held, so it may still lie above the best serpenoid",
        }.get(searched.get("converged"), "searched without a stopping rule")
        lines += [
            f"On {n} joints the serpenoid frontier was scored over the search starts 0-4 only "
            f"(`envs/serpenoid_frontier.json`; {rule}), so each wave point is set against it "
            "on those starts, on which both were chosen (each optimistic by the same kind of "
            "selection); the wave point's scores on the report's and the held-out starts follow:",
            "",
            "| target (m/s) | search | speed (m/s), starts 0-4 | CoT, starts 0-4 "
            "| serpenoid frontier's CoT there | ratio | CoT, starts 0-19 | CoT, held out |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for p in wave:
            search = p["search"]
            lines.append(
                f"| {p['target_speed']:.2f} | {_search(p)} | {_speed(search)} | {_cot(search)} | "
                f"{_against(search, serpenoid_front)} | {_cot(p['report'])} | "
                f"{_cot(p['held_out'])} |"
            )
        lines.append("")
    return lines


def learned_below_wave(summary: dict | None) -> list[str]:
    """The chosen learned gait against both frontiers on the held-out starts, from
    ``recipes/matched_speed.py``'s summary, with the verdicts of the bars it is held to."""
    link = "[`wave_learning/table.md`](wave_learning/table.md)"
    try:
        name = summary["chosen"]["configuration"]
        held = summary["configurations"][name]["held_out"]
        wave, serpenoid = held["cot_ratio_wave"], held["cot_ratio_serpenoid"]
        time, power = held["time_ratio"], held["power_ratio"]
    except (KeyError, TypeError):
        return [f"Learned gaits against both frontiers on the held-out starts: {link}."]

    def ci(r: dict) -> str:
        return f"{r['mean']:.3f} [{r['low']:.3f}, {r['high']:.3f}]x"

    measured = "paired_cot_ratio" in held
    verdicts = [
        (
            "Required (the learning issue's bar): at most 0.97x the wave frontier, the "
            "interval's upper end below 1.0x",
            wave["mean"] <= 0.97 and wave["high"] < 1.0,
        ),
        ("Goal: upper end at most 0.90x the wave frontier", wave["high"] <= 0.90),
        *(
            [
                (
                    "Learning's own gain: the policy below its open-loop equivalent, start by "
                    "start, the interval's upper end below 1.0x",
                    held["paired_cot_ratio"]["high"] < 1.0,
                )
            ]
            if measured
            else []
        ),
        ("Upper end at most 0.85x the serpenoid frontier", serpenoid["high"] <= 0.85),
        (
            f"The paper's headline, on upper ends: within {HEADLINE_TIME:.3f}x the time and "
            f"{HEADLINE_POWER:.3f}x the power (the paper's ratio of signed power, applied here "
            "to absolute power)",
            time["high"] <= HEADLINE_TIME and power["high"] <= HEADLINE_POWER,
        ),
    ]
    equivalent = (
        f" Its open-loop equivalent (the same gait with no feedback) has "
        f"{ci(held['open_loop']['cot_ratio_wave'])} the wave frontier's; the policy over it, start "
        f"by start: {ci(held['paired_cot_ratio'])}."
        if measured
        else " Its open-loop equivalent is not measured (`matched_speed.py --open-loop`)."
    )
    return [
        f"**Learning below the wave frontier** ({link}, `python recipes/matched_speed.py`): "
        f"the configuration chosen on the selection starts 0-19, `{name}` "
        f"({len(wave['per_seed'])} seeds), has {ci(wave)} the wave frontier's cost of transport "
        f"at its own speed on the held-out starts 1000-1019, {ci(serpenoid)} the serpenoid "
        f"frontier's, {ci(time)} the hand-tuned gait's time and {ci(power)} its absolute "
        f"power.{equivalent} Each bar is tested on the 95% interval: "
        + "; ".join(f"{text}: **{'yes' if met else 'no'}**" for text, met in verdicts)
        + ".",
        *(gain_table(summary).splitlines() if measured else []),
    ]


def _search(point: dict) -> str:
    return f"{point['generations']} generations ({point['stopped']})"


def _speed(scores: dict) -> str:
    return f"{scores['speed_mps']:.3f} ± {scores['speed_mps_std']:.3f}"


def _cot(scores: dict) -> str:
    return f"{scores['cost_of_transport']:.4f} ± {scores['cost_of_transport_std']:.4f}"


def _against(scores: dict, front: list[dict]) -> str:
    """Two cells: the serpenoid `front`'s CoT at the speed of `scores`, and their ratio with its
    delta-method 95% interval (`summary_ratio_ci`): the wave point's spread over its starts and
    the front's, whose standard deviation is read between its two gaits around that speed as
    its CoT is (as if the two were perfectly correlated, which can only widen the interval).
    The spread of the wave point's own speed, where the front is read, is not in it. Without
    both spreads the ratio stands alone."""
    speed = scores["speed_mps"]
    serpenoid = frontier_cot(speed, front)
    if math.isnan(serpenoid):
        return "outside its speeds | –"
    ratio = scores["cost_of_transport"] / serpenoid
    speeds = [p["speed_mps"] for p in front]
    spreads = [p.get("cost_of_transport_std", math.nan) for p in front]
    r = summary_ratio_ci(
        scores["cost_of_transport"],
        scores.get("cost_of_transport_std", math.nan),
        int(scores.get("starts", 0)),
        serpenoid,
        float(np.interp(speed, speeds, spreads)),
        min(int(p.get("starts", 0)) for p in front),
    )
    if not math.isfinite(r["low"]):
        return f"{serpenoid:.4f} | {ratio:.3f}"
    return f"{serpenoid:.4f} | {ratio:.3f} [{r['low']:.3f}, {r['high']:.3f}]"


def frontier_readme(data: dict, command: str) -> str:
    """``artifacts/serpenoid/frontier/README.md`` from the frontier file `data`: how it was
    made, and each joint count's search and front."""
    lines = [
        "# The serpenoid speed-CoT frontier",
        "",
        f"Made by `{command}` (recipes/frontier.py says how; the optuna journals "
        "`study_nXX.log` let it resume, and re-running it on a finished search only rewrites "
        f"these outputs). Every gait is the mean over {data['_scored_over']}. The fronts are in "
        "`envs/serpenoid_frontier.json` (`snake_trl.studies.frontier.load_frontier`) with the "
        "trials near them (`near`; `recipes/baselines.py` re-scores the 17-joint ones on the "
        "report's starts); "
        "every trial is in `trials_nXX.csv`, the plot in `frontier.png`.",
        "",
    ]
    for n in sorted(k for k in data if k.isdigit()):
        e = data[n]
        if "stopping_rule" in e:
            space = ", ".join(f"{k} {lo:g}-{hi:g}" for k, (lo, hi) in e["space"].items())
            lines.append(
                f"- {n} joints: searched over {space}; stopping rule: {e['stopping_rule']}; "
                f"near: {e['near_rule']}."
            )
    lines += [
        "",
        "| joints | trials | reached from every start | rule met | last rounds' moves "
        "| on the front | near it | CoT at 0.30 / 0.35 / 0.50 m/s |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for n in sorted(k for k in data if k.isdigit()):
        e = data[n]
        moves = e.get("round_moves", [])[-3:]
        moves = ", ".join("inf" if m is None else f"{m:.1%}" for m in moves) or "-"
        cots = " / ".join(f"{frontier_cot(v, e['front']):.3f}" for v in (0.30, 0.35, 0.50))
        met = {True: "yes", False: "no"}.get(e.get("converged"), "-")
        lines.append(
            f"| {n} | {e['trials']} | {e['feasible']} | {met} | {moves} | {len(e['front'])} "
            f"| {len(e.get('near', []))} | {cots} |"
        )
    return "\n".join(lines) + "\n"

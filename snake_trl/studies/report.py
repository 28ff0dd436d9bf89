"""The report: the studies' runs and the baselines, pooled, tested and rendered as Markdown.

`load_study` reads the run directories and the baselines (``recipes/baselines.py``) into a
`Study`; `claim_verdicts` builds every paper claim's `snake_trl.studies.claims.Verdict` from it; the
``*_section`` functions and `render` turn it into ``REPORT.md``. ``recipes/report.py`` is the
command. A learned gait's value per seed is its mean over the perturbed starts, and its interval
is over seeds; an equation gait's interval is over the starts.
"""

from __future__ import annotations

import math

from snake_trl.sim.keys import GAIT_METRICS
from snake_trl.sim.starts import RESET_NOISE
from snake_trl.studies import claims
from snake_trl.studies.frontier import frontier_cot
from snake_trl.studies.paper import (
    PAPER_JOINTS,
    PAPER_RESULTS,
    PLANNED_JOINTS,
    PLANNED_MODES,
    PLANNED_SEEDS,
)
from snake_trl.studies.records import (
    Study,
    all_records,
    beats,
    gait_stats,
    per_joint,
    seed_intervals,
    values,
)
from snake_trl.studies.stats import fmt_ci, mean_ci
from snake_trl.studies.tables import (
    cell,
    held_out_table,
    rate,
    ratio_cell,
    wave_frontier_section,
)
from snake_trl.studies.verdicts import claim_verdicts

# -- numbers ----------------------------------------------------------------------------------


# -- sections ---------------------------------------------------------------------------------


def final_metrics_section(study: Study) -> list[str]:
    lines = [
        "## Final metrics",
        "",
        f"Learned gaits: mean [95% interval] over seeds, each seed its mean over {study.starts} "
        "perturbed starts; the reach rate is the share of seeds that reached the target from "
        f"every start. Equation gaits: mean [95% interval] over the same {study.starts} starts; "
        "the reach rate is the share of starts. Time to target counts the starts that reached.",
        *(
            [
                "",
                f"{' and '.join(study.straight)} trained from the straight start (the paper's "
                "preset has no reset noise); the rows *from the straight start* score each "
                "seed's policy from that start alone, the one it trained on.",
            ]
            if study.straight
            else []
        ),
        "",
        "| gait | n | reach rate | " + " | ".join(GAIT_METRICS.values()) + " |",
        "|---|---|---|" + "---|" * len(GAIT_METRICS),
    ]
    rows = [(label, seed_intervals(recs)) for label, recs in study.records.items() if recs]
    rows += [
        (f"{label}, from the straight start", seed_intervals(recs))
        for label, recs in study.straight.items()
    ]
    for kind, name in (
        ("hand", "hand-tuned serpenoid"),
        ("efficient", "optimized serpenoid, efficient"),
        ("fastest", "optimized serpenoid, fastest"),
    ):
        gait = study.gait(kind)
        if gait:
            label = f"{name} (A {gait['amplitude']:.3f}, omega {gait['omega']:.3f}, phi "
            rows.append((label + f"{gait['phase_offset']:.3f})", gait_stats(gait["episodes"])))
    for label, s in rows:
        cells = " | ".join(cell(s[k], k) for k in GAIT_METRICS)
        lines.append(f"| {label} | {s['seeds']} | {rate(s['reach_rate'])} | {cells} |")
    for label in ("PPO", "TRPO", "serpenoid"):
        p = PAPER_RESULTS[label]
        cells = " | ".join(str(p[k]) if k in p else "–" for k in GAIT_METRICS)
        lines.append(f"| paper: {label} | – | – | {cells} |")
    return [*lines, ""]


def claims_section(verdicts: list[claims.Verdict]) -> list[str]:
    lines = [
        "## Claims",
        "",
        "Each verdict is computed (`snake_trl.studies.claims`): **yes** when our data show the "
        "claim significantly (95% intervals), **no** when they show the opposite significantly, "
        "**not shown** otherwise; a claim of no change (converges, flat) needs its whole interval "
        "inside the stated margin for yes.",
        "",
        "| claim | paper | ours | verdict | how it is decided |",
        "|---|---|---|---|---|",
    ]
    lines += ["| " + " | ".join(v.row()) + " |" for v in verdicts]
    return [*lines, ""]


def matched_speed_section(study: Study) -> list[str]:
    lines = [
        "## At matched speed: learned gaits against the equation-gait frontier",
        "",
        "A faster gait costs more per metre, so a learned gait is compared with the cheapest "
        "equation gait that is as fast: the 17-joint speed-CoT frontier "
        f"({frontier_source(study)}), interpolated at each seed's own mean speed.",
        "",
        "| gait | seeds | speed (m/s) | cost of transport | frontier's CoT at that speed | ratio |",
        "|---|---|---|---|---|---|",
    ]
    for label, recs in study.records.items():
        if not recs:
            continue
        front = [frontier_cot(r["speed_mps"], study.front) for r in recs]
        lines.append(
            f"| {label} | {len(recs)} | {cell(mean_ci(values(recs, 'speed_mps')), 'speed_mps')} "
            f"| {cell(mean_ci(values(recs, 'cost_of_transport')), 'cost_of_transport')} | "
            f"{cell(mean_ci(front), 'cost_of_transport')} | {ratio_cell(recs, study.front)} |"
        )
    lines += ["", *held_out_table(study)]
    lines += ["![speed against cost of transport](report/speed_cot.png)", ""]
    return lines


def frontier_source(study: Study) -> str:
    from snake_trl.studies.frontier import frontier_data

    entry = frontier_data().get(str(PAPER_JOINTS), {})
    held = (
        f"until its stopping rule held ({entry.get('stopping_rule')})"
        if entry.get("converged")
        else "and its stopping rule has not held, so it may still lie above the best serpenoid"
    )
    search = (
        f"`python recipes/frontier.py` searched {entry.get('trials', 'its')} gaits over 5 "
        f"perturbed starts {held}"
    )
    if study.rescored:
        return (
            f"{search}; its front and the trials near it, {len(entry.get('near', []))} gaits of "
            f"`envs/serpenoid_frontier.json`, re-scored over the same {study.starts} starts, "
            f"{len(study.front)} of them on the front again"
        )
    return f"{search}; `envs/serpenoid_frontier.json`"


def omega_section(study: Study) -> list[str]:
    """The paper's own action space with a constant action: each omega at the paper's A and
    phi, against PPO's learned gait."""
    gaits = study.baselines.get(("omega", PAPER_JOINTS), [])
    ppo = study.records["PPO"]
    if not gaits:
        return []
    lines = [
        "## The paper's action space with a constant action",
        "",
        f"A constant omega at the paper's A = {gaits[0]['amplitude']:g} and phi = "
        f"{gaits[0]['phase_offset']:g} (the omega mode the agent acts in, holding one action), "
        f"over the {study.starts} starts. A gait beats PPO when its interval lies below PPO's "
        "on time, absolute power and cost of transport alike.",
        "",
        "| omega (rad/s) | reach rate | " + " | ".join(GAIT_METRICS.values()) + " | beats PPO |",
        "|---|---|" + "---|" * len(GAIT_METRICS) + "---|",
    ]
    learned = seed_intervals(ppo) if ppo else None
    beating = []
    for gait in gaits:
        s = gait_stats(gait["episodes"])
        won = learned is not None and beats(s, learned)
        if won:
            beating.append(gait["omega"])
        cells = " | ".join(cell(s[k], k) for k in GAIT_METRICS)
        lines.append(
            f"| {gait['omega']:.2f} | {rate(s['reach_rate'])} | {cells} | "
            f"{'yes' if won else 'no' if learned else '–'} |"
        )
    lines.append("")
    if learned is not None:
        lines += [
            "Constant omegas that beat PPO on all three: "
            + (", ".join(f"{w:.2f}" for w in beating) if beating else "none")
            + f" rad/s (PPO: {cell(learned['time_to_target_s'], 'time_to_target_s')} s, "
            f"{cell(learned['mean_abs_power_w'], 'mean_abs_power_w')} W).",
            "",
        ]
    check = study.omega_held_out
    if check:  # chosen among the omegas on these starts: a claim rests on the held-out ones
        s, ppo_held = check["held_out"], study.held_out["PPO"]
        lines += [
            f"Chosen among {check['candidates']} omegas on these starts (the least cost of "
            f"transport of those that beat PPO), omega {check['omega']:.2f} rad/s on the "
            f"held-out starts 1000-1019: {cell(s['time_to_target_s'], 'time_to_target_s')} s, "
            f"{cell(s['mean_abs_power_w'], 'mean_abs_power_w')} W, CoT "
            f"{cell(s['cost_of_transport'], 'cost_of_transport')}, against PPO's "
            f"{cell(ppo_held['time_to_target_s'], 'time_to_target_s')} s, "
            f"{cell(ppo_held['mean_abs_power_w'], 'mean_abs_power_w')} W, CoT "
            f"{cell(ppo_held['cost_of_transport'], 'cost_of_transport')} there: beats PPO "
            f"on all three, held out: **{'yes' if check['beats'] else 'no'}**.",
            "",
        ]
    return lines


def power_scale_section(study: Study) -> list[str]:
    hand = gait_stats(study.hand["episodes"])["mean_power_w"]
    paper = PAPER_RESULTS["serpenoid"]["mean_power_w"]
    return [
        "## How our watts relate to the paper's",
        "",
        f"The paper gives 0.152 W (PPO), 0.201 W (TRPO) and {paper} W (serpenoid). Our "
        f"hand-tuned gait's total signed power is {fmt_ci(hand, 2)} W, or "
        f"{hand['mean'] / PAPER_JOINTS:.3f} W per joint over its {PAPER_JOINTS} joints: the "
        "paper's values are on the scale of one joint (its Eq. 7, q_average), not of the whole "
        "body. The claims above therefore compare ratios (ours against ours), never our totals "
        "against the paper's watts.",
        "",
    ]


def optimized_choice() -> str:
    """How ``envs/optimized_serpenoid.json`` chose its gaits, as the file says."""
    from snake_trl.sim.presets import _optimized_data

    pick = _optimized_data().get(str(PAPER_JOINTS), {}).get("efficient", {})
    return pick.get("chosen_over", "one episode from a straight start")


def joint_section(study: Study) -> list[str]:
    counts = [n for n in study.joints if study.gait("hand", n)]
    if len(counts) < 2:
        return []
    lines = [
        f"## Joint count, {counts[0]} to {counts[-1]} (Fig. 8)",
        "",
        f"Every gait over the same {study.starts} starts. The optimized gait is each count's "
        "efficient pick in `envs/optimized_serpenoid.json` (`python "
        f"recipes/baselines.py --optimize`), chosen by {optimized_choice()}; its reach rate over "
        "the starts says how robust that pick is. The hand-tuned gait is the 17-joint pick at "
        "every count.",
        "",
        "| joints | PPO seeds | PPO q_average (W) | PPO cost of transport | hand-tuned q_average "
        "| hand-tuned CoT | optimized reach rate | optimized q_average | optimized CoT |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for n in counts:
        recs, hand, opt = study.joints[n], study.gait("hand", n), study.gait("efficient", n)
        cells = [
            fmt_ci(mean_ci(values(recs, "q_average_w")), 3),
            cell(mean_ci(values(recs, "cost_of_transport")), "cost_of_transport"),
            fmt_ci(mean_ci(per_joint(hand["episodes"], n)), 3),
            cell(mean_ci(values(hand["episodes"], "cost_of_transport")), "cost_of_transport"),
        ]
        if opt:
            s = gait_stats(opt["episodes"])
            cells += [
                rate(s["reach_rate"]),
                fmt_ci(mean_ci(per_joint(opt["episodes"], n)), 3),
                cell(s["cost_of_transport"], "cost_of_transport"),
            ]
        else:
            cells += ["–", "–", "–"]
        lines.append(f"| {n} | {len(recs)} | " + " | ".join(cells) + " |")
    return [*lines, "", "![power per joint against joint count](report/joints.png)", ""]


def mode_section(study: Study) -> list[str]:
    if len(study.modes) < 2:
        return []
    lines = [
        "## Action modes (PPO on the paper's body)",
        "",
        "The paper's reward in every mode. The last column is each seed's cost of transport over "
        "the 17-joint frontier's at the seed's own speed, as in the matched-speed section: below "
        "1 would be a gait cheaper than every equation gait as fast.",
        "",
        "| action mode | seeds | reach rate | "
        + " | ".join(GAIT_METRICS.values())
        + " | CoT / frontier's at the same speed |",
        "|---|---|---|" + "---|" * (len(GAIT_METRICS) + 1),
    ]
    for mode, recs in study.modes.items():
        s = seed_intervals(recs)
        cells = " | ".join(cell(s[k], k) for k in GAIT_METRICS)
        ratio = ratio_cell(recs, study.front)
        lines.append(f"| {mode} | {len(recs)} | {rate(s['reach_rate'])} | {cells} | {ratio} |")
    return [*lines, "", "![per action mode](report/action_modes.png)", ""]


def compute_section(study: Study) -> list[str]:
    every = {r["run"] + str(r["num_joints"]) + r["action_mode"]: r for r in all_records(study)}
    runs = list(every.values())
    attempts = sum(r["attempts"] for r in runs)
    total = sum(r["compute_s"] for r in runs if math.isfinite(r["compute_s"])) / 3600
    train = sum(r["train_s"] for r in runs) / 3600
    return [
        "## Compute",
        "",
        f"{len(runs)} runs, {attempts} attempts in all (a resumed run counts each attempt): "
        f"{total:.2f} h of run wall-clock ({train:.2f} h in the training loops of the final "
        "attempts), two runs at a time on the 2 cores of this machine.",
        "",
    ]


METRIC_NOTES = [
    "## Energy metrics",
    "",
    "- **Signed power** (the paper's Eq. 6-7): `q_k = 1/T ∫ tau_k phidot_k dt`, summed over "
    "joints. Braking work counts as negative, as if every motor regenerated perfectly.",
    "- **Absolute power**: `1/T ∫ sum_k |tau_k phidot_k| dt`, the work a motor without "
    "regeneration must supply; the honest basis for efficiency.",
    "- **Cost of transport**: absolute work / (m g d), dimensionless, comparable across speeds "
    "and bodies.",
    "- Power is metered with each physics substep's midpoint joint velocity, so motor work "
    "balances the kinetic energy (`tests/test_env.py`'s energy-balance tests).",
    "",
]


def pending_note(study: Study) -> list[str]:
    """Which planned runs of the joint-count and action-mode sweeps have not finished: the
    sections and verdicts that use them rest on the runs finished so far."""
    lines = []
    for name, planned, have in (
        ("joint-count", PLANNED_JOINTS, study.joints),
        ("action-mode", PLANNED_MODES, study.modes),
    ):
        seeds = {k: len(have.get(k, [])) for k in planned}
        short = [f"{k} ({n})" for k, n in seeds.items() if n < PLANNED_SEEDS]
        if short:
            done = sum(min(n, PLANNED_SEEDS) for n in seeds.values())
            lines += (
                f"**The {name} sweep is not finished**: {done} of "
                f"{PLANNED_SEEDS * len(planned)} planned runs (seeds finished, where fewer than "
                f"{PLANNED_SEEDS}: {', '.join(short)}). Its section and verdicts rest on the runs "
                "finished so far; the same sweep command resumes it.",
                "",
            )
    return lines


def render(study: Study) -> str:
    """REPORT.md from the study."""
    n = {label: len(recs) for label, recs in study.records.items()}
    lines = [
        "# Report: the paper's experiments, re-tested",
        "",
        "Made by `python recipes/report.py` from the committed run directories and baselines; "
        "every number below is computed there. The inputs come from:",
        "",
        "```bash",
        *study.commands,
        "```",
        "",
        f"Seed study: PPO {n.get('PPO', 0)}, TRPO {n.get('TRPO', 0)} finished runs. Every gait "
        f"is scored over the same {study.starts} perturbed starts (start k is the first reset "
        f"of `SnakeEnv(seed=k, reset_noise={RESET_NOISE})`). The hand-tuned gait is the paper's "
        "A and phi at the omega whose mean time to target over the starts is closest to the "
        "paper's 33 s (`recipes/baselines.py`), and the serpenoid frontier's gaits are found "
        "again on them: these are selection starts. The matched-speed section plays the seed "
        "study again on the held-out starts 1000-1019, which no choice saw.",
        "",
        *pending_note(study),
        *final_metrics_section(study),
        *claims_section(claim_verdicts(study)),
        *matched_speed_section(study),
        *wave_frontier_section(study),
        *omega_section(study),
        *power_scale_section(study),
        *joint_section(study),
        *mode_section(study),
        *METRIC_NOTES,
        "## Figures",
        "",
        "![reward curves](report/reward_curves.png)",
        "",
        *[
            f"![{a} joint angles](report/trajectories_{a.lower()}.png)\n"
            for a in study.runs
            if n.get(a) and study.trajectories
        ],
        *compute_section(study),
    ]
    return "\n".join(lines) + "\n"

"""The studies' runs as records: what the report pools and tests.

A run is a sweep's run directory (``status.json`` ok, a valid ``eval.json`` and ``last.pt``).
Its record is its final policy's mean over the perturbed starts (`snake_trl.studies.scores`), what
it was trained on (label, seed, joints, action mode) and what it cost (every attempt's seconds).
Intervals are then over seeds: one value per seed, each a mean over the same starts.
"""

from __future__ import annotations

import contextlib
import json
import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path

from snake_trl.infra.files import read_json_object
from snake_trl.infra.rundir import finished_seeds, read_eval, read_scalar, run_seed
from snake_trl.infra.status import attempts_of, read_status
from snake_trl.sim.config import SnakeConfig
from snake_trl.sim.keys import GAIT_METRICS, GAIT_PARAMETERS
from snake_trl.sim.metrics import summarize_starts
from snake_trl.sim.starts import RESET_NOISE
from snake_trl.studies.frontier import frontier_cot, load_frontier, load_near_frontier, pareto_front
from snake_trl.studies.gaitfit import constant_returns, gait_shape, run_shape
from snake_trl.studies.paper import ALGOS, PAPER_JOINTS
from snake_trl.studies.scores import run_scores
from snake_trl.studies.stats import mean_ci, proportion_ci
from snake_trl.studies.wave import load_wave_frontier, wave_frontier_counts


def finished_runs(sweep: Path) -> list[Path]:
    """The finished runs under a sweep directory (status ok, evaluation and checkpoint), in
    seed order then name."""
    return [d for d in finished_seeds(sweep) if (read_status(d) or {}).get("status") == "ok"]


def training_env(run: Path) -> dict:
    """The arguments of the env the run trained on (its checkpoint's)."""
    from snake_trl.train.checkpoints import load_checkpoint

    return load_checkpoint(Path(run) / "last.pt")["env_kwargs"]


def run_record(run: Path, cache: Path, starts: int, reset_noise: float = RESET_NOISE) -> dict:
    """One run: its means over `starts` perturbed starts (at `reset_noise`), those starts'
    ``episodes``, and its training facts."""
    from snake_trl.train.checkpoints import load_checkpoint, run_label

    checkpoint = load_checkpoint(run / "last.pt")
    env, status = checkpoint["env_kwargs"], read_status(run)
    episodes = run_scores(run, cache, starts, reset_noise)["episodes"]
    means = summarize_starts(episodes)
    n = int(env.get("num_joints", 17))
    attempts = attempts_of(status) or [{"seconds": None}]
    record = {
        "run": run.name,
        "label": run_label(checkpoint),
        "seed": run_seed(run),
        "num_joints": n,
        "action_mode": env.get("action_mode", "omega"),
        "frames": read_eval(run)["frames"],
        "starts": means["starts"],
        "reach_rate": means["reach_rate"],
        **{k: means[k] for k in GAIT_METRICS},
        "q_average_w": means["mean_power_w"] / n,  # the paper's Eq. 7
        "abs_power_per_joint_w": means["mean_abs_power_w"] / n,
        "attempts": len(attempts),
        # NaN when an attempt was not timed: its compute is unknown, not 0
        "compute_s": float(
            sum(math.nan if a["seconds"] is None else a["seconds"] for a in attempts)
        ),
        "train_s": float(
            sum(read_scalar(run, f"charts/{k}")[:, 1].sum() for k in ("collect_s", "update_s"))
        ),
    }
    if "action_early" in means:
        record["action_early"], record["action_late"] = means["action_early"], means["action_late"]
    record["episodes"] = episodes  # per start: what a bootstrap over the starts draws from
    return record


def seed_intervals(records: list[dict], keys=tuple(GAIT_METRICS)) -> dict:
    """Mean and 95% interval over seeds of each key, and the share of seeds that reached the
    target from every start (Wilson interval)."""
    everywhere = sum(r["reach_rate"] == 1.0 for r in records)
    out = {"reach_rate": proportion_ci(everywhere, len(records)), "seeds": len(records)}
    out.update({k: mean_ci([r[k] for r in records]) for k in keys})
    return out


PICKED = {"hand": "hand-tuned", "efficient": "optimized efficient", "fastest": "optimized fastest"}
"""The baseline kinds that are one chosen gait per body."""


def baseline_episodes(folder: Path, starts: int) -> dict[tuple[str, int], list[dict]]:
    """``recipes/baselines.py``'s gaits played from `starts` starts (at the report's reset
    noise): {(kind, joints): [gait dict with its episodes]}, each kind's gaits by omega. Files of
    another start count or noise are left out, and one that does not parse with a warning;
    two gaits of a `PICKED` kind for one body (a pick that changed) are an error naming them."""

    out: dict[tuple[str, int], list[dict]] = {}
    for path in sorted(Path(folder).glob("*.json")):
        try:
            data = json.loads(path.read_text())
            missing = {"kind", "num_joints", "omega", "starts", "reset_noise", "episodes"} - set(
                data
            )
            if missing:
                raise KeyError(", ".join(sorted(missing)))
        except (OSError, ValueError, KeyError, TypeError) as err:
            warnings.warn(f"{path} is not a baseline gait ({err}); left out", stacklevel=2)
            continue
        if data["starts"] == starts and data["reset_noise"] == RESET_NOISE:
            data["file"] = path.name
            out.setdefault((data["kind"], data["num_joints"]), []).append(data)
    for (kind, n), gaits in out.items():
        gaits.sort(key=lambda g: g["omega"])
        if kind in PICKED and len(gaits) > 1:
            names = ", ".join(g["file"] for g in gaits)
            raise ValueError(
                f"{folder} holds {len(gaits)} {PICKED[kind]} gaits for {n} joints ({names}); "
                "accepted: one (remove the files of the earlier pick)"
            )
    return out


@dataclass
class Study:
    """Everything the report is computed from."""

    runs: dict[str, list[Path]]
    """The seed study's run directories by label: PPO and TRPO first, then any label a run
    carries."""
    records: dict[str, list[dict]]
    """Their `run_record`s, in the same order."""
    joints: dict[int, list[dict]] = field(default_factory=dict)
    """PPO's records per joint count (the seed study's PPO at 17 unless the sweep ran 17)."""
    modes: dict[str, list[dict]] = field(default_factory=dict)
    """PPO's records per action mode (the seed study's PPO for omega)."""
    mode_runs: dict[str, list[Path]] = field(default_factory=dict)
    baselines: dict = field(default_factory=dict)
    """`baseline_episodes`: {(kind, joints): [gait with its episodes]}."""
    front: list[dict] = field(default_factory=list)
    """The serpenoid frontier (17 joints), re-scored over the report's starts where it was."""
    rescored: bool = False
    """Whether `front` is the re-scored one (`rescored_front`), not the searched one."""
    fits: dict[str, list[dict]] = field(default_factory=dict)
    """Per label, each seed's `snake_trl.studies.gaitfit.run_shape`."""
    hand_fit: dict | None = None
    """The hand-tuned gait's `gait_shape` on the paper's body."""
    straight: dict[str, list[dict]] = field(default_factory=dict)
    """Per label whose runs trained from the straight start (no reset noise), each run's
    record from that start alone: the start it trained on, beside the perturbed ones."""
    constant: dict[str, list[dict]] = field(default_factory=dict)
    """Per label whose runs act in the omega mode, `constant_returns` on their training env:
    the reference the training return is held against."""
    wave_front: list[dict] = field(default_factory=list)
    """The wave frontier's points (`snake_trl.studies.wave.load_wave_frontier`), each scored
    over the search, report and held-out starts."""
    other_wave_fronts: dict[int, tuple[list[dict], list[dict]]] = field(default_factory=dict)
    """Per other joint count: (its wave frontier's points, its serpenoid frontier as searched,
    over the search starts 0-4)."""
    matched: dict | None = None
    """``recipes/matched_speed.py``'s ``summary.json``: the chosen learned gait against both
    frontiers on the held-out starts."""
    held_out: dict = field(default_factory=dict)
    """Per label, the seed study on the held-out starts (`matched.held_out_check`)."""
    omega_held_out: dict | None = None
    """The constant omega chosen on the report's starts, tested on the held-out ones
    (`matched.held_out_omega`)."""
    starts: int = 20
    commands: list[str] = field(default_factory=list)
    trajectories: bool = True
    """Whether Figs. 4-5 were drawn (``trajectories_<label>.png``)."""

    @property
    def hand(self) -> dict:
        """The hand-tuned gait on the paper's body, with its episodes."""
        return self.baselines[("hand", PAPER_JOINTS)][0]

    def gait(self, kind: str, n: int = PAPER_JOINTS) -> dict | None:
        gaits = self.baselines.get((kind, n))
        return gaits[0] if gaits else None


def load_study(
    seeds: Path,
    baselines: Path,
    cache: Path,
    starts: int,
    joints: Path | None = None,
    modes: Path | None = None,
) -> Study:
    """Read the finished runs of the sweeps and score each over `starts` perturbed starts
    (cached in `cache`), and the baselines' gaits."""
    runs = {label: [] for label in ALGOS}  # the paper's two first, then any label a run carries
    records = {label: [] for label in ALGOS}
    for run in finished_runs(seeds):
        record = run_record(run, cache, starts)
        runs.setdefault(record["label"], []).append(run)
        records.setdefault(record["label"], []).append(record)
    for label, group in runs.items():  # each label's statistics pool one body and task
        kept = one_body(group, PAPER_JOINTS)
        records[label] = [r for run, r in zip(group, records[label], strict=True) if run in kept]
        runs[label] = kept
    study = Study(runs, records, starts=starts)
    study.fits = {label: [run_shape(r, cache) for r in group] for label, group in runs.items()}
    for label, group in runs.items():
        envs = [training_env(r) for r in group]
        if envs and all(env.get("reset_noise", 0.0) == 0.0 for env in envs):
            study.straight[label] = [run_record(r, cache, 1, reset_noise=0.0) for r in group]
        bodies = {json.dumps(env, sort_keys=True) for env in envs}
        if len(bodies) == 1 and envs[0].get("action_mode") == "omega":
            study.constant[label] = constant_returns(SnakeConfig(**envs[0]), cache)
    study.baselines = baseline_episodes(Path(baselines) / "gaits", starts)
    study.front, study.rescored = reference_front(study.baselines)
    if ("hand", PAPER_JOINTS) in study.baselines:
        hand = {k: study.hand[k] for k in GAIT_PARAMETERS}
        study.hand_fit = gait_shape(SnakeConfig.from_preset("paper"), hand, cache)
    with contextlib.suppress(ValueError):  # a body with no wave frontier shows none
        study.wave_front = load_wave_frontier(PAPER_JOINTS)
    for n in set(wave_frontier_counts()) - {PAPER_JOINTS}:
        with contextlib.suppress(ValueError):  # nor one with no serpenoid frontier
            study.other_wave_fronts[n] = (load_wave_frontier(n), load_frontier(n))
    if joints is not None:
        for run in one_body(finished_runs(joints)):
            record = run_record(run, cache, starts)
            study.joints.setdefault(record["num_joints"], []).append(record)
    if records["PPO"]:
        study.joints.setdefault(PAPER_JOINTS, records["PPO"])
        study.modes["omega"], study.mode_runs["omega"] = records["PPO"], runs["PPO"]
    if modes is not None:
        for run in finished_runs(modes):
            record = run_record(run, cache, starts)
            if record["action_mode"] != "omega":
                study.modes.setdefault(record["action_mode"], []).append(record)
                study.mode_runs.setdefault(record["action_mode"], []).append(run)
    study.joints = dict(sorted(study.joints.items()))
    return study


def one_body(runs: list[Path], num_joints: int | None = None) -> list[Path]:
    """The runs that share one body and task, read from each run's checkpoint: `num_joints`
    if given (else any count), and otherwise the settings most of them share (the start's
    reset noise may differ). The others are left out with a warning: pooled, they would mix
    bodies in one statistic."""
    envs = {run: SnakeConfig(**training_env(run)).to_dict() for run in runs}  # defaults spelt

    def body(run: Path) -> str:
        drop = ("reset_noise",) if num_joints is not None else ("reset_noise", "num_joints")
        env = {k: v for k, v in envs[run].items() if k not in drop}
        return json.dumps(env, sort_keys=True, default=str)

    fits = [r for r in runs if num_joints in (None, envs[r].get("num_joints", PAPER_JOINTS))]
    bodies = [body(r) for r in fits]
    common = max(bodies, key=bodies.count) if bodies else None
    kept = [r for r, b in zip(fits, bodies, strict=True) if b == common]
    for run in sorted(set(runs) - set(kept)):
        warnings.warn(
            f"{run} trained another body or task than its sweep's; left out", stacklevel=2
        )
    return kept


def rescored_front(
    baselines: dict, num_joints: int = PAPER_JOINTS, near: list[dict] | None = None
) -> list[dict]:
    """The frontier's gaits and the trials near it re-scored over the report's starts
    (``baselines.py --kinds frontier``), as a Pareto front again: the gaits that reached from
    every start, faster or cheaper than any other. `near` (default: the frontier file's list,
    `load_near_frontier`) says which gaits count; only when every one of them was re-scored is
    there a front, else (a stale or partial set) it is empty, with a warning."""
    gaits = baselines.get(("frontier", num_joints), [])
    if not gaits:
        return []
    near = load_near_frontier(num_joints) if near is None else near

    def key(g):
        return tuple(float(g[k]) for k in GAIT_PARAMETERS)

    played = {key(g): g for g in gaits}
    missing = [p for p in near if key(p) not in played]
    if missing:
        warnings.warn(
            f"{len(missing)} of the {len(near)} gaits near the {num_joints}-joint frontier are "
            "not re-scored (python recipes/baselines.py --kinds frontier plays them); the "
            "searched front serves",
            stacklevel=2,
        )
        return []
    points = []
    for g in (played[key(p)] for p in near):
        s = summarize_starts(g["episodes"])
        if s["reach_rate"] == 1.0:
            points.append({k: g[k] for k in GAIT_PARAMETERS} | s | {"episodes": g["episodes"]})
    return pareto_front(points)


def reference_front(baselines: dict, num_joints: int = PAPER_JOINTS) -> tuple[list[dict], bool]:
    """The serpenoid frontier a learned gait is set against, and whether it is the re-scored
    one: the front found again over the report's starts (`rescored_front`) where every gait
    near it was re-scored, else the searched one (`load_frontier`)."""
    front = rescored_front(baselines, num_joints)
    return (front, True) if front else (load_frontier(num_joints), False)


def values(episodes_or_records: list[dict], key: str) -> list[float]:
    """`key` of each episode (a gait's starts) or record (a study's seeds)."""
    return [float(e[key]) for e in episodes_or_records]


def per_joint(episodes: list[dict], n: int, key: str = "mean_power_w") -> list[float]:
    return [float(e[key]) / n for e in episodes]


def gait_stats(episodes: list[dict]) -> dict:
    """An equation gait over its starts: the reach rate and each metric's mean and interval."""
    reached = sum(bool(e["reached"]) for e in episodes)
    out = {"reach_rate": proportion_ci(reached, len(episodes)), "seeds": len(episodes)}
    out.update({k: mean_ci(values(episodes, k)) for k in GAIT_METRICS})
    return out


BEATS_KEYS = ("time_to_target_s", "mean_abs_power_w", "cost_of_transport")
"""What a gait must do better than a learned one to beat it: each interval below the learned
gait's."""


def beats(gait: dict, learned: dict) -> bool:
    """Whether each of `BEATS_KEYS`' intervals of `gait` lies below the `learned` gait's."""
    return all(gait[k]["high"] < learned[k]["low"] for k in BEATS_KEYS)


def frontier_ratios(records: list[dict], front: list[dict]) -> list[float]:
    """Each seed's cost of transport over the frontier's at the seed's own speed."""
    return [r["cost_of_transport"] / frontier_cot(r["speed_mps"], front) for r in records]


def action_change(records: list[dict]) -> list[float]:
    """Each seed's late minus early mean of its first action (omega, in omega mode)."""
    return [r["action_late"][0] - r["action_early"][0] for r in records if "action_late" in r]


def joint_rows(study: Study) -> list[dict]:
    """Per joint count, the intervals `snake_trl.studies.plots.joint_figure` draws."""
    rows = []
    for n, recs in study.joints.items():
        hand, opt = study.gait("hand", n), study.gait("efficient", n)
        if not (hand and opt):
            continue
        row = {"num_joints": n}
        for who, eps in (("hand", hand["episodes"]), ("efficient", opt["episodes"])):
            row[f"{who}_q_average_w"] = mean_ci(per_joint(eps, n))
            row[f"{who}_cost_of_transport"] = mean_ci(values(eps, "cost_of_transport"))
        row["ppo_q_average_w"] = mean_ci(values(recs, "q_average_w"))
        row["ppo_cost_of_transport"] = mean_ci(values(recs, "cost_of_transport"))
        rows.append(row)
    return rows


def all_records(study: Study) -> list[dict]:
    groups = (study.records.values(), study.joints.values(), study.modes.values())
    return [r for group in groups for recs in group for r in recs]


def baseline_start_counts(folder: Path, kind: str, num_joints: int) -> list[int]:
    """The start counts the baselines folder has a `kind` gait of `num_joints` joints for (at
    the report's reset noise): what a request for another count is told."""
    counts = set()
    for path in Path(folder).glob("*.json"):
        data = read_json_object(path) or {}
        same = (data.get("kind"), data.get("num_joints"), data.get("reset_noise"))
        if same == (kind, num_joints, RESET_NOISE) and isinstance(data.get("starts"), int):
            counts.add(data["starts"])
    return sorted(counts)

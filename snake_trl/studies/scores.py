"""A run's final policy scored over perturbed starts, cached beside its checkpoint's hash.

Start ``k`` is the first reset of ``SnakeEnv(seed=k, reset_noise=RESET_NOISE)``, the start
`snake_trl.studies.frontier.serpenoid_starts` gives the equation gaits, so learned and equation
gaits meet the same starts. A run's value for a metric is its mean over the starts; the report's
intervals are then over seeds.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
from collections import Counter
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path

import numpy as np

from snake_trl.infra.files import cached_json, machine, read_json_object, write_json_atomic
from snake_trl.sim.config import SnakeConfig
from snake_trl.sim.gym_env import GYM_ID
from snake_trl.sim.keys import GAIT_METRICS, GAIT_PARAMETERS, SHAPE_PARAMETERS
from snake_trl.sim.metrics import episode_metrics, play_policy, summarize_starts
from snake_trl.sim.single import SnakeCore
from snake_trl.sim.starts import RESET_NOISE, perturbed_start


def sha256(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def policy_episodes(checkpoint, seeds, reset_noise: float = RESET_NOISE) -> list[dict]:
    """The checkpoint's deterministic policy from each perturbed start in `seeds`, on the env
    it was trained on: one record of `SCORE_KEYS` per start."""
    from snake_trl.train.checkpoints import load_checkpoint, load_policy

    env_kwargs = load_checkpoint(checkpoint)["env_kwargs"]
    return play_policy(load_policy(checkpoint), env_kwargs, seeds, reset_noise)


def run_scores(run: Path, cache: Path, starts: int, reset_noise: float = RESET_NOISE) -> dict:
    """The run's final policy (``last.pt``) over the starts ``0..starts-1``: ``{"run",
    "sha256", "env", "reset_noise", "episodes"}``.

    Kept in ``cache/<sweep>__<run>.json`` (``..._noise<r>.json`` at another reset noise) and
    reused while the checkpoint's SHA-256 (it holds the env's arguments), the env version and
    the reset noise match; a cache of more starts serves fewer, and a cache of fewer is
    extended by the missing starts only. ``made_on`` lists the machines (`machine`) that played
    its episodes, so that one recomputed or extended elsewhere says so (`provenance_section`)."""
    run = Path(run)
    checkpoint = run / "last.pt"
    noise = "" if reset_noise == RESET_NOISE else f"_noise{reset_noise:g}"
    digest = sha256(checkpoint)
    cached = Path(cache) / f"{run.parent.name}__{run.name}{noise}.json"
    data = {"run": str(run), "sha256": digest, "env": GYM_ID, "reset_noise": reset_noise}
    episodes, made_on = [], []
    old = read_json_object(cached)  # a torn cache is made again
    if old and (old.get("sha256"), old.get("env"), old.get("reset_noise")) == (
        digest,
        GYM_ID,
        reset_noise,
    ):
        episodes, made_on = old.get("episodes", []), old.get("made_on", [UNRECORDED])
    if len(episodes) < starts:
        episodes = episodes + policy_episodes(checkpoint, range(len(episodes), starts), reset_noise)
        here = machine()
        made_on = [m for m in made_on if m != here] + [here]
        cached.parent.mkdir(parents=True, exist_ok=True)
        write_json_atomic({**data, "made_on": made_on, "episodes": episodes}, cached)
    return {**data, "starts": starts, "episodes": episodes[:starts]}


UNRECORDED = "not recorded (made before caches kept it)"


def _machine_name(m) -> str:
    """`machine`'s record as words (a record from before a field was kept leaves it out)."""
    if isinstance(m, str):
        return m
    flags = f" (flags {m['cpu_flags']})" if m.get("cpu_flags") else ""
    parts = [f"{m.get('cpu', '?')}{flags}", f"{m.get('cores', '?')} cores"]
    parts.append(f"torch {m.get('torch', '?')} on {m.get('threads', '?')} threads")
    parts += [f"pybullet {m['pybullet']}"] if m.get("pybullet") else []
    return ", ".join(parts)


def _made_on(path: Path) -> list:
    data = read_json_object(path)
    return ["unreadable"] if data is None else data.get("made_on", [UNRECORDED])


def provenance_section(cache: Path, replay: Path) -> list[str]:
    """Which machines played the episodes cached in `cache` (each JSON file's ``made_on``),
    and how far a replay on another machine moved them (``recipes/replay_check.py``'s `replay`
    file): so that a cache recomputed elsewhere does not pass silently as the same result."""
    files = sorted(Path(cache).glob("*.json"))
    counts = Counter(_machine_name(m) for path in files for m in _made_on(path))
    machines = "; ".join(f"{name}: {n}" for name, n in counts.most_common())
    lines = [
        "## Where the episodes were played",
        "",
        f"The {len(files)} cached score files of `{cache}` were played on: {machines} (a file "
        "extended on a second machine counts for both).",
    ]
    if Path(replay).is_file():
        check = json.loads(Path(replay).read_text())
        runs = check.get("runs", [])
        same = sum(
            all(m["identical"] == 1.0 for m in run.values() if isinstance(m, dict)) for run in runs
        )
        lines[-1] += (
            f" Replayed on {_machine_name(check['machine'])} (`{check['command']}`), "
            f"{same} of {len(runs)} cached runs gave every episode bit for bit, and a mean "
            f"over {check['starts']} starts moved by up to {check['largest_mean_change']:.1%}: "
            "a cache played elsewhere is a new sample of that size, not the same result."
        )
    return [*lines, ""]


def play_serpenoid(
    config: SnakeConfig, amplitude: float, omega: float, phase_offset: float, start=None
) -> dict:
    """One episode of the serpenoid from joint angles `start` (None: straight): its metrics, as
    `snake_trl.sim.metrics.episode_metrics` defines them. The gait is played as given: the
    config's action box (its ``omega_range``, say, which an agent's actions are clipped to) is
    widened to hold it, since an open-loop gait is no agent's action."""
    gait = {"amplitude": amplitude, "omega": omega, "phase_offset": phase_offset}
    box = {}
    for name, value in gait.items():
        low, high = getattr(config, f"{name}_range")
        box[f"{name}_range"] = (min(low, value), max(high, value))
    cfg = dataclasses.replace(config, action_mode="serpenoid", **gait, **box)  # its own gait
    core = SnakeCore(cfg)
    action = np.array([amplitude, omega, phase_offset], dtype=np.float64)
    try:
        core.reset(start)
        signed, absolute, progress = np.zeros(cfg.num_joints), 0.0, 0.0
        while True:
            out = core.step(action)
            signed += out["joint_power"] * cfg.step_dt
            absolute += float(out["joint_abs_power"].sum()) * cfg.step_dt
            progress += out["progress_m"]
            if out["terminated"] or out["truncated"]:
                break
    finally:
        core.close()
    return episode_metrics(
        reached=bool(out["terminated"] and not out["physics_fault"]),
        steps=round(float(out["sim_time_s"]) / cfg.control_dt),
        dt=cfg.control_dt,
        progress_m=progress,
        joint_energy_j=signed,
        abs_energy_j=absolute,
        total_mass_kg=cfg.total_mass,
        episode_return=math.nan,
    )


def score_serpenoid(
    config: SnakeConfig,
    amplitude: float,
    omega: float,
    phase_offset: float,
    seeds: Iterable[int] = range(5),
    reset_noise: float = RESET_NOISE,
) -> dict:
    """The gait over the perturbed starts `seeds`: `summarize_starts` of its episodes."""
    return summarize_starts(
        serpenoid_starts(config, amplitude, omega, phase_offset, seeds, reset_noise)
    )


def serpenoid_starts(
    config: SnakeConfig,
    amplitude: float,
    omega: float,
    phase_offset: float,
    seeds: Iterable[int] = range(5),
    reset_noise: float = RESET_NOISE,
) -> list[dict]:
    """The gait's episode from each of the perturbed starts `seeds` (`play_serpenoid`)."""
    start = functools.partial(perturbed_start, config.num_joints, reset_noise)
    return [play_serpenoid(config, amplitude, omega, phase_offset, start(k)) for k in seeds]


EPISODE_KEYS = ("reached", *GAIT_METRICS)
"""What a cached episode keeps."""
GAIT_KEYS = (*GAIT_PARAMETERS, *SHAPE_PARAMETERS)
"""What names an equation gait: the serpenoid's parameters and the wave's shape."""


def cached_episodes(path: Path, key: dict, compute: Callable[[], list[dict]]) -> list[dict]:
    """The episodes (their `EPISODE_KEYS`) cached in `path` for `key` (`cached_json`)."""
    return cached_json(
        path, key, lambda: [{k: e[k] for k in EPISODE_KEYS} for e in compute()], "episodes"
    )


def policy_starts(run: Path, seeds: Sequence[int], cache: Path) -> list[dict]:
    """The run's final deterministic policy (``last.pt``) from each start in `seeds`, cached
    by the checkpoint's SHA-256, the env id, the reset noise and the starts."""
    checkpoint = Path(run) / "last.pt"
    key = {
        "sha256": sha256(checkpoint),
        "env": GYM_ID,
        "reset_noise": RESET_NOISE,
        "starts": list(seeds),
    }
    name = f"{Path(run).parent.name}__{Path(run).name}__{seeds[0]}-{seeds[-1]}.json"
    return cached_episodes(Path(cache) / name, key, lambda: policy_episodes(checkpoint, seeds))


def gait_starts(config, gait: dict, seeds: Sequence[int], cache: Path) -> list[dict]:
    """The equation gait `gait` (A, omega, phi and optionally a wave shape) on the body of
    `config` from each start in `seeds`, cached by the gait, the body and the starts."""
    shape = {k: tuple(gait.get(k, ())) for k in ("amplitude_shape", "phase_shape")}
    shaped = dataclasses.replace(config, **shape)
    body = {k: v for k, v in shaped.to_dict().items() if k not in ("action_mode", *GAIT_KEYS)}
    key = {
        "gait": {k: list(v) if isinstance(v, tuple) else v for k, v in {**gait, **shape}.items()},
        "body": json.loads(json.dumps(body)),
        "env": GYM_ID,
        "reset_noise": RESET_NOISE,
        "starts": list(seeds),
    }
    digest = hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:16]
    params = (gait["amplitude"], gait["omega"], gait["phase_offset"])
    return cached_episodes(
        Path(cache) / f"gait__{digest}.json",
        key,
        lambda: serpenoid_starts(shaped, *params, seeds, RESET_NOISE),
    )


def metric_array(episodes: list[dict], key: str) -> np.ndarray:
    """One metric over the starts, float (a miss's NaN time stays NaN)."""
    return np.array([np.nan if e[key] is None else e[key] for e in episodes], dtype=float)

"""A run's final policy scored over perturbed starts, cached beside its checkpoint's hash.

Start ``k`` is the first reset of ``SnakeEnv(seed=k, reset_noise=RESET_NOISE)``, the start
`snake_trl.studies.frontier.serpenoid_starts` gives the equation gaits, so learned and equation
gaits meet the same starts. A run's value for a metric is its mean over the starts; the report's
intervals are then over seeds.
"""

from __future__ import annotations

import hashlib
import json
from collections import Counter
from pathlib import Path

from snake_trl.infra.files import machine, read_json_object, write_json_atomic
from snake_trl.sim.metrics import RESET_NOISE, play_policy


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
    from snake_trl.sim.gym_env import GYM_ID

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
        lines[-1] += (
            f" Replayed on {_machine_name(check['machine'])} (`{check['command']}`), a mean "
            f"over {check['starts']} starts moved by up to {check['largest_mean_change']:.1%}: "
            "a cache played elsewhere is a new sample of that size, not the same result."
        )
    return [*lines, ""]

"""The named gaits: the hand-tuned one (the ``paper`` preset's) and the optimized serpenoid of
each joint count (``envs/optimized_serpenoid.json``). Presets themselves are
`snake_trl.sim.config.load_preset`'s."""

from __future__ import annotations

import json

from snake_trl.sim.config import SnakeConfig, load_preset, preset_folder
from snake_trl.sim.keys import GAIT_PARAMETERS


def hand_tuned_gait() -> dict:
    """The hand-tuned equation controller's A, omega and phi: the paper preset's."""
    config = SnakeConfig(**load_preset("paper"))
    return {k: getattr(config, k) for k in GAIT_PARAMETERS}


GAIT_KINDS = ("efficient", "fastest")


def optimized_gait(num_joints: int, kind: str = "efficient") -> dict:
    """The optimized serpenoid for `num_joints`, from ``envs/optimized_serpenoid.json``.

    ``kind="efficient"``: the least cost of transport, ``"fastest"``: the shortest time to
    target, each among the gaits that reached from the most perturbed starts of its choice.
    Returns the gait's ``amplitude``, ``omega`` and ``phase_offset`` (keyword arguments for
    `SnakeEnv`) and its means over those starts. ``recipes/baselines.py --optimize``
    writes the file.
    """
    if kind not in GAIT_KINDS:
        raise ValueError(f"kind={kind!r} is not known; accepted: {', '.join(GAIT_KINDS)}")
    data = _optimized_data()
    counts = optimized_gait_counts(data)
    if num_joints not in counts:
        raise ValueError(
            f"num_joints={num_joints!r} has no optimized gait; accepted: {counts} "
            "(python recipes/baselines.py --optimize --joints N adds one)"
        )
    return dict(data[str(num_joints)][kind])


def optimized_gait_counts(data: dict | None = None) -> list[int]:
    """The joint counts ``envs/optimized_serpenoid.json`` holds a gait for."""
    data = _optimized_data() if data is None else data
    return sorted(int(k) for k in data if k.isdigit() and data[k])


def _optimized_data() -> dict:
    return json.loads(preset_folder().joinpath("optimized_serpenoid.json").read_text())

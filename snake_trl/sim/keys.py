"""The step keys: one table that the TorchRL specs, the TensorDicts, the Gymnasium ``info`` and
`SnakeEnv`'s docstring are all made from. A new key is one row here plus the line in
`snake_trl.sim.batch.SnakeBatch` that computes it."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class StepKey:
    name: str
    width: int | str
    """Values per snake: a number, "joints" (one per joint) or "observation"."""
    unit: str
    doc: str
    observed: bool = True
    """A reset reports it too (and a physics fault repeats its last good value); the others
    exist only after a step (a reset reports zeros)."""

    def size(self, config) -> int:
        if self.width == "joints":
            return config.num_joints
        if self.width == "observation":
            return config.observation_size
        return int(self.width)


STEP_KEYS = (
    StepKey("observation", "observation", "", "the policy's input (the table above)"),
    StepKey("head_position", 2, "m", "head (x, y)"),
    StepKey("centroid_position", 2, "m", "centroid (x, y), the mean of the spheres"),
    StepKey("centroid_velocity", 2, "m/s", "centroid (x, y) velocity over the step"),
    StepKey("distance_to_target_m", 1, "m", "the head's distance to the goal"),
    StepKey("sim_time_s", 1, "s", "time at the end of the step"),
    StepKey("joint_angle", "joints", "rad", "joint angles"),
    StepKey(
        "progress_m", 1, "m", "the head's progress toward the target this step", observed=False
    ),
    StepKey(
        "joint_power",
        "joints",
        "W",
        "per joint, the mean of tau * phidot over the physics substeps (signed: braking "
        "cancels driving), with PyBullet's applied motor torque and the joint's midpoint "
        "velocity over each substep, so the work balances the kinetic energy",
        observed=False,
    ),
    StepKey(
        "joint_abs_power",
        "joints",
        "W",
        "per joint, the mean of abs(tau * phidot) over the substeps: the work a motor without "
        "regeneration supplies",
        observed=False,
    ),
)
"""Every float value a step reports besides the reward, in this order."""

OBSERVED = tuple(k.name for k in STEP_KEYS if k.observed)
INFO_KEYS = tuple(k.name for k in STEP_KEYS if k.name != "observation")
"""What the Gymnasium env puts in ``info`` (with ``reward_terms`` and ``physics_fault``)."""


GAIT_METRICS = {
    "time_to_target_s": "time to target (s)",
    "speed_mps": "speed (m/s)",
    "mean_power_w": "signed power q (W)",
    "mean_abs_power_w": "absolute power (W)",
    "cost_of_transport": "cost of transport",
}
"""The metrics every gait is scored on (`snake_trl.sim.metrics.episode_metrics` defines them), with
their labels for tables."""


GAIT_PARAMETERS = ("amplitude", "omega", "phase_offset")
"""The serpenoid's parameters A, omega and phi, as `SnakeConfig` fields."""
SHAPE_PARAMETERS = ("amplitude_shape", "phase_shape")
"""The wave's shape along the body, as `SnakeConfig` fields (empty: the serpenoid)."""
EPISODE_KEYS = ("episode_return", "episode_steps", *GAIT_METRICS, "reached", "physics_fault")
"""What every finished episode records (`snake_trl.sim.metrics.episode_metrics`): the training
logs' ``train/*`` scalars and a run's ``eval.json`` episodes."""
SCORE_KEYS = ("reached", *GAIT_METRICS, "episode_steps", "action_early", "action_late")
"""What a scored start keeps of its episode (`snake_trl.sim.metrics.play_policy`): the gait
metrics and the mean action over the episode's first and last thirds."""


def _shape(key: StepKey) -> str:
    return {"joints": "(N,)", "observation": "(see above)"}.get(key.width, f"({key.width},)")


def key_table() -> str:
    """The step keys as a Markdown table, for docstrings and the README."""
    rows = [
        "| Key | Shape | Unit | Meaning |",
        "|-----|-------|------|---------|",
        *(f"| ``{k.name}`` | {_shape(k)} | {k.unit} | {k.doc} |" for k in STEP_KEYS),
    ]
    return "\n".join(rows)

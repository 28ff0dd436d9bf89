"""One snake: `SnakeBatch` of one, with unbatched outputs."""

from __future__ import annotations

import numpy as np

from snake_trl.sim.batch import SnakeBatch
from snake_trl.sim.config import SnakeConfig


class SnakeCore:
    """One snake and its task: `SnakeBatch` of one, with unbatched outputs (arrays lose the
    snake axis, scalars are Python numbers). `snake_trl.sim.gym_env` and the open-loop gait scoring
    use it; `SnakeEnv` uses `SnakeBatch` itself."""

    def __init__(self, config: SnakeConfig):
        self.config = config
        self.batch = SnakeBatch(config, 1)
        self._bounds = (config.action_low, config.action_high)  # an action's, checked each step

    client = property(lambda self: self.batch.bodies[0].client)
    body = property(lambda self: self.batch.bodies[0].body)
    joint_ids = property(lambda self: self.batch.bodies[0].joint_ids)
    _cid = property(lambda self: self.batch.bodies[0].cid)
    steps = property(lambda self: int(self.batch.steps[0]))
    joint_velocity = property(lambda self: self.batch.joint_velocity[0])

    def reset(self, joint_angles: np.ndarray | None = None) -> dict:
        """A new episode, from `joint_angles` (rad, one per joint) or the config's start."""
        if joint_angles is not None:
            joint_angles = _reals(joint_angles, (self.config.num_joints,), "joint_angles")
        return _single(self.batch.reset(None, [joint_angles]))

    def step(self, action: np.ndarray) -> dict:
        """One decision. `action` is real numbers (ints, or floats of any width) of the action's
        shape, or one number where the action is one; out-of-range values are clipped to its
        bounds. Text, booleans and complex numbers are refused, as `SnakeEnv` refuses them."""
        action = _reals(action, self._bounds[0].shape, "action", self._bounds)
        return _single(self.batch.step(action[None]))

    def render(self) -> np.ndarray:
        return self.batch.render(0)

    def close(self):
        self.batch.close()


def _single(out: dict) -> dict:
    """Row 0 of a batch's outputs: arrays per snake become arrays, numbers become numbers."""
    single = {}
    for key, value in out.items():
        if isinstance(value, dict):
            single[key] = {k: v[0].item() for k, v in value.items()}
        else:
            row = value[0]
            single[key] = row.item() if np.ndim(row) == 0 else row
    return single


def _reals(value, shape: tuple, name: str, bounds=None) -> np.ndarray:
    """`value` as a float64 array of `shape` (one number fills a shape of one), or a
    `ValueError` naming it and what is accepted (within `bounds`, (low, high), if given)."""
    raw = np.asarray(value) if not isinstance(value, str) else None
    if raw is None or raw.dtype.kind not in "iuf":
        within = "" if bounds is None else f" in [{bounds[0].tolist()}, {bounds[1].tolist()}]"
        raise ValueError(
            f"{name} {value!r} is not real numbers; accepted: an array of shape {shape}{within}"
        )
    if raw.shape != shape and not (raw.shape == () and shape == (1,)):
        raise ValueError(f"{name} of shape {raw.shape} does not fit; accepted: shape {shape}")
    array = raw.astype(np.float64).reshape(shape)
    if not np.isfinite(array).all():
        raise ValueError(
            f"{name} {array.tolist()} is not finite; accepted: finite values"
            + (" (out-of-range values are clipped to the bounds)" if bounds is not None else "")
        )
    return array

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

    client = property(lambda self: self.batch.bodies[0].client)
    body = property(lambda self: self.batch.bodies[0].body)
    joint_ids = property(lambda self: self.batch.bodies[0].joint_ids)
    _cid = property(lambda self: self.batch.bodies[0].cid)
    steps = property(lambda self: int(self.batch.steps[0]))
    joint_velocity = property(lambda self: self.batch.joint_velocity[0])

    def reset(self, joint_angles: np.ndarray | None = None) -> dict:
        return _single(self.batch.reset(None, [joint_angles]))

    def step(self, action: np.ndarray) -> dict:
        return _single(self.batch.step(np.asarray(action, dtype=np.float64)[None]))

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

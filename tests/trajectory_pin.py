"""The trajectory pin: rollouts of fixed seeds and actions, reduced to digests and a few sums.

    python tests/trajectory_pin.py    # rewrite tests/data/trajectory_pin.json

`test_trajectory_pin` replays them and demands bit-identical output, so an optimization of the
hot path cannot change the physics, the power metering or the reward unnoticed. Rewrite the pin
only for a change that is meant to alter the physics, and say so in its commit.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from conftest import play, random_actions

from snake_trl import SnakeEnv

PIN = Path(__file__).parent / "data" / "trajectory_pin.json"
CASES = {
    "paper_omega_17": {"num_joints": 17, "action_mode": "omega", "seed": 0},
    "serpenoid_5_reset_noise": {
        "num_joints": 5,
        "action_mode": "serpenoid",
        "seed": 3,
        "reset_noise": 0.1,
    },
    "joints_8": {"num_joints": 8, "action_mode": "joints", "seed": 1},
}
KEYS = ("observation", "reward", "joint_power", "joint_abs_power", "joint_angle", "done")
STEPS, ACTION_SEED = 90, 7


def rollout_digest(kwargs: dict) -> dict:
    env = SnakeEnv(**kwargs)
    try:
        td = play(env, random_actions(env, STEPS, seed=ACTION_SEED))
    finally:
        env.close()
    return {
        "sha256": {
            k: hashlib.sha256(td[k].contiguous().numpy().tobytes()).hexdigest() for k in KEYS
        },
        "final_observation": td["observation"][-1].tolist(),
        "return": td["reward"].double().sum().item(),
        "abs_energy_j": td["joint_abs_power"].double().sum().item() / 30,
    }


if __name__ == "__main__":
    PIN.parent.mkdir(exist_ok=True)
    PIN.write_text(json.dumps({k: rollout_digest(v) for k, v in CASES.items()}, indent=1) + "\n")
    print(f"wrote {PIN}")

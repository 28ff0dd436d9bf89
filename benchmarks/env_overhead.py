"""Env overhead: `SnakeEnv` rollout steps/s against a bare PyBullet loop on the same body.

    python benchmarks/env_overhead.py                 # 17 joints, 5 rounds of 600 steps
    python benchmarks/env_overhead.py --joints 5-18   # the cost-growth table

Three copies of the body, built by `SnakeCore`, crawl the same serpenoid side by side in this
process: the bare loop (the same motor commands and 8 substeps per control step, nothing read
back), `SnakeCore.step` (the same, plus energy metering at every substep, observation and
reward) and `SnakeEnv.step` (all that as TensorDicts, through TorchRL's `EnvBase.step`). They
take turns one control step at a time, each timed on its own, so a slow spell of the machine
hits all three alike. A fourth side, the floor, is `SnakeEnv.step` on a step the core already
computed: TorchRL's step machinery and our TensorDict output with no physics in between, so
what the wrapper costs when the caches are not cooled by the physics.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch
from bare import bare_control_step

from snake_trl import SnakeEnv
from snake_trl.infra.grid import parse_ints
from snake_trl.sim.batch import SnakeBatch
from snake_trl.sim.config import SnakeConfig
from snake_trl.sim.single import SnakeCore


class _Floor(SnakeEnv):
    """SnakeEnv's specs and output with no physics: each step returns one precomputed step."""

    def _step(self, tensordict):
        return self._to_tensordict(self._computed)


def measure(num_joints: int, steps: int) -> dict:
    """Steps/s of the three sides, stepped in lock-step: one control step of each in turn."""
    bare = SnakeBatch(SnakeConfig(num_joints=num_joints), 1)
    core = SnakeCore(SnakeConfig(num_joints=num_joints))
    env = SnakeEnv(num_joints, seed=0)
    bare.reset(), core.reset()
    td = env.reset()
    floor = _Floor(num_joints, seed=0)
    floor_td = floor.reset()
    floor._computed = floor.batch.step(np.array([[floor.config.omega]]))
    cfg, body = bare.config, bare.bodies[0]
    action = np.array([cfg.omega])
    env_action = torch.tensor([cfg.omega])
    seconds = {"bare": 0.0, "core": 0.0, "env": 0.0, "floor": 0.0}
    clock = time.perf_counter
    for _ in range(steps):
        target = bare.joint_targets(action[None])[0].tolist()  # the commands core and env send
        start = clock()
        bare_control_step(body, target)
        middle = clock()
        core.step(action)
        end = clock()
        td["action"] = env_action
        td = env.step(td)["next"]
        done = clock()
        floor_td["action"] = env_action
        floor_td = floor.step(floor_td)["next"]
        seconds["bare"] += middle - start
        seconds["core"] += end - middle
        seconds["env"] += done - end
        seconds["floor"] += clock() - done
    bare.close(), core.close(), env.close(), floor.close()
    us = {k: 1e6 * v / steps for k, v in seconds.items()}  # microseconds per control step
    return {
        "num_joints": num_joints,
        **{k: steps / v for k, v in seconds.items()},
        "env_ratio": seconds["bare"] / seconds["env"],
        "core_us": us["core"] - us["bare"],
        "wrapper_us": us["env"] - us["core"],
        "floor_us": us["floor"],
    }


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--joints", type=parse_ints, default=[17], help="e.g. 17 or 5-18")
    parser.add_argument("--steps", type=int, default=900, help="control steps (30 s of sim)")
    args = parser.parse_args()
    if args.steps < 1:
        parser.error(f"--steps {args.steps} is out of range; accepted: >= 1")
    torch.set_num_threads(1)
    print(
        "| joints | bare PyBullet (steps/s) | SnakeCore | SnakeEnv | SnakeEnv / bare | "
        "core over bare (us/step) | wrapper over core (us/step) | wrapper floor (us/step) |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for n in args.joints:
        r = measure(n, args.steps)
        print(
            f"| {n} | {r['bare']:.0f} | {r['core']:.0f} | {r['env']:.0f} | {r['env_ratio']:.3f} "
            f"| {r['core_us']:.0f} | {r['wrapper_us']:.0f} | {r['floor_us']:.0f} |"
        )


if __name__ == "__main__":
    main()

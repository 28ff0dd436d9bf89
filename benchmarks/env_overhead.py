"""Env overhead: `SnakeEnv` rollout steps/s against a bare PyBullet loop on the same body.

    python benchmarks/env_overhead.py                 # 17 joints, 5 rounds of 600 steps
    python benchmarks/env_overhead.py --joints 5-18   # the cost-growth table

Three copies of the body, built by `SnakeCore`, crawl the same serpenoid side by side in this
process: the bare loop (the same motor commands and 8 substeps per control step, nothing read
back), `SnakeCore.step` (the same, plus energy metering at every substep, observation and
reward) and `SnakeEnv.step` (all that as TensorDicts, through TorchRL's `EnvBase.step`). They
take turns one control step at a time, each timed on its own, so a slow spell of the machine
hits all three alike.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import pybullet
import torch

from snake_trl import SnakeEnv
from snake_trl.core import SnakeConfig, SnakeCore
from snake_trl.sweep import parse_ints


def measure(num_joints: int, steps: int) -> dict:
    """Steps/s of the three sides, stepped in lock-step: one control step of each in turn."""
    bare = SnakeCore(SnakeConfig(num_joints=num_joints))
    core = SnakeCore(SnakeConfig(num_joints=num_joints))
    env = SnakeEnv(num_joints, seed=0)
    bare.reset(), core.reset()
    td = env.reset()
    cfg, cid, body, ids = bare.config, bare.client._client, bare.body, bare.joint_ids
    forces = [cfg.motor_force] * num_joints
    action = np.array([cfg.omega])
    env_action = torch.tensor([cfg.omega])
    seconds = {"bare": 0.0, "core": 0.0, "env": 0.0}
    clock = time.perf_counter
    for _ in range(steps):
        target = bare.joint_targets(action).tolist()  # the same commands core and env send
        start = clock()
        pybullet.setJointMotorControlArray(
            body,
            ids,
            pybullet.POSITION_CONTROL,
            targetPositions=target,
            forces=forces,
            physicsClientId=cid,
        )
        for _ in range(cfg.substeps):
            pybullet.stepSimulation(physicsClientId=cid)
        middle = clock()
        core.step(action)
        end = clock()
        td["action"] = env_action
        td = env.step(td)["next"]
        seconds["bare"] += middle - start
        seconds["core"] += end - middle
        seconds["env"] += clock() - end
    bare.close(), core.close(), env.close()
    rates = {k: steps / v for k, v in seconds.items()}
    return {"num_joints": num_joints, **rates, "env_ratio": rates["env"] / rates["bare"]}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--joints", type=parse_ints, default=[17], help="e.g. 17 or 5-18")
    parser.add_argument("--steps", type=int, default=900, help="control steps (30 s of sim)")
    args = parser.parse_args()
    if args.steps < 1:
        parser.error(f"--steps {args.steps} is out of range; accepted: >= 1")
    torch.set_num_threads(1)
    print("| joints | bare PyBullet (steps/s) | SnakeCore | SnakeEnv | SnakeEnv / bare |")
    print("|---|---|---|---|---|")
    for n in args.joints:
        r = measure(n, args.steps)
        print(
            f"| {n} | {r['bare']:.0f} | {r['core']:.0f} | {r['env']:.0f} | {r['env_ratio']:.3f} |"
        )


if __name__ == "__main__":
    main()

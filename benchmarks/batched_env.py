"""Batched env: per-snake control steps/s of `SnakeEnv(num_envs=N)` against a bare PyBullet loop.

    python benchmarks/batched_env.py                    # 17 joints, N = 8
    python benchmarks/batched_env.py --joints 5-18      # steps/s against joint count
    python benchmarks/batched_env.py --num-envs 1,2,4,8,16

Both sides run in this process, in lock-step: one control step of the batched env (all N
snakes: the physics, the energy metering at every substep, observation, reward, the TorchRL
step and its TensorDict), then N control steps of a bare loop on one body of the same build (the
same motor commands and 8 substeps per control step, nothing read back, no Python around it),
each timed on its own, so a slow spell of the machine hits both alike. The ratio is the bare
loop's time per snake-step over the batched env's: 1.0 means the env costs nothing on top of
the physics.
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


def measure(num_joints: int, num_envs: int, steps: int) -> dict:
    env = SnakeEnv(num_joints, seed=0, num_envs=num_envs)
    bare = SnakeBatch(SnakeConfig(num_joints=num_joints), 1)
    td = env.reset()
    bare.reset()
    body = bare.bodies[0]
    cfg = bare.config
    action = torch.full((num_envs, 1), cfg.omega)
    omega = np.array([[cfg.omega]])
    seconds, clock = {"env": 0.0, "bare": 0.0}, time.perf_counter
    for _ in range(steps):
        start = clock()
        td["action"] = action
        td = env.step(td)["next"]
        middle = clock()
        for _ in range(num_envs):
            target = bare.joint_targets(omega)[0].tolist()  # outside the timed bare loop below
            begin = clock()
            bare_control_step(body, target)
            seconds["bare"] += clock() - begin
        seconds["env"] += middle - start
    env.close(), bare.close()
    snake_steps = steps * num_envs
    return {
        "num_joints": num_joints,
        "num_envs": num_envs,
        "env": snake_steps / seconds["env"],
        "bare": snake_steps / seconds["bare"],
        "ratio": seconds["bare"] / seconds["env"],
    }


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--joints", type=parse_ints, default=[17], help="e.g. 17 or 5-18")
    parser.add_argument("--num-envs", type=parse_ints, default=[8], help="e.g. 8 or 1,2,4,8")
    parser.add_argument("--steps", type=int, default=300, help="control steps of the batch")
    args = parser.parse_args()
    if args.steps < 1:
        parser.error(f"--steps {args.steps} is out of range; accepted: >= 1")
    torch.set_num_threads(1)
    print(
        "| joints | snakes | bare PyBullet (steps/s) | batched SnakeEnv (snake-steps/s) | ratio |"
    )
    print("|---|---|---|---|---|")
    for n in args.joints:
        for envs in args.num_envs:
            r = measure(n, envs, args.steps)
            print(f"| {n} | {envs} | {r['bare']:.0f} | {r['env']:.0f} | {r['ratio']:.3f} |")


if __name__ == "__main__":
    main()

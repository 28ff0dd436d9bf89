"""N snakes and the task around them, vectorized over the batch in NumPy.

`SnakeBatch` is the one implementation of the gait integration, the metering, the reward and
the episode end. `snake_trl.SnakeEnv` (TorchRL) uses it directly, and `SnakeCore` (one snake,
`snake_trl.sim.single`) wraps it for the Gymnasium env and the open-loop gait scoring, so all
of them speak for the same physics.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from snake_trl.sim.actions import ACTION_MODES
from snake_trl.sim.body import Body, dots, norms, pybullet, substep_power, yaw
from snake_trl.sim.checks import check
from snake_trl.sim.config import GRAVITY, PLAUSIBLE_ACCELERATION, SnakeConfig
from snake_trl.sim.keys import OBSERVED
from snake_trl.sim.rewards import TERMS, Step


class SnakeBatch:
    """N snakes, each in its own PyBullet DIRECT client, and the task around them, vectorized.

    The physics runs snake by snake (one ``setJointMotorControlArray`` and ``substeps``
    ``stepSimulation`` calls each per control step); the metering, the link states, the
    observation, the reward and the episode end are NumPy over the batch, with every row
    computed exactly as for a snake alone. Every output is an array with the snake as its
    first axis. Each body lies along +y with its head (the base link) at the origin, so
    "forward" is -y and the target sits at (0, -target_distance), the paper's [0, -10].
    """

    def __init__(self, config: SnakeConfig, num_snakes: int = 1):
        check("num_snakes", num_snakes, 1, 4096, integer=True)
        self.config, self.num_snakes = config, num_snakes
        self.bodies = [Body(config) for _ in range(num_snakes)]
        self.action_low, self.action_high = config.action_low, config.action_high
        self.target_direction = np.array([0.0, -1.0])
        self.target = self.target_direction * config.target_distance
        mu = config.lateral_friction * max(config.anisotropic_friction)
        self.max_acceleration = PLAUSIBLE_ACCELERATION * mu * GRAVITY
        n, j = num_snakes, config.num_joints
        self.ready = np.zeros(n, dtype=bool)
        self.mode = ACTION_MODES[config.action_mode](config, n)
        self.steps = np.zeros(n, dtype=np.int64)
        self.centroid, self.velocity, self.distance = (
            np.zeros((n, 2)),
            np.zeros((n, 2)),
            np.zeros(n),
        )
        self.joint_angle, self.joint_velocity = np.zeros((n, j)), np.zeros((n, j))
        self._last = {}

    def require(self, call: str):
        """Raise `RuntimeError` naming `call` if the env is closed or has not been reset."""
        if self.bodies[0].client is None:
            raise RuntimeError(f"{call} on a closed env; build a new env to go on")
        if call != "reset()" and not self.ready.all():
            raise RuntimeError(f"{call} before reset(); call reset() first")

    def close(self):
        for body in self.bodies:
            body.close()

    # -- the task, vectorized -----------------------------------------------------------------
    def _link_states(self, index: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Positions (k, N+1, 3) and yaws (k, N+1) of every sphere of the snakes `index`."""
        read = [self.bodies[i].links() for i in index]
        positions = np.array([p for p, _ in read])
        return positions, yaw(np.array([q for _, q in read]))

    def _distance(self, head_xy: np.ndarray) -> np.ndarray:
        if self.config.goal_radius is None:
            return dots(
                self.target - head_xy, np.broadcast_to(self.target_direction, head_xy.shape)
            )
        return norms(self.target - head_xy)

    def _toward_target(self, centroid_xy: np.ndarray) -> np.ndarray:
        if self.config.goal_radius is None:
            return np.broadcast_to(self.target_direction, centroid_xy.shape)
        offset = self.target - centroid_xy
        norm = norms(offset)[:, None]
        return np.where(norm > 0, offset / np.where(norm > 0, norm, 1.0), self.target_direction)

    def _observe(self, index, positions, yaws, velocity, forward_velocity) -> dict:
        head, centroid = positions[:, 0, :2], self.centroid[index]
        # math.atan2, as a snake alone computes it: NumPy's arctan2 rounds differently
        mean_sin, mean_cos = np.sin(yaws).mean(axis=1), np.cos(yaws).mean(axis=1)
        centroid_yaw = np.array([math.atan2(s, c) for s, c in zip(mean_sin, mean_cos, strict=True)])
        columns = [
            head[:, 0],
            head[:, 1],
            np.sin(yaws[:, 0]),
            np.cos(yaws[:, 0]),
            centroid[:, 0],
            centroid[:, 1],
            np.sin(centroid_yaw),
            np.cos(centroid_yaw),
            forward_velocity,
        ]
        obs = np.stack(columns, axis=1)
        if self.config.include_joint_state:
            obs = np.concatenate([obs, self.joint_angle[index], self.joint_velocity[index]], 1)
        if self.mode.observed:
            obs = np.concatenate([obs, self.mode.observe(index)], 1)
        return {
            "observation": obs,
            "head_position": head.copy(),
            "centroid_position": centroid,
            "centroid_velocity": velocity,
            "distance_to_target_m": self.distance[index],
            "sim_time_s": self.steps[index] * self.config.control_dt,
            "joint_angle": self.joint_angle[index].copy(),
        }

    def _faulty(self, positions, yaws, joint_velocity, acceleration) -> np.ndarray:
        """Per snake: a non-finite state, a sphere that left the ground plane (the body blew
        up), or an acceleration no friction can give."""
        r = self.config.sphere_radius
        finite = np.isfinite(positions).all((1, 2)) & np.isfinite(yaws).all(1)
        finite &= np.isfinite(joint_velocity).all(1)
        on_ground = (np.abs(positions[:, :, 2] - r) < 2 * r).all(1)
        plausible = acceleration <= self.max_acceleration * self.config.control_dt
        return ~(finite & on_ground & plausible)

    # -- the episode --------------------------------------------------------------------------
    def reset(self, index=None, joint_angles=None) -> dict:
        """Reset the snakes `index` (all by default), each to its `joint_angles` (None:
        straight); returns every snake's current observation, the reset ones' fresh."""
        self.require("reset()")
        n = self.config.num_joints
        index = np.arange(self.num_snakes) if index is None else np.asarray(index, dtype=int)
        joint_angles = [None] * len(index) if joint_angles is None else list(joint_angles)
        for i, angles in zip(index, joint_angles, strict=True):
            angles = np.zeros(n) if angles is None else np.asarray(angles, dtype=float)
            self.bodies[i].build(angles, self.target)
            self.joint_angle[i] = angles
        self.mode.reset(index)
        self.steps[index] = 0
        self.joint_velocity[index], self.velocity[index] = 0.0, 0.0
        positions, yaws = self._link_states(index)
        self.centroid[index] = positions[:, :, :2].mean(axis=1)
        self.distance[index] = self._distance(positions[:, 0, :2])
        fresh = self._observe(
            index, positions, yaws, np.zeros((len(index), 2)), np.zeros(len(index))
        )
        if not self._last:
            self._last = {k: np.zeros((self.num_snakes, *v.shape[1:])) for k, v in fresh.items()}
        for key, value in fresh.items():
            self._last[key][index] = value
        self.ready[index] = True
        return {key: value.copy() for key, value in self._last.items()}

    def joint_targets(self, actions: np.ndarray) -> np.ndarray:
        """Clip `actions` (snakes, action) to their bounds and turn them into joint targets
        (the action mode's, clipped to the joint limit); advances the mode's state."""
        limit = self.config.joint_limit
        targets = self.mode.targets(np.clip(actions, self.action_low, self.action_high))
        return np.clip(targets, -limit, limit)

    SUMMED = ("reward", "progress_m", "joint_power", "joint_abs_power")
    """What an env step of several control steps adds up (the powers then divided by the
    count, so that power times ``step_dt`` is the step's work)."""

    def step(self, actions: np.ndarray) -> dict:
        """One env step of every snake, `actions` (snakes, action) in float64: the config's
        ``action_repeat`` control steps with the same action (the physics, the kinematics, the
        episode end, the reward and the observation of each). A snake whose episode ends on
        one of them keeps that control step's observation and end, and the sums up to it."""
        actions = np.asarray(actions, dtype=np.float64)
        repeat = self.config.action_repeat
        out = self._control_step(actions)
        if repeat == 1:
            return out
        running = ~(out["terminated"] | out["truncated"])
        for _ in range(repeat - 1):
            if not running.any():
                break
            more = self._control_step(actions)
            for key in self.SUMMED:
                out[key] = out[key] + np.where(
                    running.reshape(-1, *[1] * (out[key].ndim - 1)), more[key], 0
                )
            for name, value in more["reward_terms"].items():
                out["reward_terms"][name] = out["reward_terms"][name] + np.where(
                    running, value, 0
                ).astype(value.dtype)
            for key, value in more.items():
                if key not in self.SUMMED and key != "reward_terms":
                    value = np.asarray(value)
                    keep = running.reshape(-1, *[1] * (value.ndim - 1))
                    out[key] = np.where(keep, value, out[key])
            running &= ~(more["terminated"] | more["truncated"])
        out["joint_power"] = out["joint_power"] / repeat
        out["joint_abs_power"] = out["joint_abs_power"] / repeat
        return out

    def _control_step(self, actions: np.ndarray) -> dict:
        """One control step of every snake: the physics, the kinematics, the episode end, the
        reward and the observation."""
        self.require("step()")
        dt, index = self.config.control_dt, np.arange(self.num_snakes)
        targets = self.joint_targets(actions)
        joint_power, joint_abs_power = self._physics(targets)

        positions, yaws = self._link_states(index)
        centroid = positions[:, :, :2].mean(axis=1)
        velocity = (centroid - self.centroid) / dt
        acceleration = np.linalg.norm(velocity - self.velocity, axis=1)
        fault = self._faulty(positions, yaws, self.joint_velocity, acceleration)
        distance = self._distance(positions[:, 0, :2])
        progress = self.distance - distance
        forward_velocity = dots(velocity, self._toward_target(self.centroid))
        ok = ~fault
        self.centroid[ok], self.velocity[ok], self.distance[ok] = (
            centroid[ok],
            velocity[ok],
            distance[ok],
        )

        terminated, truncated = self._compute_done(distance)
        reward, terms = self._compute_reward(
            terminated, progress, forward_velocity, joint_abs_power
        )
        out = self._observe(index, positions, yaws, velocity, forward_velocity)
        out.update(
            reward=reward,
            reward_terms=terms,
            progress_m=progress,
            joint_power=joint_power,
            joint_abs_power=joint_abs_power,
            terminated=terminated,
            truncated=truncated,
            physics_fault=np.zeros(self.num_snakes, dtype=bool),
        )
        if fault.any():
            self._fault(out, fault)
        for key in OBSERVED:
            self._last[key][ok] = out[key][ok]
        return out

    def _physics(self, targets: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Run every snake's substeps toward `targets` (snakes, joints); update the joint state
        and the step count. Returns each joint's mean signed and absolute power over the step,
        (snakes, joints) each, in W."""
        cfg = self.config
        raw = itertools.chain.from_iterable(
            itertools.chain.from_iterable(body.physics(t.tolist()))
            for body, t in zip(self.bodies, targets, strict=True)
        )
        # (snakes, substeps, joints, [angle, velocity, applied torque]), converted at once
        shape = (self.num_snakes, cfg.substeps, cfg.num_joints, 3)
        states = np.fromiter(raw, dtype=np.float64, count=math.prod(shape)).reshape(shape)
        power = substep_power(states[..., 2], self.joint_velocity, states[..., 1])
        self.joint_angle, self.joint_velocity = states[:, -1, :, 0], states[:, -1, :, 1]
        self.steps += 1
        return power.sum(axis=1) / cfg.substeps, np.abs(power).sum(axis=1) / cfg.substeps

    def _compute_done(self, distance: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(terminated, truncated) per snake: the goal reached, or the step limit hit first."""
        cfg = self.config
        reached = distance <= (0.0 if cfg.goal_radius is None else cfg.goal_radius)
        return reached, ~reached & (self.steps >= cfg.max_episode_steps)

    def _compute_reward(self, reached, progress, forward_velocity, joint_abs_power):
        """(reward, terms) per snake: each term of `snake_trl.sim.rewards.TERMS`, weighted, as
        float32, and their sum in that order, so the terms add up to the reward exactly."""
        step = Step(reached, progress, forward_velocity, joint_abs_power)
        terms = {name: term(step, self.config).astype(np.float32) for name, term in TERMS.items()}
        reward = np.zeros(self.num_snakes, dtype=np.float32)
        for value in terms.values():
            reward = reward + value
        return reward, terms

    def _fault(self, out: dict, fault: np.ndarray):
        """End the faulted snakes' episodes, flagged: the last good observation, no reward, no
        power."""
        for key in OBSERVED:
            out[key][fault] = self._last[key][fault]
        out["sim_time_s"][fault] = self.steps[fault] * self.config.control_dt
        for key in ("reward", "progress_m", "joint_power", "joint_abs_power"):
            out[key][fault] = 0.0
        for value in out["reward_terms"].values():
            value[fault] = 0.0
        out["terminated"][fault], out["truncated"][fault] = True, False
        out["physics_fault"][fault] = True

    # -- rendering ----------------------------------------------------------------------------
    def render(self, snake: int = 0) -> np.ndarray:
        """An RGB frame (H, W, 3) of snake `snake` from TinyRenderer, the camera following its
        centroid."""
        self.require("render()")
        width, height = self.config.render_size
        cx, cy = self.centroid[snake]
        client = self.bodies[snake].client
        view = client.computeViewMatrixFromYawPitchRoll(
            cameraTargetPosition=[cx, cy, 0.0],
            distance=7.0,
            yaw=60.0,
            pitch=-45.0,
            roll=0.0,
            upAxisIndex=2,
        )
        proj = client.computeProjectionMatrixFOV(
            fov=60.0, aspect=width / height, nearVal=0.1, farVal=100.0
        )
        _, _, rgba, _, _ = client.getCameraImage(
            width, height, view, proj, renderer=pybullet.ER_TINY_RENDERER
        )
        return np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)[..., :3]

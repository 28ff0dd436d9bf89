"""The snake robot and its task, in NumPy and PyBullet only.

`SnakeCore` is the one implementation of the physics, the gait integration, the reward and the
episode end. `snake_trl.SnakeEnv` (TorchRL) and `snake_trl.gym_env.SnakeGymEnv` (Gymnasium) are
thin adapters over it, so both speak for the same physics.
"""

from __future__ import annotations

import math
import os
import sys
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from numbers import Integral, Real

import numpy as np


@contextmanager
def _silenced(*fds: int):
    """Point file descriptors at /dev/null: PyBullet's C code prints a banner on import and
    "argv[0]=" on every connect, which no option turns off."""
    saved = [os.dup(fd) for fd in fds]
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        for fd in fds:
            os.dup2(null, fd)
        yield
    finally:
        for fd, copy in zip(fds, saved, strict=True):
            os.dup2(copy, fd)
            os.close(copy)
        os.close(null)


with _silenced(1, 2):
    import pybullet
    from pybullet_utils.bullet_client import BulletClient

ACTION_MODES = ("omega", "serpenoid", "joints")
REWARD_TERMS = ("progress", "velocity", "time", "goal", "energy")
MIN_JOINTS, MAX_JOINTS = 2, 64
MAX_RENDER = 4096
GRAVITY = 9.81
PLAUSIBLE_ACCELERATION = 2.0
"""Only friction pushes the body sideways, so its centroid cannot accelerate faster than
``lateral_friction * max(anisotropic_friction) * g``; a step whose centroid does by more than this
factor is a physics fault (the solver, not the ground, moved the body)."""


@dataclass
class SnakeConfig:
    """Every tunable of the robot and the task. `SnakeEnv` takes these as keyword arguments."""

    num_joints: int = 17
    """Revolute z-axis joints; the body has `num_joints + 1` spheres. Accepted: 2 to 64."""
    action_mode: str = "omega"
    """"omega" (the paper's), "serpenoid" (A, omega, phi) or "joints" (one angle per joint)."""
    amplitude: float = 0.2
    """Serpenoid amplitude A in rad; fixed in "omega" mode."""
    omega: float = 0.55
    """Angular frequency in rad/s of the hand-tuned equation controller (`serpenoid_policy`)."""
    phase_offset: float = 0.4
    """Serpenoid phase offset phi between neighbouring joints in rad; fixed in "omega" mode."""
    omega_range: tuple[float, float] = (0.0, 2.0)
    """Bounds of the omega action in rad/s ("omega" and "serpenoid" modes)."""
    amplitude_range: tuple[float, float] = (0.0, 1.0)
    """Bounds of the A action in rad ("serpenoid" mode)."""
    phase_offset_range: tuple[float, float] = (0.0, 1.5)
    """Bounds of the phi action in rad ("serpenoid" mode)."""
    joint_limit: float = 1.0
    """Every joint target is clipped to [-joint_limit, joint_limit] rad."""
    motor_force: float = 10.0
    """Maximum motor force of the position controllers (PyBullet's `force`), the paper's 10 N."""
    sphere_radius: float = 0.25
    """Radius of each sphere in m (PyBullet's snake example)."""
    link_mass: float = 1.0
    """Mass of each sphere in kg."""
    link_gap: float = 0.01
    """Gap between neighbouring spheres in m."""
    lateral_friction: float = 2.0
    """Coulomb friction coefficient, scaled per axis by `anisotropic_friction` (as in PyBullet's
    snake example)."""
    anisotropic_friction: tuple[float, float, float] = (1.0, 0.01, 0.01)
    """Per-axis friction scale in each link's frame: across the body, along it, vertical."""
    physics_hz: int = 240
    """PyBullet's fixed time step is 1/physics_hz s."""
    substeps: int = 8
    """Physics steps per control step: 8 at 240 Hz is the paper's 1/30 s control step."""
    target_distance: float = 10.0
    """The target lies this far in front of the head, along the body axis, in m."""
    goal_radius: float | None = None
    """None: the goal is the line through the target, square to the body axis. A number: the
    head must come within this radius (m) of the target point."""
    max_episode_steps: int = 1800
    """Episodes are truncated after this many control steps (1800 steps = 60 s)."""
    goal_reward: float = 100.0
    """The reward on the step that reaches the goal."""
    energy_weight: float = 0.0
    """Penalty per joule of absolute mechanical work; 0 is the paper's reward."""
    reset_noise: float = 0.0
    """Initial joint angles are drawn uniformly in [-reset_noise, reset_noise] rad."""
    include_joint_state: bool = False
    """Append the joint angles and velocities to the observation."""
    render_size: tuple[int, int] = (320, 240)
    """Width and height in pixels of `render()` frames."""

    def __post_init__(self):
        _check_int("num_joints", self.num_joints, MIN_JOINTS, MAX_JOINTS)
        if self.action_mode not in ACTION_MODES:
            accepted = ", ".join(ACTION_MODES)
            raise ValueError(f"action_mode={self.action_mode!r} is not known; accepted: {accepted}")
        for name in (
            "motor_force",
            "sphere_radius",
            "link_mass",
            "joint_limit",
            "target_distance",
            "lateral_friction",
        ):
            _check_real(name, getattr(self, name), low=0.0, low_open=True)
        for name in ("link_gap", "energy_weight", "reset_noise"):
            _check_real(name, getattr(self, name), low=0.0)
        _check_int("physics_hz", self.physics_hz, 1, 100_000)
        _check_int("substeps", self.substeps, 1, 10_000)
        _check_int("max_episode_steps", self.max_episode_steps, 1, 10**9)
        if self.goal_radius is not None:
            _check_real("goal_radius", self.goal_radius, low=0.0, low_open=True)
        for name in ("omega_range", "amplitude_range", "phase_offset_range"):
            low, high = _check_range(name, getattr(self, name))
            setattr(self, name, (low, high))
        if self.amplitude_range[1] > self.joint_limit:
            raise ValueError(
                f"amplitude_range={self.amplitude_range} exceeds joint_limit={self.joint_limit}; "
                "accepted: an upper bound <= joint_limit"
            )
        _check_real("amplitude", self.amplitude, 0.0, self.joint_limit)
        _check_real("omega", self.omega)
        _check_real("phase_offset", self.phase_offset)
        _check_real("goal_reward", self.goal_reward)
        if not isinstance(self.include_joint_state, bool):
            raise ValueError(
                f"include_joint_state={self.include_joint_state!r} is not accepted; "
                "accepted: true or false"
            )
        friction = _check_numbers("anisotropic_friction", self.anisotropic_friction, 3)
        if min(friction) < 0 or max(friction) <= 0:
            raise ValueError(
                f"anisotropic_friction={self.anisotropic_friction!r} is out of range; accepted: "
                "3 finite numbers >= 0, not all 0"
            )
        self.anisotropic_friction = friction
        size = _check_numbers("render_size", self.render_size, 2)
        if not all(v == int(v) and 1 <= v <= MAX_RENDER for v in size):
            raise ValueError(
                f"render_size={self.render_size!r} is out of range; accepted: "
                f"(width, height), integers in [1, {MAX_RENDER}]"
            )
        self.render_size = tuple(int(v) for v in size)

    @property
    def control_dt(self) -> float:
        return self.substeps / self.physics_hz

    @property
    def total_mass(self) -> float:
        return (self.num_joints + 1) * self.link_mass

    @property
    def action_low(self) -> np.ndarray:
        return self._action_bounds()[0]

    @property
    def action_high(self) -> np.ndarray:
        return self._action_bounds()[1]

    def _action_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        if self.action_mode == "omega":
            bounds = [self.omega_range]
        elif self.action_mode == "serpenoid":
            bounds = [self.amplitude_range, self.omega_range, self.phase_offset_range]
        else:
            bounds = [(-self.joint_limit, self.joint_limit)] * self.num_joints
        low, high = np.array(bounds, dtype=np.float64).T
        return low, high

    @property
    def observation_size(self) -> int:
        return 9 + (2 * self.num_joints if self.include_joint_state else 0)

    def to_dict(self) -> dict:
        return asdict(self)


def _check_int(name, value, low, high):
    if isinstance(value, bool) or not isinstance(value, Integral) or not low <= value <= high:
        raise ValueError(
            f"{name}={value!r} is out of range; accepted: an integer in [{low}, {high}]"
        )


def _check_real(name, value, low=-math.inf, high=math.inf, low_open=False):
    ok = isinstance(value, Real) and not isinstance(value, bool) and math.isfinite(value)
    ok = ok and (value > low if low_open else value >= low) and value <= high
    if not ok:
        bracket = "(" if low_open else "["
        accepted = f"a finite number in {bracket}{low}, {high}]"
        raise ValueError(f"{name}={value!r} is out of range; accepted: {accepted}")


def _check_numbers(name, value, length) -> tuple[float, ...]:
    """`value` as a tuple of `length` finite floats, or a `ValueError` naming it."""
    try:
        numbers = tuple(float(v) for v in value if not isinstance(v, (bool, str)))
        ok = len(numbers) == len(value) == length and all(map(math.isfinite, numbers))
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ValueError(f"{name}={value!r} is not accepted; accepted: {length} finite numbers")
    return numbers


def _check_range(name, value):
    try:
        low, high = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}={value!r} is not a (low, high) pair of numbers") from None
    if not (math.isfinite(low) and math.isfinite(high) and low < high):
        raise ValueError(f"{name}={value!r} is out of range; accepted: finite low < high")
    return low, high


def substep_power(torque: np.ndarray, start_velocity: np.ndarray, velocity: np.ndarray):
    """Motor power (substeps, joints) in W: each substep's applied torque times the joint's mean
    velocity over that substep, the midpoint of its start and end velocities. Over a step,
    ``tau * (v0 + v1) / 2 * dt = I (v1^2 - v0^2) / 2``: the work equals the change of kinetic
    energy, which the end-of-substep velocity alone overstates."""
    start = np.concatenate([np.asarray(start_velocity)[None], velocity[:-1]])
    return torque * 0.5 * (start + velocity)


def _yaw(quaternions: np.ndarray) -> np.ndarray:
    x, y, z, w = quaternions.T
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


class SnakeCore:
    """The robot in its own PyBullet DIRECT client, and the task around it.

    The body lies along +y with its head (the base link) at the origin, so "forward" is -y and
    the target sits at (0, -target_distance), the paper's [0, -10].
    """

    def __init__(self, config: SnakeConfig):
        self.config = config
        sys.stdout.flush()
        with _silenced(1):
            self.client = BulletClient(connection_mode=pybullet.DIRECT)
        self._cid = self.client._client
        self.joint_ids = list(range(config.num_joints))
        self.forces = [config.motor_force] * config.num_joints
        self.action_low, self.action_high = config.action_low, config.action_high
        self.body = None
        self.target_direction = np.array([0.0, -1.0])
        self.target = self.target_direction * config.target_distance
        mu = config.lateral_friction * max(config.anisotropic_friction)
        self.max_acceleration = PLAUSIBLE_ACCELERATION * mu * GRAVITY

    def require(self, call: str):
        """Raise `RuntimeError` naming `call` if the env is closed or has not been reset."""
        if self.client is None:
            raise RuntimeError(f"{call} on a closed env; build a new env to go on")
        if self.body is None and call != "reset()":
            raise RuntimeError(f"{call} before reset(); call reset() first")

    def close(self):
        if self.client is not None:
            self.client.disconnect()
            self.client = None

    # -- the body -------------------------------------------------------------------------------
    def _build(self, joint_angles: np.ndarray):
        cfg, c = self.config, self.client
        c.resetSimulation()
        c.setGravity(0, 0, -GRAVITY)
        c.setPhysicsEngineParameter(fixedTimeStep=1.0 / cfg.physics_hz, numSubSteps=0)
        plane = c.createCollisionShape(pybullet.GEOM_PLANE)
        c.createMultiBody(0, plane)
        r, n = cfg.sphere_radius, cfg.num_joints
        shape = c.createCollisionShape(pybullet.GEOM_SPHERE, radius=r)
        look = c.createVisualShape(pybullet.GEOM_SPHERE, radius=r, rgbaColor=[0.9, 0.6, 0.2, 1])
        head = c.createVisualShape(pybullet.GEOM_SPHERE, radius=r, rgbaColor=[0.8, 0.1, 0.1, 1])
        self.body = c.createMultiBody(
            cfg.link_mass,
            shape,
            head,
            [0, 0, r],
            [0, 0, 0, 1],
            linkMasses=[cfg.link_mass] * n,
            linkCollisionShapeIndices=[shape] * n,
            linkVisualShapeIndices=[look] * n,
            linkPositions=[[0, 2 * r + cfg.link_gap, 0]] * n,
            linkOrientations=[[0, 0, 0, 1]] * n,
            linkInertialFramePositions=[[0, 0, 0]] * n,
            linkInertialFrameOrientations=[[0, 0, 0, 1]] * n,
            linkParentIndices=list(range(n)),
            linkJointTypes=[pybullet.JOINT_REVOLUTE] * n,
            linkJointAxis=[[0, 0, 1]] * n,
        )
        for link in range(-1, n):
            c.changeDynamics(
                self.body,
                link,
                lateralFriction=cfg.lateral_friction,
                anisotropicFriction=list(cfg.anisotropic_friction),
            )
        for j, angle in zip(self.joint_ids, joint_angles, strict=True):
            c.resetJointState(self.body, j, float(angle))
        marker = c.createVisualShape(
            pybullet.GEOM_CYLINDER, radius=0.3, length=0.6, rgbaColor=[0.1, 0.8, 0.2, 1]
        )
        c.createMultiBody(0, -1, marker, [*self.target, 0.3])

    def _link_states(self) -> tuple[np.ndarray, np.ndarray]:
        """Positions (N+1, 3) and yaws (N+1,) of every sphere, head first."""
        cid = self._cid
        pos, orn = pybullet.getBasePositionAndOrientation(self.body, physicsClientId=cid)
        links = pybullet.getLinkStates(self.body, self.joint_ids, physicsClientId=cid)
        positions = np.array([pos, *(s[0] for s in links)])
        yaws = _yaw(np.array([orn, *(s[1] for s in links)]))
        return positions, yaws

    def _distance(self, head_xy: np.ndarray) -> float:
        if self.config.goal_radius is None:
            return float((self.target - head_xy) @ self.target_direction)
        return float(np.linalg.norm(self.target - head_xy))

    def _toward_target(self, centroid_xy: np.ndarray) -> np.ndarray:
        if self.config.goal_radius is None:
            return self.target_direction
        offset = self.target - centroid_xy
        norm = np.linalg.norm(offset)
        return offset / norm if norm > 0 else self.target_direction

    # -- the episode ----------------------------------------------------------------------------
    def reset(self, joint_angles: np.ndarray | None = None) -> dict[str, np.ndarray]:
        self.require("reset()")
        n = self.config.num_joints
        joint_angles = np.zeros(n) if joint_angles is None else np.asarray(joint_angles, float)
        self._build(joint_angles)
        self.wave_phase = 0.0
        self.steps = 0
        positions, yaws = self._link_states()
        self.centroid = positions[:, :2].mean(axis=0)
        self.distance = self._distance(positions[0, :2])
        self.joint_angle = joint_angles
        self.joint_velocity = np.zeros(n)
        self.velocity = np.zeros(2)
        out = self._observe(positions, yaws, np.zeros(2))
        self._last = {**out, "reward_terms": dict.fromkeys(REWARD_TERMS, 0.0)}
        return out

    def joint_targets(self, action: np.ndarray) -> np.ndarray:
        """Clip `action` to its bounds and turn it into joint targets; advances the wave phase."""
        cfg = self.config
        action = np.clip(action, self.action_low, self.action_high)
        if cfg.action_mode == "joints":
            return action
        if cfg.action_mode == "omega":
            amplitude, omega, phi = cfg.amplitude, action[0], cfg.phase_offset
        else:
            amplitude, omega, phi = action
        targets = amplitude * np.sin(self.wave_phase - phi * np.arange(cfg.num_joints))
        self.wave_phase += omega * cfg.control_dt
        return np.clip(targets, -cfg.joint_limit, cfg.joint_limit)

    def step(self, action: np.ndarray) -> dict[str, np.ndarray]:
        self.require("step()")
        cfg, cid, body, ids = self.config, self._cid, self.body, self.joint_ids
        targets = self.joint_targets(np.asarray(action, dtype=np.float64))
        pybullet.setJointMotorControlArray(
            body,
            ids,
            pybullet.POSITION_CONTROL,
            targetPositions=targets.tolist(),
            forces=self.forces,
            physicsClientId=cid,
        )
        # PyBullet calls straight to the client (no BulletClient indirection); the joint
        # states of every substep go into one array, converted once
        step, joint_states = pybullet.stepSimulation, pybullet.getJointStates
        substeps = []
        for _ in range(cfg.substeps):
            step(physicsClientId=cid)
            substeps.append(joint_states(body, ids, physicsClientId=cid))
        # (substeps, joints, [angle, velocity, reaction forces, applied torque])
        states = np.array([[(s[0], s[1], s[3]) for s in sub] for sub in substeps])
        power = substep_power(states[:, :, 2], self.joint_velocity, states[:, :, 1])
        self.joint_angle = states[-1, :, 0]
        self.joint_velocity = states[-1, :, 1]
        self.steps += 1

        positions, yaws = self._link_states()
        if self._faulty(positions, yaws):
            return self._fault()
        centroid = positions[:, :2].mean(axis=0)
        velocity = (centroid - self.centroid) / cfg.control_dt
        if np.linalg.norm(velocity - self.velocity) > self.max_acceleration * cfg.control_dt:
            return self._fault()
        self.velocity = velocity
        distance = self._distance(positions[0, :2])
        progress = self.distance - distance
        forward_velocity = float(velocity @ self._toward_target(self.centroid))
        self.centroid, self.distance = centroid, distance

        joint_power = power.sum(axis=0) / cfg.substeps
        joint_abs_power = np.abs(power).sum(axis=0) / cfg.substeps
        reached = distance <= (0.0 if cfg.goal_radius is None else cfg.goal_radius)
        terms = {
            "progress": 0.0 if reached else max(progress, 0.0),
            "velocity": 0.0 if reached else forward_velocity,
            "time": 0.0 if reached else -1.0,
            "goal": cfg.goal_reward if reached else 0.0,
            "energy": -cfg.energy_weight * float(joint_abs_power.sum()) * cfg.control_dt,
        }
        # Terms and reward are float32 sums in a fixed order, so they add up exactly.
        terms = {k: np.float32(v) for k, v in terms.items()}
        reward = np.float32(0.0)
        for value in terms.values():
            reward = np.float32(reward + value)
        out = self._observe(positions, yaws, velocity, forward_velocity)
        out.update(
            reward=float(reward),
            reward_terms={k: float(v) for k, v in terms.items()},
            progress_m=progress,
            joint_power=joint_power,
            joint_abs_power=joint_abs_power,
            terminated=bool(reached),
            truncated=bool(not reached and self.steps >= cfg.max_episode_steps),
            physics_fault=False,
        )
        self._last = out
        return out

    def _faulty(self, positions: np.ndarray, yaws: np.ndarray) -> bool:
        """A non-finite state, or a sphere that left the ground plane (the body blew up)."""
        r = self.config.sphere_radius
        finite = np.isfinite(positions).all() and np.isfinite(yaws).all()
        finite = finite and np.isfinite(self.joint_velocity).all()
        return not (finite and (np.abs(positions[:, 2] - r) < 2 * r).all())

    def _fault(self) -> dict:
        """End the episode, flagged: the last good observation, no reward, no power."""
        n = self.config.num_joints
        out = {
            **self._last,
            "reward": 0.0,
            "reward_terms": dict.fromkeys(self._last["reward_terms"], 0.0),
            "progress_m": 0.0,
            "joint_power": np.zeros(n),
            "joint_abs_power": np.zeros(n),
            "sim_time_s": self.steps * self.config.control_dt,
            "terminated": True,
            "truncated": False,
            "physics_fault": True,
        }
        return out

    def _observe(self, positions, yaws, velocity, forward_velocity=0.0) -> dict[str, np.ndarray]:
        head, centroid = positions[0, :2], self.centroid
        centroid_yaw = math.atan2(np.sin(yaws).mean(), np.cos(yaws).mean())
        obs = [
            head[0],
            head[1],
            math.sin(yaws[0]),
            math.cos(yaws[0]),
            centroid[0],
            centroid[1],
            math.sin(centroid_yaw),
            math.cos(centroid_yaw),
            forward_velocity,
        ]
        if self.config.include_joint_state:
            obs = np.concatenate([obs, self.joint_angle, self.joint_velocity])
        return {
            "observation": np.asarray(obs, dtype=np.float64),
            "head_position": head.copy(),
            "centroid_position": centroid,
            "centroid_velocity": np.asarray(velocity, dtype=np.float64),
            "distance_to_target_m": self.distance,
            "sim_time_s": self.steps * self.config.control_dt,
            "joint_angle": self.joint_angle.copy(),
        }

    # -- rendering ------------------------------------------------------------------------------
    def render(self) -> np.ndarray:
        """An RGB frame (H, W, 3) from TinyRenderer, with the camera following the centroid."""
        self.require("render()")
        width, height = self.config.render_size
        cx, cy = self.centroid
        view = self.client.computeViewMatrixFromYawPitchRoll(
            cameraTargetPosition=[cx, cy, 0.0],
            distance=7.0,
            yaw=60.0,
            pitch=-45.0,
            roll=0.0,
            upAxisIndex=2,
        )
        proj = self.client.computeProjectionMatrixFOV(
            fov=60.0, aspect=width / height, nearVal=0.1, farVal=100.0
        )
        _, _, rgba, _, _ = self.client.getCameraImage(
            width, height, view, proj, renderer=pybullet.ER_TINY_RENDERER
        )
        return np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)[..., :3]

"""The snake robot and its task, in NumPy and PyBullet only.

`SnakeCore` is the one implementation of the physics, the gait integration, the reward and the
episode end. `snake_trl.SnakeEnv` (TorchRL) and `snake_trl.gym_env.SnakeGymEnv` (Gymnasium) are
thin adapters over it, so both speak for the same physics.
"""

from __future__ import annotations

import itertools
import math
import operator
import os
import sys
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from numbers import Integral, Real

import numpy as np

from snake_trl.actions import ACTION_MODES
from snake_trl.config import ConfigError
from snake_trl.keys import OBSERVED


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

REWARD_TERMS = ("progress", "velocity", "time", "goal", "energy")
BASE_OBSERVATION = 9
"""The paper's observation: head x, y, sin and cos of its yaw; the same of the centroid; the
centroid's velocity toward the target. The joint state and the mode's values follow it."""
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
    """"omega" (the paper's), "serpenoid" (A, omega, phi), "joints" (one angle per joint),
    "smooth_serpenoid" (low-pass filtered A, omega, phi), "residual" or "smooth_residual" (the
    config's wave plus a correction per joint), "wave" or "smooth_wave" (A, omega, phi and the
    wave's linear shape terms); `snake_trl.actions` defines them."""
    amplitude: float = 0.2
    """Serpenoid amplitude A in rad: fixed in "omega" mode, the base gait's in "residual" mode,
    the start in "smooth_serpenoid" mode."""
    omega: float = 0.55
    """Angular frequency in rad/s of the hand-tuned equation controller (`serpenoid_policy`);
    the base gait's in "residual" mode, the start in "smooth_serpenoid" mode."""
    phase_offset: float = 0.4
    """Serpenoid phase offset phi between neighbouring joints in rad; used as `amplitude` is."""
    amplitude_shape: tuple[float, ...] = ()
    """The wave's amplitude envelope along the body, as Legendre coefficients a_1..a_K over
    head (-1) to tail (+1): joint i's amplitude is A (1 + sum_k a_k P_k(s_i)). Empty: the
    serpenoid's flat envelope. Every mode's wave takes it (`snake_trl.actions.wave_shape`)."""
    phase_shape: tuple[float, ...] = ()
    """The wave's lag between neighbouring joints along the body, as Legendre coefficients
    p_1..p_K: the lag after joint j is phi (1 + sum_k p_k P_k(s_j)). Empty: the serpenoid's
    constant phi."""
    omega_range: tuple[float, float] = (0.0, 2.0)
    """Bounds of the omega action in rad/s ("omega" and "serpenoid" modes)."""
    amplitude_range: tuple[float, float] = (0.0, 1.0)
    """Bounds of the A action in rad ("serpenoid" mode)."""
    phase_offset_range: tuple[float, float] = (0.0, 1.5)
    """Bounds of the phi action in rad ("serpenoid" mode)."""
    wave_slope_range: tuple[float, float] = (-0.95, 0.95)
    """Bounds of the linear envelope and lag terms a_1 and p_1 ("wave" and "smooth_wave"
    modes)."""
    residual_limit: float = 0.1
    """Bound in rad of each joint's correction in "residual" mode."""
    parameter_smoothing_s: float = 1.0
    """Time constant in s of the low-pass filter on the parameters in "smooth_serpenoid" mode."""
    joint_limit: float = 1.0
    """Every joint target is clipped to [-joint_limit, joint_limit] rad."""
    motor_force: float = 10.0
    """Torque limit of each joint's position controller in N·m (PyBullet's ``force``, which for a
    revolute joint is a torque): the paper's "10 N" motors."""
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
    solver_iterations: int = 50
    """PyBullet's constraint-solver iterations per physics step (``numSolverIterations``); 50 is
    PyBullet's default and the paper's physics. Fewer run faster, on another trajectory."""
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
    """Penalty per joule of absolute mechanical work (the ``energy`` term's weight); 0 is the
    paper's reward."""
    reward_weights: dict[str, float] = field(default_factory=dict)
    """Weight of each other reward term (progress, velocity, time, goal); a term left out
    weighs 1, as in the paper's reward (``envs/paper.toml`` lists them)."""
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
            raise ConfigError(
                f"action_mode={self.action_mode!r} is not known; accepted: {accepted}"
            )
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
        _check_real("residual_limit", self.residual_limit, 0.0, self.joint_limit, low_open=True)
        _check_real("parameter_smoothing_s", self.parameter_smoothing_s, 0.0, 1e4, low_open=True)
        _check_int("physics_hz", self.physics_hz, 1, 100_000)
        _check_int("substeps", self.substeps, 1, 10_000)
        _check_int("solver_iterations", self.solver_iterations, 1, 1000)
        _check_int("max_episode_steps", self.max_episode_steps, 1, 10**9)
        if self.goal_radius is not None:
            _check_real("goal_radius", self.goal_radius, low=0.0, low_open=True)
        for name in ("omega_range", "amplitude_range", "phase_offset_range", "wave_slope_range"):
            low, high = _check_range(name, getattr(self, name))
            setattr(self, name, (low, high))
        if self.amplitude_range[1] > self.joint_limit:
            raise ConfigError(
                f"amplitude_range={self.amplitude_range} exceeds joint_limit={self.joint_limit}; "
                "accepted: an upper bound <= joint_limit"
            )
        _check_real("amplitude", self.amplitude, 0.0, self.joint_limit)
        _check_real("omega", self.omega)
        _check_real("phase_offset", self.phase_offset)
        _check_real("goal_reward", self.goal_reward)
        for name in ("amplitude_shape", "phase_shape"):
            setattr(self, name, _check_shape(name, getattr(self, name)))
        weighted = [t for t in REWARD_TERMS if t != "energy"]
        if not isinstance(self.reward_weights, dict) or set(self.reward_weights) - set(weighted):
            raise ConfigError(
                f"reward_weights={self.reward_weights!r} is not accepted; accepted: a table of "
                f"weights for {', '.join(weighted)} (energy's is energy_weight)"
            )
        for term, weight in self.reward_weights.items():
            _check_real(f"reward_weights.{term}", weight)
        self.reward_weights = {t: float(self.reward_weights.get(t, 1.0)) for t in weighted}
        if not isinstance(self.include_joint_state, bool):
            raise ConfigError(
                f"include_joint_state={self.include_joint_state!r} is not accepted; "
                "accepted: true or false"
            )
        friction = _check_numbers("anisotropic_friction", self.anisotropic_friction, 3)
        if min(friction) < 0 or max(friction) <= 0:
            raise ConfigError(
                f"anisotropic_friction={self.anisotropic_friction!r} is out of range; accepted: "
                "3 finite numbers >= 0, not all 0"
            )
        self.anisotropic_friction = friction
        size = _check_numbers("render_size", self.render_size, 2)
        if not all(v == int(v) and 1 <= v <= MAX_RENDER for v in size):
            raise ConfigError(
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
        bounds = ACTION_MODES[self.action_mode].bounds(self)
        low, high = np.array(bounds, dtype=np.float64).T
        return low, high

    @property
    def observation_size(self) -> int:
        joint_state = 2 * self.num_joints if self.include_joint_state else 0
        return BASE_OBSERVATION + joint_state + len(ACTION_MODES[self.action_mode].observed)

    def to_dict(self) -> dict:
        return asdict(self)


def _check_int(name, value, low, high):
    if isinstance(value, bool) or not isinstance(value, Integral) or not low <= value <= high:
        raise ConfigError(
            f"{name}={value!r} is out of range; accepted: an integer in [{low}, {high}]"
        )


def _check_real(name, value, low=-math.inf, high=math.inf, low_open=False):
    ok = isinstance(value, Real) and not isinstance(value, bool) and math.isfinite(value)
    ok = ok and (value > low if low_open else value >= low) and value <= high
    if not ok:
        bracket = "(" if low_open else "["
        accepted = f"a finite number in {bracket}{low}, {high}]"
        raise ConfigError(f"{name}={value!r} is out of range; accepted: {accepted}")


def _check_numbers(name, value, length) -> tuple[float, ...]:
    """`value` as a tuple of `length` finite floats, or a `ValueError` naming it."""
    try:
        numbers = tuple(float(v) for v in value if not isinstance(v, (bool, str)))
        ok = len(numbers) == len(value) == length and all(map(math.isfinite, numbers))
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ConfigError(f"{name}={value!r} is not accepted; accepted: {length} finite numbers")
    return numbers


MAX_SHAPE_TERMS = 8


def _check_shape(name, value) -> tuple[float, ...]:
    """`value` as a tuple of at most `MAX_SHAPE_TERMS` finite floats in [-10, 10]."""
    try:
        numbers = tuple(float(v) for v in value if not isinstance(v, (bool, str)))
        ok = len(numbers) == len(value) <= MAX_SHAPE_TERMS
        ok = ok and all(math.isfinite(v) and abs(v) <= 10 for v in numbers)
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ConfigError(
            f"{name}={value!r} is not accepted; accepted: a list of at most {MAX_SHAPE_TERMS} "
            "finite numbers in [-10, 10] (Legendre coefficients; empty for the serpenoid)"
        )
    return numbers


def _check_range(name, value):
    try:
        low, high = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ConfigError(f"{name}={value!r} is not a (low, high) pair of numbers") from None
    if not (math.isfinite(low) and math.isfinite(high) and low < high):
        raise ConfigError(f"{name}={value!r} is out of range; accepted: finite low < high")
    return low, high


def substep_power(torque: np.ndarray, start_velocity: np.ndarray, velocity: np.ndarray):
    """Motor power (..., substeps, joints) in W: each substep's applied torque times the joint's
    mean velocity over that substep, the midpoint of its start and end velocities. Over a step,
    ``tau * (v0 + v1) / 2 * dt = I (v1^2 - v0^2) / 2``: the work equals the change of kinetic
    energy, which the end-of-substep velocity alone overstates. `start_velocity` (..., joints)
    is the velocity before the first substep."""
    start = np.concatenate([np.asarray(start_velocity)[..., None, :], velocity[..., :-1, :]], -2)
    return torque * 0.5 * (start + velocity)


def _yaw(quaternions: np.ndarray) -> np.ndarray:
    x, y, z, w = (quaternions[..., i] for i in range(4))
    return np.arctan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))


def _norms(vectors: np.ndarray) -> np.ndarray:
    """Each row's Euclidean norm, rounded as `np.linalg.norm` rounds one vector."""
    return np.array([np.linalg.norm(v) for v in vectors])


def _dots(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-by-row dot products, rounded as ``@`` rounds two vectors."""
    return np.array([float(x @ y) for x, y in zip(a, b, strict=True)])


_ANGLE_VELOCITY_TORQUE = operator.itemgetter(0, 1, 3)
"""From a PyBullet joint state: position, velocity and applied motor torque (not the forces)."""


class _Body:
    """One snake in its own PyBullet DIRECT client: building it, stepping its physics, reading
    its links. Every snake has its own client, so no snake's rounding depends on another's."""

    def __init__(self, config: SnakeConfig):
        self.config = config
        sys.stdout.flush()
        with _silenced(1):
            self.client = BulletClient(connection_mode=pybullet.DIRECT)
        self.cid = self.client._client
        self.joint_ids = list(range(config.num_joints))
        self.forces = [config.motor_force] * config.num_joints
        self.body = None

    def close(self):
        if self.client is not None:
            self.client.disconnect()
            self.client = None

    def build(self, joint_angles: np.ndarray, target: np.ndarray):
        cfg, c = self.config, self.client
        c.resetSimulation()
        c.setGravity(0, 0, -GRAVITY)
        c.setPhysicsEngineParameter(
            fixedTimeStep=1.0 / cfg.physics_hz,
            numSubSteps=0,
            numSolverIterations=cfg.solver_iterations,
        )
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
        c.createMultiBody(0, -1, marker, [*target, 0.3])

    def physics(self, targets: list[float]) -> list[tuple]:
        """Command the joint targets, run the substeps; each substep's (angle, velocity, applied
        torque) per joint. PyBullet is called straight with the client id (no BulletClient
        indirection)."""
        cid, body, ids = self.cid, self.body, self.joint_ids
        pybullet.setJointMotorControlArray(
            body,
            ids,
            pybullet.POSITION_CONTROL,
            targetPositions=targets,
            forces=self.forces,
            physicsClientId=cid,
        )
        step, joint_states = pybullet.stepSimulation, pybullet.getJointStates
        out = []
        for _ in range(self.config.substeps):
            step(physicsClientId=cid)
            out.extend(map(_ANGLE_VELOCITY_TORQUE, joint_states(body, ids, physicsClientId=cid)))
        return out

    def links(self) -> tuple[list, list]:
        """Positions and orientations (quaternions) of every sphere, head first."""
        cid = self.cid
        pos, orn = pybullet.getBasePositionAndOrientation(self.body, physicsClientId=cid)
        links = pybullet.getLinkStates(self.body, self.joint_ids, physicsClientId=cid)
        return [pos, *(s[0] for s in links)], [orn, *(s[1] for s in links)]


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
        _check_int("num_snakes", num_snakes, 1, 4096)
        self.config, self.num_snakes = config, num_snakes
        self.bodies = [_Body(config) for _ in range(num_snakes)]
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
        return positions, _yaw(np.array([q for _, q in read]))

    def _distance(self, head_xy: np.ndarray) -> np.ndarray:
        if self.config.goal_radius is None:
            return _dots(
                self.target - head_xy, np.broadcast_to(self.target_direction, head_xy.shape)
            )
        return _norms(self.target - head_xy)

    def _toward_target(self, centroid_xy: np.ndarray) -> np.ndarray:
        if self.config.goal_radius is None:
            return np.broadcast_to(self.target_direction, centroid_xy.shape)
        offset = self.target - centroid_xy
        norm = _norms(offset)[:, None]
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

    def step(self, actions: np.ndarray) -> dict:
        """One control step of every snake, `actions` (snakes, action) in float64."""
        self.require("step()")
        cfg, dt, index = self.config, self.config.control_dt, np.arange(self.num_snakes)
        targets = self.joint_targets(np.asarray(actions, dtype=np.float64))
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

        positions, yaws = self._link_states(index)
        centroid = positions[:, :, :2].mean(axis=1)
        velocity = (centroid - self.centroid) / dt
        acceleration = np.linalg.norm(velocity - self.velocity, axis=1)
        fault = self._faulty(positions, yaws, self.joint_velocity, acceleration)
        distance = self._distance(positions[:, 0, :2])
        progress = self.distance - distance
        forward_velocity = _dots(velocity, self._toward_target(self.centroid))
        ok = ~fault
        self.centroid[ok], self.velocity[ok], self.distance[ok] = (
            centroid[ok],
            velocity[ok],
            distance[ok],
        )

        joint_power = power.sum(axis=1) / cfg.substeps
        joint_abs_power = np.abs(power).sum(axis=1) / cfg.substeps
        reached = distance <= (0.0 if cfg.goal_radius is None else cfg.goal_radius)
        terms = {
            "progress": np.where(reached, 0.0, np.maximum(progress, 0.0)),
            "velocity": np.where(reached, 0.0, forward_velocity),
            "time": np.where(reached, 0.0, -1.0),
            "goal": np.where(reached, cfg.goal_reward, 0.0),
        }
        terms = {k: v * cfg.reward_weights[k] for k, v in terms.items()}
        terms["energy"] = -cfg.energy_weight * joint_abs_power.sum(axis=1) * dt
        # Terms and reward are float32 sums in a fixed order, so they add up exactly.
        terms = {k: v.astype(np.float32) for k, v in terms.items()}
        reward = np.zeros(self.num_snakes, dtype=np.float32)
        for value in terms.values():
            reward = reward + value
        out = self._observe(index, positions, yaws, velocity, forward_velocity)
        out.update(
            reward=reward,
            reward_terms=terms,
            progress_m=progress,
            joint_power=joint_power,
            joint_abs_power=joint_abs_power,
            terminated=reached,
            truncated=~reached & (self.steps >= cfg.max_episode_steps),
            physics_fault=np.zeros(self.num_snakes, dtype=bool),
        )
        if fault.any():
            self._fault(out, fault)
        for key in OBSERVED:
            self._last[key][ok] = out[key][ok]
        return out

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


class SnakeCore:
    """One snake and its task: `SnakeBatch` of one, with unbatched outputs (arrays lose the
    snake axis, scalars are Python numbers). `snake_trl.gym_env` and the open-loop gait scoring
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

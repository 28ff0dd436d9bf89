"""The robot's and the task's settings: `SnakeConfig`, every tunable with its accepted range."""

from __future__ import annotations

import functools
import os
import tomllib
from dataclasses import asdict, dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from snake_trl.errors import ConfigError, UnknownField
from snake_trl.sim.actions import ACTION_MODES
from snake_trl.sim.checks import check, check_numbers, check_range, check_shape
from snake_trl.sim.keys import GAIT_PARAMETERS
from snake_trl.sim.rewards import TERMS

REWARD_TERMS = tuple(TERMS)
"""The reward's terms, in order (`snake_trl.sim.rewards`)."""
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
    wave's linear shape terms); `snake_trl.sim.actions` defines them."""
    amplitude: float = 0.2
    """Serpenoid amplitude A in rad: fixed in "omega" mode, the base gait's in "residual" mode,
    the start in "smooth_serpenoid" mode."""
    omega: float = 0.48
    """Angular frequency in rad/s of the hand-tuned equation controller (`serpenoid_policy`: the
    report's, picked over 20 perturbed starts by ``recipes/baselines.py``);
    the base gait's in "residual" mode, the start in "smooth_serpenoid" mode."""
    phase_offset: float = 0.4
    """Serpenoid phase offset phi between neighbouring joints in rad; used as `amplitude` is."""
    amplitude_shape: tuple[float, ...] = ()
    """The wave's amplitude envelope along the body, as Legendre coefficients a_1..a_K over
    head (-1) to tail (+1): joint i's amplitude is A (1 + sum_k a_k P_k(s_i)). Empty: the
    serpenoid's flat envelope. Every mode's wave takes it (`snake_trl.sim.actions.wave_shape`)."""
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
    action_repeat: int = 1
    """Control steps each action is held for: the agent decides every ``action_repeat / 30`` s
    while the mode's wave still advances every control step. An env step's reward, progress
    and work are the sums over its control steps (its power their mean, so power times
    `step_dt` is its work), its observation the last one's; an episode ends on the control step
    that ends it. 1 is the paper's: a decision every control step."""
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
        check("num_joints", self.num_joints, MIN_JOINTS, MAX_JOINTS, integer=True)
        if not isinstance(self.action_mode, str) or self.action_mode not in ACTION_MODES:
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
            check(name, getattr(self, name), 0.0, low_open=True)
        check("energy_weight", self.energy_weight, 0.0)
        check("link_gap", self.link_gap, 0.0, 1.0)  # m: the spheres' joint spans the gap
        check("reset_noise", self.reset_noise, 0.0, self.joint_limit)  # a start within the limits
        check("residual_limit", self.residual_limit, 0.0, self.joint_limit, low_open=True)
        check("parameter_smoothing_s", self.parameter_smoothing_s, 0.0, 1e4, low_open=True)
        check("physics_hz", self.physics_hz, 1, 100_000, integer=True)
        check("substeps", self.substeps, 1, 10_000, integer=True)
        check("solver_iterations", self.solver_iterations, 1, 1000, integer=True)
        check("max_episode_steps", self.max_episode_steps, 1, 10**9, integer=True)
        check("action_repeat", self.action_repeat, 1, 1000, integer=True)
        if self.action_repeat > self.max_episode_steps:
            raise ConfigError(  # the episode would end inside its first decision
                f"action_repeat={self.action_repeat} exceeds max_episode_steps="
                f"{self.max_episode_steps}; accepted: action_repeat <= max_episode_steps"
            )
        if self.goal_radius is not None:
            # at or beyond the target's distance, every episode would reach it at its start
            check(
                "goal_radius",
                self.goal_radius,
                0.0,
                self.target_distance,
                low_open=True,
                high_open=True,
            )
        for name in ("omega_range", "amplitude_range", "phase_offset_range", "wave_slope_range"):
            low, high = check_range(name, getattr(self, name))
            setattr(self, name, (low, high))
        if self.amplitude_range[1] > self.joint_limit:
            raise ConfigError(
                f"amplitude_range={self.amplitude_range} exceeds joint_limit={self.joint_limit}; "
                "accepted: an upper bound <= joint_limit"
            )
        check("amplitude", self.amplitude, 0.0, self.joint_limit)
        check("omega", self.omega)
        check("phase_offset", self.phase_offset)
        self._check_gait_in_bounds()
        check("goal_reward", self.goal_reward)
        for name in ("amplitude_shape", "phase_shape"):
            setattr(self, name, check_shape(name, getattr(self, name)))
        weighted = [t for t in REWARD_TERMS if t != "energy"]
        if not isinstance(self.reward_weights, dict) or set(self.reward_weights) - set(weighted):
            raise ConfigError(
                f"reward_weights={self.reward_weights!r} is not accepted; accepted: a table of "
                f"weights for {', '.join(weighted)} (energy's is energy_weight)"
            )
        for term, weight in self.reward_weights.items():
            check(f"reward_weights.{term}", weight)
        self.reward_weights = {t: float(self.reward_weights.get(t, 1.0)) for t in weighted}
        if isinstance(self.include_joint_state, np.bool_):  # numpy's switch is a switch
            self.include_joint_state = bool(self.include_joint_state)
        if not isinstance(self.include_joint_state, bool):
            raise ConfigError(
                f"include_joint_state={self.include_joint_state!r} is not accepted; "
                "accepted: true or false"
            )
        friction = check_numbers("anisotropic_friction", self.anisotropic_friction, 3)
        if min(friction) < 0 or max(friction) <= 0:
            raise ConfigError(
                f"anisotropic_friction={self.anisotropic_friction!r} is out of range; accepted: "
                "3 finite numbers >= 0, not all 0"
            )
        self.anisotropic_friction = friction
        size = check_numbers("render_size", self.render_size, 2)
        if not all(v == int(v) and 1 <= v <= MAX_RENDER for v in size):
            raise ConfigError(
                f"render_size={self.render_size!r} is out of range; accepted: "
                f"(width, height), integers in [1, {MAX_RENDER}]"
            )
        self.render_size = tuple(int(v) for v in size)

    def _check_gait_in_bounds(self) -> None:
        """Where the mode plays the config's gait as its action (the equation controller's, a
        filter's start), each parameter the action carries must lie in its ``<name>_range``:
        the env would clip it, and play another gait than the one asked for."""
        mode = ACTION_MODES[self.action_mode]
        gait = (self.amplitude, self.omega, self.phase_offset)
        if mode.gait_action(self.num_joints, *gait) is None:  # joint targets: no such bounds
            return
        for name in (n for n in GAIT_PARAMETERS if n not in mode.config_gait):
            value, (low, high) = getattr(self, name), getattr(self, f"{name}_range")
            if not low <= value <= high:
                raise ConfigError(
                    f"{name}={value!r} is outside {name}_range=({low:g}, {high:g}), the bounds "
                    f"of its action in {self.action_mode!r} mode, which would clip it; "
                    f"accepted: {name} in [{low:g}, {high:g}], or a wider {name}_range"
                )

    @classmethod
    def from_preset(cls, name: str, **overrides) -> SnakeConfig:
        """The config of preset `name` (a file in ``envs/`` or a path), with `overrides`; a value
        the preset (not an override) gives that is out of range names the preset."""
        data = load_preset(name)
        try:
            cls(**data)
        except (ValueError, TypeError) as err:
            raise ValueError(f"preset {str(name)!r}: {err}") from None
        return cls(**{**data, **overrides})

    @property
    def control_dt(self) -> float:
        """The control step in s: the joint targets are set this often."""
        return self.substeps / self.physics_hz

    @property
    def step_dt(self) -> float:
        """One env step (one decision of the agent) in s: `action_repeat` control steps."""
        return self.action_repeat * self.control_dt

    def horizon(self, gamma: float) -> tuple[float, float]:
        """The effective horizon of discount `gamma` on this env, ``1 / (1 - gamma)``: in
        decisions, and in seconds of simulated time (decisions times `step_dt`); gamma in
        [0, 1], where 1 is an infinite horizon."""
        check("gamma", gamma, 0, 1)
        decisions = 1.0 / (1.0 - gamma) if gamma < 1 else float("inf")
        return decisions, decisions * self.step_dt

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

    LATER_FIELDS = {"action_repeat": 1}
    """Fields added after the v1 env, with their defaults: `to_dict` leaves one out at its
    default, so a checkpoint's env or a cache key made from a config is what it was before."""

    def to_dict(self) -> dict:
        """The config as keyword arguments (`LATER_FIELDS` only where they are not default)."""
        out = asdict(self)
        for name, default in self.LATER_FIELDS.items():
            if out[name] == default:
                del out[name]
        return out


def unknown_fields(data) -> list[str]:
    """The keys of `data` (a preset, a checkpoint's ``env_kwargs``, keyword arguments) that are
    no `SnakeConfig` field, sorted."""
    return sorted(set(data) - set(SnakeConfig.__dataclass_fields__))


FIELD_NAMES = ", ".join(sorted(SnakeConfig.__dataclass_fields__))
"""The `SnakeConfig` fields, as an error message lists what is accepted."""


def _refuse_unknown(init):
    """`init` (the dataclass's) refusing a keyword that is no field with an `UnknownField`
    naming it and the fields, where Python's own `TypeError` names neither value nor choices."""

    @functools.wraps(init)
    def checked(self, *args, **kwargs):
        unknown = unknown_fields(kwargs)
        if unknown:
            raise UnknownField(  # Python's own words first: wrappers match them
                f"SnakeConfig.__init__() got an unexpected keyword argument {unknown[0]!r}: "
                f"{unknown[0]}={kwargs[unknown[0]]!r} is not a SnakeConfig field; accepted: "
                + FIELD_NAMES
            )
        init(self, *args, **kwargs)

    return checked


SnakeConfig.__init__ = _refuse_unknown(SnakeConfig.__init__)


def preset_folder():
    """The folder of the presets: ``envs/`` beside the package, or ``snake_trl._presets`` in a
    wheel."""
    source = Path(__file__).resolve().parents[1] / "envs"
    if (source / "paper.toml").is_file():
        return source
    return resources.files("snake_trl._presets")


def preset_names() -> list[str]:
    """The names of the presets shipped in ``envs/``."""
    return sorted(p.name[:-5] for p in preset_folder().iterdir() if p.name.endswith(".toml"))


def load_preset(name: str, _chain: tuple[str, ...] = (), _folder: Path | None = None) -> dict:
    """The `SnakeEnv` keyword arguments of preset `name`, or of the TOML file at path `name`.
    A preset file's ``base`` is a preset name or a path relative to that file's folder."""
    if isinstance(name, os.PathLike):
        name = os.fspath(name)
    if not isinstance(name, str):
        where = f"preset {_chain[-1]!r}: base = " if _chain else "preset "
        raise ValueError(f"{where}{name!r} is not a preset name or path")
    path = Path(name) if _folder is None else _folder / name
    if name in _chain or path.resolve() in {Path(c).resolve() for c in _chain}:
        loop = " -> ".join([*_chain, name])
        raise ValueError(f"preset {_chain[0]!r} has a base that leads back to itself ({loop})")
    if path.suffix == ".toml" and path.is_file():
        try:
            text = path.read_text()
        except UnicodeDecodeError as err:
            raise ValueError(f"preset {name!r} is not text ({err.reason})") from None
    elif path.suffix == ".toml":
        beside = " (a base path is read from its preset file's folder)" if _folder else ""
        raise ValueError(f"preset file {str(path)!r} does not exist{beside}")
    else:
        names = preset_names()
        if name not in names:
            raise ValueError(
                f"preset {name!r} is not known; accepted: {', '.join(names)} "
                "or a path to a .toml file"
            )
        text = preset_folder().joinpath(f"{name}.toml").read_text()
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ValueError(f"preset {name!r} is not valid TOML ({err})") from None
    base = data.pop("base", None)
    if not isinstance(data.pop("description", ""), str):
        raise ValueError(f"preset {name!r}: description is not text; accepted: a TOML string")
    unknown = unknown_fields(data)
    if unknown:
        raise ValueError(f"preset {name!r} has unknown keys {unknown}; accepted: {FIELD_NAMES}")
    if base is None:  # a base of 0, false or "" is named as a bad base below
        return data
    folder = path.parent if path.suffix == ".toml" and path.is_file() else None
    try:  # a path beside a preset file is read from its folder, not from the cwd
        return {
            **load_preset(base, (*_chain, name if _folder is None else str(path)), folder),
            **data,
        }
    except ValueError as err:
        if "has a base that leads back to itself" in str(err):  # named from the top already
            raise
        raise ValueError(f"preset {name!r}: base = {base!r}: {err}") from None

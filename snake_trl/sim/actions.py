"""Action modes: how an action becomes a control step's joint targets.

A mode is one class here, registered by its name; ``SnakeConfig.action_mode`` picks it. A mode
declares its action bounds, what it appends to the observation, and keeps its own per-snake
state (the serpenoid wave phase, filtered parameters). Adding a mode is one class plus a preset
in ``envs/`` that selects it.

The wave every mode plays is the travelling wave ``theta_i = A e_i sin(psi - phi L_i)`` for
joint ``i = 0..N-1``, its phase integrated, ``psi <- psi + omega dt``, so a change of omega never
makes the joints jump. Its shape along the body (`wave_shape`) is the config's
``amplitude_shape`` and ``phase_shape``: Legendre coefficients over the body coordinate
``s in [-1, 1]`` (head to tail) of the amplitude envelope ``e_i = 1 + sum_k a_k P_k(s_i)`` and of
the lag between neighbouring joints, ``L_i = sum_{j<i} (1 + sum_k p_k P_k(s_j))``. Both empty
(the default) is the serpenoid, ``e_i = 1`` and ``L_i = i``.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.polynomial import legendre

from snake_trl.sim.keys import GAIT_PARAMETERS

ACTION_MODES: dict[str, type[ActionMode]] = {}
MODE_SETTINGS = {
    "residual_limit": ("residual", "smooth_residual"),
    "parameter_smoothing_s": ("smooth_serpenoid", "smooth_residual", "smooth_wave"),
    "wave_slope_range": ("wave", "smooth_wave"),
}
"""The config fields that only some action modes read, and those modes."""


def body_coordinates(num_joints: int) -> tuple[np.ndarray, np.ndarray]:
    """Where the joints sit along the body, ``s in [-1, 1]`` head to tail (num_joints,), and
    where the gaps between neighbouring joints do, their midpoints (num_joints - 1,)."""
    mid = (np.arange(num_joints - 1) + 0.5) * 2.0 / (num_joints - 1) - 1.0
    return np.linspace(-1.0, 1.0, num_joints), mid


def wave_shape(
    num_joints: int, amplitude_shape=(), phase_shape=()
) -> tuple[np.ndarray | None, np.ndarray]:
    """The wave's amplitude envelope ``e`` (num_joints,) and cumulative lag ``L`` (num_joints,)
    for the Legendre coefficients `amplitude_shape` (``a_1..a_K``) and `phase_shape`
    (``p_1..p_K``); ``e`` is None for a flat envelope, and ``L`` is ``0..N-1`` for a flat lag.
    Joint ``i`` sits at ``s_i = 2 i / (N - 1) - 1``, the lag between joints ``j`` and ``j + 1``
    at their midpoint."""
    envelope = None
    s, mid = body_coordinates(num_joints)
    if any(amplitude_shape):
        envelope = 1.0 + legendre.legval(s, [0.0, *amplitude_shape])
    lag = np.arange(num_joints)
    if any(phase_shape):
        gaps = 1.0 + legendre.legval(mid, [0.0, *phase_shape])
        lag = np.concatenate([[0.0], np.cumsum(gaps)])
    return envelope, lag


def mode_table(config) -> str:
    """The registered action modes as a Markdown table, their action sizes for `config`'s body
    (a `SnakeConfig`): for the docstrings and the docs, so a new mode is listed once it is
    registered."""
    rows = ["| Mode | Action size | Observes | The action |", "|------|------|------|------|"]
    for name, cls in ACTION_MODES.items():
        observed = ", ".join(f"``{k}``" for k in cls.observed) or "–"
        doc = " ".join(cls.__doc__.split())
        rows.append(f"| ``{name}`` | {len(cls.bounds(config))} | {observed} | {doc} |")
    return "\n".join(rows)


def register(cls: type[ActionMode]) -> type[ActionMode]:
    """Class decorator: make `cls` selectable as ``action_mode=cls.name``."""
    ACTION_MODES[cls.name] = cls
    return cls


class ActionMode:
    """The mode of one batch of snakes. `targets` is called once per control step with the
    clipped actions (snakes, action) and returns the joint targets (snakes, joints)."""

    name = ""
    label = "action 0"
    """What the action's first entry is, for plots."""
    observed: tuple[str, ...] = ()
    """Names of the values the mode appends to the observation, in order."""
    config_gait: tuple[str, ...] = ()
    """The serpenoid parameters the mode takes from the config, not from the action: an
    equation gait played in this mode must use the config's."""

    def __init__(self, config, num_snakes: int):
        self.config = config
        self.phase = np.zeros(num_snakes)
        self.envelope, self.lag = wave_shape(
            config.num_joints, config.amplitude_shape, config.phase_shape
        )

    @staticmethod
    def bounds(config) -> list[tuple[float, float]]:
        """(low, high) of every action entry."""
        raise NotImplementedError

    def reset(self, index: np.ndarray) -> None:
        self.phase[index] = 0.0

    def observe(self, index: np.ndarray) -> np.ndarray:
        """The values of `observed` for the snakes `index`, (len(index), len(observed))."""
        return np.zeros((len(index), 0))

    def targets(self, actions: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def phase_observation(self, index: np.ndarray) -> np.ndarray:
        """(sin psi, cos psi) of the snakes `index`' phase, (len(index), 2)."""
        return np.stack([np.sin(self.phase[index]), np.cos(self.phase[index])], axis=1)

    @staticmethod
    def gait_action(
        num_joints: int, amplitude, omega, phase_offset, shape=((), ())
    ) -> list[float] | None:
        """The constant action that plays the wave (A, omega, phi) of shape `shape` (the
        config's ``amplitude_shape`` and ``phase_shape``) in this mode, or None where that
        action changes with time."""
        return None

    def _wave(self, amplitude, omega, phase_offset) -> np.ndarray:
        """The wave's targets at the current phase; then advance the phase by omega dt."""
        targets = amplitude * np.sin(self.phase[:, None] - phase_offset * self.lag)
        if self.envelope is not None:
            targets = targets * self.envelope
        self.phase = self.phase + omega * self.config.control_dt
        return targets


def _smoothing_gain(config) -> float:
    """The per-step gain of a first-order low-pass filter of time constant
    ``parameter_smoothing_s``: ``x <- x + gain (target - x)``."""
    return 1.0 - math.exp(-config.control_dt / config.parameter_smoothing_s)


@register
class Omega(ActionMode):
    """The paper's: the action is omega (rad/s); A and phi are the config's."""

    name = "omega"
    label = "omega (rad/s)"
    config_gait = ("amplitude", "phase_offset")

    @staticmethod
    def gait_action(num_joints, amplitude, omega, phase_offset, shape=((), ())):
        return [omega]

    @staticmethod
    def bounds(config):
        return [config.omega_range]

    def targets(self, actions):
        return self._wave(self.config.amplitude, actions[:, 0], self.config.phase_offset)


@register
class Serpenoid(ActionMode):
    """The action is (A, omega, phi), used as given every step."""

    name = "serpenoid"
    label = "A (rad)"

    @staticmethod
    def bounds(config):
        return [config.amplitude_range, config.omega_range, config.phase_offset_range]

    @staticmethod
    def gait_action(num_joints, amplitude, omega, phase_offset, shape=((), ())):
        return [amplitude, omega, phase_offset]

    def targets(self, actions):
        return self._wave(actions[:, :1], actions[:, 1], actions[:, 2:])


@register
class Joints(ActionMode):
    """The action is one target angle per joint (rad)."""

    name = "joints"
    label = "joint 1 target (rad)"

    @staticmethod
    def bounds(config):
        return [(-config.joint_limit, config.joint_limit)] * config.num_joints

    def targets(self, actions):
        return actions


@register
class ClockedJoints(Joints):
    """The joints mode with a clock: the action is one target angle per joint (rad), and the
    phase of a clock advancing at the config's omega is observed as (sin psi, cos psi). The env
    plays no gait: the clock sets only the period a policy can lock its gait to."""

    name = "clocked_joints"
    observed = ("sin_clock_phase", "cos_clock_phase")

    def observe(self, index):
        return self.phase_observation(index)

    def targets(self, actions):
        self.phase = self.phase + self.config.omega * self.config.control_dt
        return actions


class _Filtered(ActionMode):
    """A mode whose parameters follow its action through a first-order low-pass filter of time
    constant ``parameter_smoothing_s``, ``p <- p + (1 - exp(-dt / tau)) (a - p)``, starting each
    episode from the config's gait (the mode's `gait_action`); the current parameters are
    observed. Put it before the unfiltered mode in the bases."""

    def __init__(self, config, num_snakes):
        super().__init__(config, num_snakes)
        shape = (config.amplitude_shape, config.phase_shape)
        gait = (config.amplitude, config.omega, config.phase_offset)
        self.start = np.array(self.gait_action(config.num_joints, *gait, shape))
        self.params = np.tile(self.start, (num_snakes, 1))
        self.gain = _smoothing_gain(config)

    def reset(self, index):
        super().reset(index)
        self.params[index] = self.start

    def observe(self, index):
        return self.params[index].copy()

    def targets(self, actions):
        self.params = self.params + self.gain * (actions - self.params)
        return super().targets(self.params)


@register
class SmoothSerpenoid(_Filtered, Serpenoid):
    """The action is the (A, omega, phi) the gait moves toward: the gait's parameters follow it
    through a first-order low-pass filter of time constant ``parameter_smoothing_s``,
    ``p <- p + (1 - exp(-dt / tau)) (a - p)``, starting each episode from the config's
    (amplitude, omega, phase_offset). The current parameters are observed."""

    name = "smooth_serpenoid"
    label = "A target (rad)"
    observed = ("amplitude", "omega", "phase_offset")


@register
class Residual(ActionMode):
    """The config's serpenoid (amplitude, omega, phase_offset) plus the action, a bounded
    correction per joint in [-residual_limit, residual_limit] rad: zero plays the equation gait,
    and a policy can shape it along the body and over the cycle. The wave phase is observed as
    (sin psi, cos psi)."""

    name = "residual"
    label = "joint 1 correction (rad)"
    observed = ("sin_wave_phase", "cos_wave_phase")
    config_gait = GAIT_PARAMETERS

    @staticmethod
    def gait_action(num_joints, amplitude, omega, phase_offset, shape=((), ())):
        return [0.0] * num_joints

    @staticmethod
    def bounds(config):
        return [(-config.residual_limit, config.residual_limit)] * config.num_joints

    def observe(self, index):
        return self.phase_observation(index)

    def targets(self, actions):
        cfg = self.config
        return self._wave(cfg.amplitude, cfg.omega, cfg.phase_offset) + actions


@register
class SmoothResidual(Residual):
    """The residual mode with its correction low-pass filtered like `SmoothSerpenoid`'s
    parameters (time constant ``parameter_smoothing_s``, starting each episode at zero): the
    action is the correction the joints move toward. A policy's exploration noise, new every
    control step, then reaches the joints as a slow wander, not a jerk
    (``experiments/action_smoothing.py --mode residual`` measures what that saves). The correction
    is not observed: the observed joint angles less the wave give it."""

    name = "smooth_residual"
    label = "joint 1 correction target (rad)"

    def __init__(self, config, num_snakes):
        super().__init__(config, num_snakes)
        self.correction = np.zeros((num_snakes, config.num_joints))
        self.gain = _smoothing_gain(config)

    def reset(self, index):
        super().reset(index)
        self.correction[index] = 0.0

    def targets(self, actions):
        self.correction = self.correction + self.gain * (actions - self.correction)
        cfg = self.config
        return self._wave(cfg.amplitude, cfg.omega, cfg.phase_offset) + self.correction


@register
class Wave(ActionMode):
    """The action is (A, omega, phi, a_1, p_1): the serpenoid's parameters and the linear terms
    of the wave's amplitude envelope and lag profile (`wave_shape`), used as given every step;
    the config's higher terms, if any, are kept. (A, omega, phi, 0, 0) is the serpenoid."""

    name = "wave"
    label = "A (rad)"

    @staticmethod
    def bounds(config):
        slope = config.wave_slope_range
        return [config.amplitude_range, config.omega_range, config.phase_offset_range, slope, slope]

    @staticmethod
    def gait_action(num_joints, amplitude, omega, phase_offset, shape=((), ())):
        a1, p1 = (float(terms[0]) if len(terms) else 0.0 for terms in shape)
        return [amplitude, omega, phase_offset, a1, p1]

    def __init__(self, config, num_snakes):
        super().__init__(config, num_snakes)
        n = config.num_joints
        rest = [(0.0, *terms[1:]) for terms in (config.amplitude_shape, config.phase_shape)]
        envelope, lag = wave_shape(n, *rest)
        self.rest_envelope = np.ones(n) if envelope is None else envelope
        self.rest_gaps = np.diff(lag)
        self.s, self.mid = body_coordinates(n)

    def targets(self, actions):
        amplitude, omega, phi, a1, p1 = (actions[:, k : k + 1] for k in range(5))
        envelope = self.rest_envelope + a1 * self.s
        gaps = self.rest_gaps + p1 * self.mid
        lag = np.concatenate([np.zeros((len(actions), 1)), np.cumsum(gaps, axis=1)], axis=1)
        targets = amplitude * envelope * np.sin(self.phase[:, None] - phi * lag)
        self.phase = self.phase + omega[:, 0] * self.config.control_dt
        return targets


@register
class SmoothWave(_Filtered, Wave):
    """The action is the (A, omega, phi, a_1, p_1) the wave's parameters follow through the
    low-pass filter of `SmoothSerpenoid`, starting each episode from the config's gait; the
    current parameters are observed. A policy that chooses the wave's parameters so changes the
    gait slowly, and its exploration noise costs little energy."""

    name = "smooth_wave"
    label = "A target (rad)"
    observed = ("amplitude", "omega", "phase_offset", "amplitude_slope", "phase_slope")

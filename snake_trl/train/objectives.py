"""Training objectives that price energy, computed from the step keys every batch carries.

The env's own reward is the paper's (``max(dx, 0) + v - 1``, 100 at the goal), optionally with
an absolute-work penalty (``energy_weight``). `SpeedConstrainedEnergy` replaces it, batch by
batch, with the Lagrangian of "spend the least absolute work per metre, subject to a mean speed
of at least ``target_speed``": each step's reward is

    r_t = scale * (lambda * (dx_t - v* dt) - E_t / (m g))

with ``dx_t`` the head's progress, ``E_t`` the step's absolute motor work and ``m g`` the
body's weight (so the energy term is the step's share of the cost of transport, in metres).
After each update the multiplier takes a dual-ascent step on the batch's mean speed,
``lambda <- max(0, lambda + lr * (v* - v) / v*)``: it grows while the snakes are too slow and
shrinks once they are faster than they need to be, so the learned gait lands at the target
speed and can be compared with the equation-gait frontier there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from snake_trl.errors import ConfigError
from snake_trl.sim.checks import check, unused
from snake_trl.sim.config import GRAVITY, SnakeConfig

OBJECTIVES: dict[str, type | None] = {"paper": None}
"""The objectives by name (``objective.name``): a class built as ``cls(cfg, snake)`` that relabels
each batch's rewards, or None for the env's own reward. `register` adds one."""


def register(name: str):
    """Class decorator: make the objective class selectable as ``objective.name=name``."""

    def add(cls):
        OBJECTIVES[name] = cls
        return cls

    return add


@dataclass
class ObjectiveConfig:
    name: str = "paper"
    """"paper": the env's reward; "speed_constrained": least absolute work at a target speed."""
    target_speed: float = 0.35
    """v* in m/s, the speed the constrained objective must keep on average."""
    multiplier: float = 1.0
    """The Lagrange multiplier lambda at the start of training."""
    multiplier_lr: float = 0.5
    """Dual-ascent step of lambda per batch, on the relative speed shortfall."""
    scale: float = 100.0
    """A constant factor on the constrained reward (its raw terms are centimetres a step)."""

    def __post_init__(self):
        if self.name not in OBJECTIVES:
            raise ConfigError(
                f"objective.name={self.name!r} is not known; accepted: {', '.join(OBJECTIVES)}"
            )
        check("objective.target_speed", self.target_speed, 0, 5, low_open=True)
        check("objective.multiplier", self.multiplier, 0, 1e6)
        check("objective.multiplier_lr", self.multiplier_lr, 0, 1e3)
        check("objective.scale", self.scale, 0, 1e6, low_open=True)
        if self.name == "paper":  # the env's own reward has none of the constrained terms
            fields = ("target_speed", "multiplier", "multiplier_lr", "scale")
            unused(self, fields, "objective.name=speed_constrained")


@register("speed_constrained")
class SpeedConstrainedEnergy:
    """The speed-constrained energy objective (see the module docstring); a checkpointable
    state (`state_dict`), so a resumed run goes on with its multiplier."""

    def __init__(self, cfg: ObjectiveConfig, snake: SnakeConfig):
        self.target, self.lr, self.scale = cfg.target_speed, cfg.multiplier_lr, cfg.scale
        self.multiplier = float(cfg.multiplier)
        self.dt, self.weight = snake.step_dt, snake.total_mass * GRAVITY

    def relabel(self, data) -> None:
        """Replace the batch's rewards (``("next", "reward")``) by the objective's."""
        step = data["next"]
        progress = step["progress_m"]
        energy = step["joint_abs_power"].sum(-1, keepdim=True) * self.dt
        reward = self.multiplier * (progress - self.target * self.dt) - energy / self.weight
        step["reward"] = (self.scale * reward).to(step["reward"].dtype)

    def ascend(self, data) -> dict:
        """One dual-ascent step on the batch's mean speed; returns what to log."""
        speed = data["next", "progress_m"].double().mean().item() / self.dt
        self.multiplier = max(0.0, self.multiplier + self.lr * (self.target - speed) / self.target)
        if not math.isfinite(self.multiplier):
            raise ConfigError(f"objective multiplier became {self.multiplier}")
        return {"multiplier": self.multiplier, "batch_speed_mps": speed}

    def state_dict(self) -> dict:
        return {"multiplier": torch.tensor(self.multiplier, dtype=torch.float64)}

    def load_state_dict(self, state: dict) -> None:
        multiplier = float(state["multiplier"])  # text, or a tensor of several: a ValueError
        if not (math.isfinite(multiplier) and multiplier >= 0):  # dual ascent keeps it >= 0
            raise ValueError(f"multiplier={multiplier!r}; accepted: a finite number >= 0")
        self.multiplier = multiplier


def make_objective(cfg: ObjectiveConfig, snake: SnakeConfig):
    """The objective of `cfg`, or None for the env's own (paper) reward."""
    cls = OBJECTIVES[cfg.name]
    return None if cls is None else cls(cfg, snake)

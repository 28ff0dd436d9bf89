"""The reward's terms, a registry like the action modes': each term is a function of one control
step's kinematics and the config that returns its weighted value per snake. The reward is their
sum, in registration order, as float32 (`snake_trl.sim.batch.SnakeBatch._compute_reward`), and
every step reports each term under ``reward_terms``.

A new term is one function with ``@register(name)``; its weight comes from the config's
``reward_weights`` (1 when left out), except ``energy``'s, which is ``energy_weight``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np


@dataclass
class Step:
    """What the terms read of one control step, per snake."""

    reached: np.ndarray
    """The goal was reached this step (bool)."""
    progress: np.ndarray
    """The head's progress toward the target this step (m)."""
    forward_velocity: np.ndarray
    """The centroid's velocity toward the target (m/s)."""
    abs_power: np.ndarray
    """Each joint's mean absolute power over the step (W), (snakes, joints)."""


TERMS: dict[str, Callable[[Step, object], np.ndarray]] = {}


def register(name: str):
    """Function decorator: add the term `name` to the reward."""

    def add(term):
        TERMS[name] = term
        return term

    return add


@register("progress")
def progress(step: Step, config) -> np.ndarray:
    """``max(dx, 0)``, 0 on the goal step."""
    return (
        np.where(step.reached, 0.0, np.maximum(step.progress, 0.0))
        * config.reward_weights["progress"]
    )


@register("velocity")
def velocity(step: Step, config) -> np.ndarray:
    """``v``, the centroid velocity toward the target, 0 on the goal step."""
    return np.where(step.reached, 0.0, step.forward_velocity) * config.reward_weights["velocity"]


@register("time")
def time(step: Step, config) -> np.ndarray:
    """``-1`` a step, 0 on the goal step."""
    return np.where(step.reached, 0.0, -1.0) * config.reward_weights["time"]


@register("goal")
def goal(step: Step, config) -> np.ndarray:
    """``goal_reward`` (100) on the step that reaches the goal."""
    return np.where(step.reached, config.goal_reward, 0.0) * config.reward_weights["goal"]


@register("energy")
def energy(step: Step, config) -> np.ndarray:
    """``-energy_weight * sum_k |tau_k phidot_k| dt``: 0 with the paper's reward."""
    return -config.energy_weight * step.abs_power.sum(axis=1) * config.control_dt

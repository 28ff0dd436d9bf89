"""Episode metrics and `evaluate`.

Signed and absolute power differ because a motor that brakes a swinging link does negative work:
the paper's ``q_k = 1/T \\int tau_k phidot_k dt`` lets that braking cancel driving work, as if
every motor regenerated energy perfectly. ``mean_abs_power_w`` integrates ``|tau_k phidot_k|``,
the work an actuator without regeneration must supply, and is the honest basis for efficiency;
``cost_of_transport`` divides that energy by weight times distance, so gaits of different
speeds and bodies of different sizes compare on one dimensionless scale.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from numbers import Integral

import numpy as np

from snake_trl.sim.checks import check, positive
from snake_trl.sim.config import GRAVITY
from snake_trl.sim.keys import GAIT_METRICS, SCORE_KEYS
from snake_trl.sim.starts import RESET_NOISE


def episode_metrics(
    *,
    reached: bool,
    steps: int,
    dt: float,
    progress_m: float,
    joint_energy_j,
    abs_energy_j: float,
    total_mass_kg: float,
    episode_return: float,
) -> dict:
    """Per-episode metrics from episode totals (see the module docstring for the definitions).

    `joint_energy_j` is the signed work of each joint, ``\\int tau_k phidot_k dt``;
    `abs_energy_j` is ``sum_k \\int |tau_k phidot_k| dt``.
    """
    check("steps", steps, 1, integer=True)
    positive("episode_metrics", dt=dt, total_mass_kg=total_mass_kg)
    duration = steps * dt
    joint_mean_power = np.asarray(joint_energy_j, dtype=np.float64) / duration
    distance = float(progress_m)
    return {
        "reached": bool(reached),
        "episode_return": float(episode_return),
        "episode_steps": int(steps),
        "time_to_target_s": duration if reached else math.nan,
        "speed_mps": distance / duration,
        "mean_power_w": float(joint_mean_power.sum()),
        "joint_mean_power_w": joint_mean_power.tolist(),
        "mean_abs_power_w": abs_energy_j / duration,
        "energy_j": float(abs_energy_j),
        "cost_of_transport": (
            abs_energy_j / (total_mass_kg * GRAVITY * distance) if distance > 0 else math.inf
        ),
    }


def control_steps(step, config) -> int:
    """The control steps an episode took, from its last step (a TensorDict of one env step's
    outputs): its ``sim_time_s`` over the control step. With ``action_repeat`` an env step is
    several control steps, and the one that ends the episode may end it early."""
    return round(step["sim_time_s"].item() / config.control_dt)


def reached_target(step) -> bool:
    """Whether a step (a TensorDict of one env step's outputs) ended at the goal: terminated,
    and not by a physics fault."""
    return bool(step["terminated"].item() and not step["physics_fault"].item())


def _base_env(env):
    base = getattr(env, "base_env", env)
    if not hasattr(base, "config") or tuple(env.batch_size) != ():
        raise ValueError(
            f"evaluate needs an unbatched SnakeEnv (or a TransformedEnv of one), "
            f"got {type(env).__name__} with batch_size {tuple(env.batch_size)}"
        )
    return base


def rollout_metrics(env, td) -> dict:
    """`episode_metrics` of one episode rolled out on `env` (a TensorDict of shape (T,))."""
    base = _base_env(env)
    dt, nxt = base.config.step_dt, td["next"]
    return episode_metrics(
        reached=reached_target(nxt[-1]),
        steps=control_steps(nxt[-1], base.config),
        dt=base.control_dt,
        progress_m=nxt["progress_m"].double().sum().item(),
        joint_energy_j=(nxt["joint_power"].double().sum(0) * dt).numpy(),
        abs_energy_j=nxt["joint_abs_power"].double().sum().item() * dt,
        total_mass_kg=base.total_mass,
        episode_return=nxt["reward"].double().sum().item(),
    )


def evaluate(env, policy, episodes: int = 1, callback=None) -> list[dict]:
    """Run `policy` deterministically for `episodes` episodes of `env`; one metrics dict each.

    `env` is a `SnakeEnv` or a `TransformedEnv` over one; `policy` is any TensorDict policy;
    `callback(env, td)` is passed to `env.rollout` (to render frames, say).
    Keys: ``reached``, ``time_to_target_s`` (NaN when not reached), ``speed_mps`` (net progress
    toward the target / time), ``mean_power_w`` (the paper's signed ``q = sum_k q_k``),
    ``joint_mean_power_w`` (the ``q_k``), ``mean_abs_power_w``, ``energy_j`` (absolute),
    ``cost_of_transport`` (absolute energy / (m g d)), plus ``episode_return`` and
    ``episode_steps``.
    """
    return [rollout_metrics(env, td) for td in rollouts(env, policy, episodes, callback)]


def rollouts(env, policy, episodes: int = 1, callback=None):
    """Yield `episodes` deterministic episodes of `policy` on `env`, each a TensorDict."""
    if isinstance(episodes, bool) or not isinstance(episodes, Integral) or episodes < 1:
        raise ValueError(f"episodes={episodes!r} is out of range; accepted: an integer >= 1")
    if not hasattr(env, "rollout") or not hasattr(env, "batch_size"):
        raise TypeError(
            f"env={env!r} is not an env; accepted: a SnakeEnv or a TransformedEnv over one"
        )
    if callback is not None and not callable(callback):
        raise TypeError(f"callback={callback!r} is not callable; accepted: None or f(env, td)")
    if not callable(policy):  # env.rollout would play random actions for None
        raise TypeError(
            f"policy={policy!r} is not a policy; accepted: a TensorDict policy, such as "
            "snake_trl.load_policy(<checkpoint>) or snake_trl.serpenoid_policy(env)"
        )
    max_steps = _base_env(env).max_episode_steps
    import torch
    from torchrl.envs.utils import ExplorationType, set_exploration_type

    for _ in range(episodes):
        with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):
            try:
                td = env.rollout(max_steps, policy, break_when_any_done=True, callback=callback)
            except RuntimeError as err:  # torch's words for a network made for other inputs
                if "mat1 and mat2 shapes cannot be multiplied" not in str(err):
                    raise
                spec = env.observation_spec.get("observation", None)
                size = f" of {spec.shape[-1]} values" if spec is not None else ""
                raise ValueError(
                    f"policy={type(policy).__name__} does not fit this env's observation{size} "
                    f"({str(err).splitlines()[0]}); accepted: a policy made for "
                    "this env (snake_trl.load_env(<checkpoint>) builds a checkpoint's own)"
                ) from None
        yield td


def summarize(results: list[dict]) -> dict:
    """Mean of each scalar metric over episodes (`episode_metrics`' dicts), plus the reach
    rate."""
    if not results or not all(isinstance(r, dict) and "reached" in r for r in results):
        raise ValueError(
            f"results={results!r:.80} is not accepted; accepted: one or more episodes' metrics "
            "(episode_metrics' dicts, as evaluate returns them)"
        )
    keys = [k for k, v in results[0].items() if not isinstance(v, list)]
    out = {k: float(np.mean([r[k] for r in results])) for k in keys}
    out["reach_rate"] = out.pop("reached")
    return out


def summarize_starts(episodes: Sequence[dict]) -> dict:
    """The mean and standard deviation over episodes of each of `GAIT_METRICS` (time to target
    over the episodes that reached; one that went backwards has an infinite cost of transport),
    the reach rate, and (where every episode kept them) the mean early and late action."""
    out = {"starts": len(episodes), "reach_rate": float(np.mean([e["reached"] for e in episodes]))}
    for key in GAIT_METRICS:
        values = np.array([e[key] for e in episodes], dtype=float)
        values = values[~np.isnan(values)]  # a miss has no time; a retreat costs inf per metre
        out[key] = float(values.mean()) if len(values) else math.nan
        spread = len(values) > 1 and np.isfinite(values).all()  # inf - inf has no spread
        out[f"{key}_std"] = float(values.std(ddof=1)) if spread else math.nan
    for key in ("action_early", "action_late"):
        if episodes and all(key in e for e in episodes):
            out[key] = np.mean([e[key] for e in episodes], axis=0).tolist()
    return out


SPEED_TOLERANCE = 0.03
"""A gait is at a target speed when its mean speed is within 3% of it."""


def play_policy(
    policy,
    env_kwargs: dict,
    seeds,
    reset_noise: float = RESET_NOISE,
    keys: Sequence[str] | None = SCORE_KEYS,
    callback=None,
) -> list[dict]:
    """The deterministic `policy` from each perturbed start in `seeds` on
    ``SnakeEnv(**env_kwargs)``: one record per start of `keys` (None: every metric of
    `evaluate`, and the mean early and late action). `callback(env, td)` is `env.rollout`'s."""
    from snake_trl.sim.env import SnakeEnv

    out = []
    for k in seeds:
        env = SnakeEnv(**{**env_kwargs, "reset_noise": reset_noise, "seed": k})
        try:
            (td,) = rollouts(env, policy, 1, callback)
            metrics = rollout_metrics(env, td)
        finally:
            env.close()
        action = td["action"].double().numpy()
        third = max(1, len(action) // 3)
        metrics["action_early"] = action[:third].mean(0).tolist()
        metrics["action_late"] = action[-third:].mean(0).tolist()
        out.append(metrics if keys is None else {key: metrics[key] for key in keys})
    return out

"""How well a serpenoid describes a gait: each joint's angle over an episode fitted by one
travelling sinusoid, ``theta_i(t) ~ a_i sin(omega t) + b_i cos(omega t) + c_i`` with one omega
for every joint (the paper's Fig. 4 reads the learned gait as a lateral undulation).

`serpenoid_fit` grids omega and solves the rest by least squares; its ``r2`` is the share of the
joint angles' variance the fit explains, over all joints. `run_fit` plays a run's deterministic
policy from start 0 (reset noise 0.05 rad) and caches the fit beside the checkpoint's hash.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from snake_trl.infra.files import cached_json
from snake_trl.sim.starts import RESET_NOISE
from snake_trl.studies.scores import sha256

OMEGAS = np.arange(0.05, 4.0, 0.01)
"""The frequencies tried, in rad/s: the omega mode's range and the learned gaits' span."""


def serpenoid_fit(time_s: np.ndarray, angles: np.ndarray) -> dict:
    """The best single-omega sinusoid per joint of `angles` (steps, joints) at `time_s`:
    ``{"omega", "r2", "amplitude"}`` (amplitude: the joints' mean fitted amplitude, rad), and
    the gait's shape along the body: ``amplitudes`` (rad) and ``lags`` (rad: each joint's phase
    behind the first's, unwrapped along the body) per joint."""
    time_s, angles = np.asarray(time_s, float), np.asarray(angles, float)
    centred = angles - angles.mean(axis=0)
    total = float((centred**2).sum())
    best = {"omega": float("nan"), "r2": float("nan"), "amplitude": float("nan")}
    if total == 0:
        return best
    for omega in OMEGAS:
        basis = np.stack([np.sin(omega * time_s), np.cos(omega * time_s), np.ones_like(time_s)], 1)
        coef, *_ = np.linalg.lstsq(basis, angles, rcond=None)
        r2 = 1.0 - float(((angles - basis @ coef) ** 2).sum()) / total
        if not r2 <= best["r2"]:  # the first, or better
            amplitudes = np.hypot(coef[0], coef[1])
            # a sin(wt) + b cos(wt) = r sin(wt + p): joint i lags the first by p_0 - p_i
            lags = np.unwrap(np.arctan2(coef[1, 0], coef[0, 0]) - np.arctan2(coef[1], coef[0]))
            best = {
                "omega": float(omega),
                "r2": r2,
                "amplitude": float(amplitudes.mean()),
                "amplitudes": amplitudes.tolist(),
                "lags": lags.tolist(),
            }
    return best


def _episode_fit(env, policy) -> dict:
    from snake_trl.sim.metrics import rollouts

    try:
        (td,) = rollouts(env, policy, 1)
    finally:
        env.close()
    step = td["next"]
    return serpenoid_fit(step["sim_time_s"].double().numpy().ravel(), step["joint_angle"].numpy())


def gait_fit(config, gait: dict, cache: Path) -> dict:
    """`serpenoid_fit` of the equation gait `gait` (A, omega, phi) on the body of `config` (a
    `SnakeConfig`) from start 0, cached by the gait and the body."""
    import dataclasses

    from snake_trl.sim.env import SnakeEnv
    from snake_trl.sim.serpenoid import serpenoid_policy

    played = dataclasses.replace(config, reset_noise=RESET_NOISE, **gait)
    key = {"gait": gait, "config": json.loads(json.dumps(played.to_dict()))}
    name = "_".join(f"{gait[k]:.4f}" for k in sorted(gait))

    def compute():
        env = SnakeEnv.from_config(played, seed=0)
        return _episode_fit(env, serpenoid_policy(env))

    path = Path(cache) / f"gait_n{config.num_joints:02d}_{name}__fit.json"
    return cached_json(path, key, compute, "fit")


def run_fit(run: Path, cache: Path) -> dict:
    """`serpenoid_fit` of the run's deterministic episode from start 0, cached in
    ``cache/<sweep>__<run>__fit.json`` while the checkpoint's SHA-256 matches."""
    run = Path(run)
    key = {"sha256": sha256(run / "last.pt"), "reset_noise": RESET_NOISE}

    def compute():
        from snake_trl.train.checkpoints import load_env, load_policy

        env = load_env(run / "last.pt", reset_noise=RESET_NOISE, seed=0)
        return _episode_fit(env, load_policy(run / "last.pt"))

    return cached_json(
        Path(cache) / f"{run.parent.name}__{run.name}__fit.json", key, compute, "fit"
    )


CONSTANT_OMEGAS = tuple(round(0.1 * k, 1) for k in range(1, 21))
"""The constant actions `constant_returns` plays: omega 0.1 to 2.0 rad/s, the paper's range."""


def constant_returns(config, cache: Path, omegas=CONSTANT_OMEGAS) -> list[dict]:
    """The episode of each constant omega in `omegas` (the config's A and phi) on the env of
    `config` from its first reset, the start its training episodes begin from: what a policy
    of the omega mode gets without ever changing its action, ``{"omega", "episode_return",
    "episode_steps", "speed_mps", "reached"}`` each. Cached by the config and the omegas."""
    from snake_trl.sim.serpenoid import play_gait

    key = constant_returns_key(config, omegas)

    def compute():
        kept = ("episode_return", "episode_steps", "speed_mps", "reached")
        played = [play_gait(config, omega=w) for w in omegas]
        return [
            {"omega": w, **{k: e[k] for k in kept}} for w, e in zip(omegas, played, strict=True)
        ]

    path = Path(cache) / f"constant_n{config.num_joints:02d}_{config.action_mode}.json"
    return cached_json(path, key, compute, "episodes")


def constant_returns_key(config, omegas=CONSTANT_OMEGAS) -> dict:
    """`constant_returns`' cache key."""
    return {"config": json.loads(json.dumps(config.to_dict())), "omegas": list(omegas)}

"""How well a serpenoid describes a gait: each joint's angle over an episode fitted by one
travelling sinusoid, ``theta_i(t) ~ a_i sin(omega t) + b_i cos(omega t) + c_i`` with one omega
for every joint (the paper's Fig. 4 reads the learned gait as a lateral undulation).

`serpenoid_fit` grids omega and solves the rest by least squares; its ``r2`` is the share of the
joint angles' variance the fit explains, over all joints. `shape_fit` tests the shape window by
window, so that a frequency that changes over the episode is tracked: in each window of two
periods, the share one sinusoid explains and how far the joints' phase lags are from a straight
line along the body (a serpenoid's lag grows by phi per joint). `run_shape` plays a run's
deterministic policy from the starts `SHAPE_STARTS` (reset noise 0.05 rad) and caches the fits
beside the checkpoint's hash; `gait_shape` does the same for an equation gait, the reference.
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
    if total == 0:  # no joint moved: no wave, of amplitude 0 and no lag
        joints = angles.shape[1]
        return best | {"amplitude": 0.0, "amplitudes": [0.0] * joints, "lags": [np.nan] * joints}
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


SHAPE_STARTS = tuple(range(5))
"""The perturbed starts a gait's shape is fitted from."""
WINDOW_PERIODS = 2
"""A window of `shape_fit` spans two periods of the episode's own best omega; windows overlap
by half."""


def shape_fit(time_s: np.ndarray, angles: np.ndarray) -> dict:
    """The gait's shape window by window (`WINDOW_PERIODS` periods of the whole episode's best
    omega, half overlapping): ``r2``, the mean over windows of the share one sinusoid explains;
    ``lag_rms``, the mean over windows of the joints' phase lags' RMS distance (rad) from their
    least-squares line along the body; ``phi``, the mean slope of that line (rad per joint); and
    ``omegas``, each window's frequency (rad/s)."""
    time_s, angles = np.asarray(time_s, float), np.asarray(angles, float)
    omega = serpenoid_fit(time_s, angles)["omega"]
    nan = {"r2": float("nan"), "lag_rms": float("nan"), "phi": float("nan"), "omegas": []}
    if not omega > 0:
        return nan
    width = WINDOW_PERIODS * 2 * np.pi / omega
    windows, start = [], time_s[0]
    while start + width <= time_s[-1] + 1e-9:
        inside = (time_s >= start) & (time_s < start + width)
        fit = serpenoid_fit(time_s[inside], angles[inside])
        if "lags" in fit:  # a window with motion
            joint = np.arange(len(fit["lags"]))
            slope, offset = np.polyfit(joint, fit["lags"], 1)
            off_line = np.asarray(fit["lags"]) - (slope * joint + offset)
            windows.append((fit["r2"], float(np.sqrt(np.mean(off_line**2))), slope, fit["omega"]))
        start += width / 2
    if not windows:
        return nan
    r2, lag_rms, phi, omegas = (list(column) for column in zip(*windows, strict=True))
    return {
        "r2": float(np.mean(r2)),
        "lag_rms": float(np.mean(lag_rms)),
        "phi": float(np.mean(phi)),
        "omegas": [float(w) for w in omegas],
    }


def _episode_shape(env, policy) -> dict:
    from snake_trl.sim.metrics import rollouts

    try:
        (td,) = rollouts(env, policy, 1)
    finally:
        env.close()
    step = td["next"]
    return shape_fit(step["sim_time_s"].double().numpy().ravel(), step["joint_angle"].numpy())


_SHAPE_KEY = {"starts": list(SHAPE_STARTS), "window_periods": WINDOW_PERIODS}
"""What every shape cache is keyed by besides its gait or checkpoint."""


def _over_starts(fits: list[dict]) -> dict:
    """The mean of each start's `shape_fit`, with the starts' own fits kept."""
    out = {key: float(np.mean([f[key] for f in fits])) for key in ("r2", "lag_rms", "phi")}
    return out | {"starts": fits}


def gait_shape(config, gait: dict, cache: Path) -> dict:
    """`shape_fit` of the equation gait `gait` (A, omega, phi) on the body of `config` (a
    `SnakeConfig`) from each of `SHAPE_STARTS`, averaged over them; cached by the gait, the
    body and the starts."""
    import dataclasses

    from snake_trl.sim.env import SnakeEnv
    from snake_trl.sim.serpenoid import serpenoid_policy

    played = dataclasses.replace(config, reset_noise=RESET_NOISE, **gait)
    key = {"gait": gait, "config": json.loads(json.dumps(played.to_dict())), **_SHAPE_KEY}
    name = "_".join(f"{gait[k]:.4f}" for k in sorted(gait))

    def compute():
        envs = [SnakeEnv.from_config(played, seed=k) for k in SHAPE_STARTS]
        return _over_starts([_episode_shape(env, serpenoid_policy(env)) for env in envs])

    path = Path(cache) / f"gait_n{config.num_joints:02d}_{name}__shape.json"
    return cached_json(path, key, compute, "shape")


def run_shape(run: Path, cache: Path) -> dict:
    """`shape_fit` of the run's deterministic episodes from each of `SHAPE_STARTS`, averaged
    over them; cached in ``cache/<sweep>__<run>__shape.json`` while the checkpoint's SHA-256
    matches."""
    run = Path(run)
    key = {"sha256": sha256(run / "last.pt"), "reset_noise": RESET_NOISE, **_SHAPE_KEY}

    def compute():
        from snake_trl.train.checkpoints import load_env, load_policy

        policy = load_policy(run / "last.pt")
        return _over_starts(
            [
                _episode_shape(load_env(run / "last.pt", reset_noise=RESET_NOISE, seed=k), policy)
                for k in SHAPE_STARTS
            ]
        )

    return cached_json(
        Path(cache) / f"{run.parent.name}__{run.name}__shape.json", key, compute, "shape"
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

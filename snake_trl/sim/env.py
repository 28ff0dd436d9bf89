"""`SnakeEnv`: the paper's PyBullet snake as a native TorchRL environment."""

from __future__ import annotations

import textwrap
from numbers import Integral

import numpy as np
import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from snake_trl.errors import ConfigError
from snake_trl.sim.actions import mode_table
from snake_trl.sim.batch import SnakeBatch
from snake_trl.sim.config import REWARD_TERMS, SnakeConfig, load_preset
from snake_trl.sim.keys import STEP_KEYS, key_table
from snake_trl.sim.starts import start_angles


class SnakeEnv(EnvBase):
    r"""A chain of spheres on revolute z-axis joints that crawls 10 m to a target.

    ## Description
    The robot of Liu & Barati Farimani, "An Energy-Saving Snake Locomotion Gait Policy Obtained
    Using Deep Reinforcement Learning", built in code like PyBullet's own ``snake.py`` example:
    ``num_joints + 1`` spheres (radius 0.25 m, 1 kg, 0.01 m apart) lie along +y with the head
    (red) at the origin. Every sphere has anisotropic friction ``[1, 0.01, 0.01]`` scaling a
    lateral friction of 2.0, so it slides freely along the body and grips across it, and lateral
    undulation pushes the body forward (-y). Each joint is a position-controlled motor with a
    10 N·m torque limit. Physics runs at 240 Hz and the agent acts every 1/30 s (8 substeps).
    Each snake owns its own PyBullet DIRECT client, so envs in one process, the snakes of a
    batched env, and ``ParallelEnv`` workers share no state.

    ## Joints
    | Index | Joint                          | Range (rad)                 |
    |-------|--------------------------------|-----------------------------|
    | 0     | head sphere to sphere 1        | [-joint_limit, joint_limit] |
    | i     | sphere i to sphere i + 1       | [-joint_limit, joint_limit] |
    | N - 1 | sphere N - 1 to the tail       | [-joint_limit, joint_limit] |

    ## Action space, by ``action_mode``
    The serpenoid gait is ``theta_i = A sin(psi - i phi)`` for joint ``i = 0..N-1`` (the paper's
    ``(i - 1) phi`` with 1-based ``i``), where the wave phase is integrated,
    ``psi <- psi + omega dt``, so changing omega never makes the joints jump. With a shape along
    the body (``amplitude_shape``, ``phase_shape``) every mode plays the travelling wave
    ``theta_i = A e_i sin(psi - phi L_i)`` instead (`snake_trl.sim.actions.wave_shape`).

    The modes, their action sizes and what each observes are listed under "Action modes"
    below; `snake_trl.sim.actions` defines them, one class each.

    An out-of-range action is clipped to the spec before it is used, as Gymnasium's MuJoCo envs
    leave to the simulator; a non-finite action raises ``ValueError`` and a non-float one
    ``TypeError``.

    ## Observation space (key ``observation``, Table I of the paper)
    | Index | Observation                                       | Unit |
    |-------|---------------------------------------------------|------|
    | 0     | head x                                            | m    |
    | 1     | head y                                            | m    |
    | 2     | sin of the head yaw                               |      |
    | 3     | cos of the head yaw                               |      |
    | 4     | centroid x                                        | m    |
    | 5     | centroid y                                        | m    |
    | 6     | sin of the centroid yaw (circular mean of links)  |      |
    | 7     | cos of the centroid yaw                           |      |
    | 8     | centroid velocity toward the target               | m/s  |
    | 9..   | joint angles, then joint velocities, if ``include_joint_state`` | rad, rad/s |
    | then  | what the action mode observes (see below)         |      |

    Yaw 0 is the starting pose, body axis along -y. The centroid velocity is the mean over the
    control step, ``(c_t - c_{t-1}) / dt``.

    ## Action modes
    ``action_mode`` picks how an action becomes the joint targets (`snake_trl.sim.actions`;
    sizes for 17 joints):

    {action_modes}

    ## Step keys
    Besides ``reward``, ``done``, ``terminated``, ``truncated`` and ``physics_fault``, every
    step (and, where it makes sense, every reset) carries, per snake (`snake_trl.sim.keys`):

    {step_keys}

    and ``reward_terms``, the reward's terms (below).

    ## Rewards
    ``reward = progress + velocity + time + goal + energy``, the terms under ``reward_terms``,
    each scaled by its weight in ``reward_weights`` (1 when left out, as in the paper's reward;
    the ``energy`` term's weight is ``energy_weight``):

    - ``progress = max(dx, 0)``: dx is the head's progress toward the target this step (m);
    - ``velocity = v``: the centroid velocity toward the target (m/s);
    - ``time = -1``;
    - ``goal = goal_reward`` (100) on the step that reaches the goal; on that step progress,
      velocity and time are 0, so the reward is 100 as in the paper;
    - ``energy = -energy_weight * sum_k |tau_k phidot_k| dt``; ``energy_weight`` defaults to 0,
      the paper's reward.

    ## Starting state
    Straight along +y, at rest. With ``reset_noise > 0`` each joint starts at an angle drawn
    uniformly in ``[-reset_noise, reset_noise]`` from the env's private generator. The default
    is 0: the paper resets to a fixed pose.

    ## Episode end
    - ``terminated`` when the goal is reached. By default the goal is the line through the
      target square to the starting body axis: the head must advance ``target_distance`` (10 m).
      The omega-mode gait cannot steer, and a serpenoid drifts sideways by tens of cm over 10 m,
      so asking it to hit a point would score steering it does not have. Pass ``goal_radius`` to
      require the head within that radius of the point ``(0, -target_distance)`` instead.
    - ``truncated`` after ``max_episode_steps`` control steps (1800, 60 s).
    - ``terminated`` with ``physics_fault`` set if the simulation goes non-finite or a sphere
      leaves the ground plane (more than a diameter from resting height): the step returns the
      last good observation with zero reward and power, so training and evaluation go on.

    ## Batched snakes
    ``SnakeEnv(num_envs=N)`` is N snakes stepped by this one process, ``batch_size=[N]``, the
    way TorchRL's ``GymEnv(num_envs=...)`` and VMAS are batched: every spec carries the leading
    ``N``, an action is ``(N, *action)``, and a reset with TorchRL's ``"_reset"`` mask resets
    only the snakes it marks. Each snake has its own PyBullet client (a snake's trajectory is
    bit-identical to the same snake run alone) and its own reset-noise generator: snake ``k`` of
    ``SnakeEnv(num_envs=N, seed=s)`` is, bit for bit, ``SnakeEnv(seed=SnakeEnv.snake_seed(s,
    k))`` given the same actions, across its own resets. ``num_envs=None`` (the default) is one
    snake with unbatched specs.

    ## Arguments
    See `snake_trl.sim.config.SnakeConfig`: every field is a keyword argument here, checked on
    construction (``ValueError`` naming the value and the accepted range). ``num_joints`` is
    accepted from 2 to 64; ``num_envs`` from 1 to 4096, or None.

    ## Version history
    - v1 (``snake_trl/Snake-v1``): power is metered with each substep's midpoint velocity (it
      used the end-of-substep velocity, 1-1.6% high in absolute power), a centroid accelerating
      faster than friction allows is a physics fault, the "smooth_serpenoid" and "residual"
      action modes and ``reward_weights`` are new, and ``num_envs`` batches snakes. The
      omega, serpenoid and joints trajectories are bit-identical to v0's.
    - v0 (``snake_trl/Snake-v0``): first release.
    """

    batch_locked = True
    metadata = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(
        self,
        num_joints: int = 17,
        action_mode: str = "omega",
        seed: int | None = None,
        device=None,
        num_envs: int | None = None,
        **kwargs,
    ):
        self.config = SnakeConfig(num_joints=num_joints, action_mode=action_mode, **kwargs)
        if num_envs is not None and (
            isinstance(num_envs, bool)
            or not isinstance(num_envs, Integral)
            or not 1 <= num_envs <= 4096
        ):
            raise ConfigError(
                f"num_envs={num_envs!r} is out of range; accepted: None or an integer in [1, 4096]"
            )
        self.num_envs = num_envs
        batch = torch.Size([]) if num_envs is None else torch.Size([num_envs])
        try:  # a tensor there must also come back: a "meta" device holds no values
            torch.zeros(1, device=device).cpu().item()
        except (RuntimeError, AssertionError, TypeError, NotImplementedError):
            raise ConfigError(
                f"device={device!r} is not usable here; accepted: None, 'cpu' or a device this "
                "torch build has (the physics runs on the CPU either way)"
            ) from None
        super().__init__(device=device, batch_size=batch)
        self.batch = SnakeBatch(self.config, num_envs or 1)
        self.preset = None
        self._make_spec()
        if seed is None:
            seed = int(torch.empty((), dtype=torch.int64).random_().item())
        self.set_seed(seed)

    @classmethod
    def from_config(cls, config: SnakeConfig, **env_options) -> SnakeEnv:
        """The env of `config`; `env_options` are the env's own (seed, num_envs, device)."""
        if not isinstance(config, SnakeConfig):
            raise TypeError(
                f"config={config!r:.60} is not accepted; accepted: a SnakeConfig (a mapping of "
                "its fields goes to SnakeEnv(**fields))"
            )
        return cls(**config.to_dict(), **env_options)

    @classmethod
    def from_preset(cls, name: str, **overrides) -> SnakeEnv:
        """Build the env of preset `name` (a file in ``envs/`` or a path), with `overrides`."""
        env = cls(**{**load_preset(name), **overrides})
        env.preset = name
        return env

    @staticmethod
    def snake_seed(seed: int, index: int) -> int:
        """The seed of snake `index` of a batched env seeded `seed`: a solo
        ``SnakeEnv(seed=snake_seed(seed, index))`` meets the same starts."""
        for name, value, high in (("seed", seed, 2**64), ("index", index, None)):
            integer = isinstance(value, Integral) and not isinstance(value, bool)
            if not integer or value < 0 or (high is not None and value >= high):
                accepted = "an integer >= 0" if high is None else "an integer in [0, 2**64)"
                raise ValueError(
                    f"snake_seed {name}={value!r} is out of range; accepted: {accepted}"
                )
        return int(np.random.SeedSequence([int(seed), int(index)]).generate_state(1, np.uint64)[0])

    num_joints = property(lambda self: self.config.num_joints)
    action_mode = property(lambda self: self.config.action_mode)
    control_dt = property(lambda self: self.config.control_dt, doc="Control step in s.")
    max_episode_steps = property(lambda self: self.config.max_episode_steps)
    total_mass = property(lambda self: self.config.total_mass, doc="Body mass in kg.")

    def _make_spec(self):
        cfg, batch = self.config, tuple(self.batch_size)
        vec = {"dtype": torch.float32}

        def unbounded(size):
            return Unbounded(shape=(*batch, size), **vec)

        def flag():
            return Categorical(2, shape=(*batch, 1), dtype=torch.bool)

        self.observation_spec = Composite(
            **{k.name: unbounded(k.size(cfg)) for k in STEP_KEYS},
            reward_terms=Composite(
                {k: unbounded(1) for k in REWARD_TERMS}, shape=torch.Size(batch)
            ),
            physics_fault=flag(),
            shape=torch.Size(batch),
        )
        low = torch.as_tensor(cfg.action_low, dtype=torch.float32).expand(*batch, -1)
        high = torch.as_tensor(cfg.action_high, dtype=torch.float32).expand(*batch, -1)
        self.action_spec = Bounded(
            low=low.clone(), high=high.clone(), shape=low.shape, dtype=torch.float32
        )
        self.reward_spec = unbounded(1)
        self.done_spec = Composite(
            done=flag(), terminated=flag(), truncated=flag(), shape=torch.Size(batch)
        )

    def _set_seed(self, seed: int | None) -> None:
        batch = self.__dict__.get("batch")
        if batch is not None and batch.bodies[0].client is None:
            raise RuntimeError("set_seed() on a closed env; build a new env to go on")
        if seed is not None and (
            isinstance(seed, bool) or not isinstance(seed, Integral) or not 0 <= seed < 2**64
        ):
            raise ValueError(
                f"seed={seed!r} is out of range; accepted: None or an integer in [0, 2**64)"
            )
        # the seed last set (None: fresh entropy); streams drawn beside the env, such as its
        # exploration noise (snake_trl.train.exploration), are made from it too
        self.seed_value = seed
        seeds = (
            [seed]
            if self.num_envs is None
            else [None if seed is None else self.snake_seed(seed, k) for k in range(self.num_envs)]
        )
        self.rngs = []
        for value in seeds:
            rng = torch.Generator()
            if value is None:
                rng.seed()  # a fresh seed for this generator only; the global RNG is left alone
            else:
                rng.manual_seed(int(value))
            self.rngs.append(rng)

    def _initial_joint_angles(self, index) -> list[np.ndarray | None]:
        noise, n = self.config.reset_noise, self.config.num_joints
        if noise == 0:
            return [None] * len(index)
        return [start_angles(self.rngs[k], n, noise) for k in index]

    _FLOAT_KEYS = tuple(k.name for k in STEP_KEYS)

    def _to_tensordict(self, out: dict) -> TensorDict:
        """One float32 tensor (snakes, values) for every float value of the step, split into
        views: one conversion instead of one per key."""
        rows = self.batch.num_snakes
        # a reset reports no progress or power: zeros of the width a step's values have
        parts = [
            np.reshape(out[k.name], (rows, -1))
            if k.name in out
            else np.zeros((rows, k.size(self.config)))
            for k in STEP_KEYS
        ]
        terms = out.get("reward_terms")
        parts.append(
            np.zeros((rows, len(REWARD_TERMS)))
            if terms is None
            else np.stack([terms[k] for k in REWARD_TERMS], axis=1)
        )
        parts.append(
            np.reshape(out["reward"], (rows, 1)) if "reward" in out else np.zeros((rows, 1))
        )
        flat = torch.from_numpy(np.concatenate(parts, axis=1).astype(np.float32))
        *values, reward_terms, reward = flat.split([p.shape[1] for p in parts], dim=1)
        td = dict(zip(self._FLOAT_KEYS, values, strict=True))
        td["reward_terms"] = dict(zip(REWARD_TERMS, reward_terms.split(1, dim=1), strict=True))
        false = np.zeros(rows, dtype=bool)
        terminated, truncated = out.get("terminated", false), out.get("truncated", false)
        flags = torch.from_numpy(
            np.stack(
                [terminated, truncated, terminated | truncated, out.get("physics_fault", false)], 1
            )
        )
        td["terminated"], td["truncated"], td["done"], td["physics_fault"] = flags.split(1, dim=1)
        if "reward" in out:
            td["reward"] = reward
        result = TensorDict(td, batch_size=[rows], device=self.device)
        return result[0] if self.num_envs is None else result

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        mask = None if tensordict is None else tensordict.get("_reset", None)
        count = self.batch.num_snakes
        if mask is None:
            index = np.arange(count)
        else:
            if mask.dtype != torch.bool or mask.numel() != count:
                raise ValueError(
                    f"_reset mask of shape {tuple(mask.shape)} and dtype {mask.dtype} is not "
                    f"accepted; accepted: a torch.bool mask of {count} element(s), one per snake"
                )
            index = mask.reshape(count).nonzero().flatten().numpy()
            if not len(index):  # an empty mask resets nothing, as in TorchRL
                self.batch.require("a reset with an all-False _reset mask")
                return self._to_tensordict({k: v.copy() for k, v in self.batch._last.items()})
        return self._to_tensordict(self.batch.reset(index, self._initial_joint_angles(index)))

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        action = tensordict.get("action", None)
        if action is None:
            have = sorted(map(str, tensordict.keys()))
            raise ValueError(f"no 'action' in the TensorDict ({have}); accepted: one with it")
        if not isinstance(action, torch.Tensor):  # text or None: tensordict's NonTensorData
            value = getattr(action, "data", action)
            raise TypeError(
                f"action {value!r} is not a tensor; accepted: a float tensor of shape "
                f"{tuple(self.action_spec.shape)}"
            )
        if not action.dtype.is_floating_point:
            raise TypeError(f"action dtype {action.dtype} is not accepted; accepted: a float dtype")
        if action.shape != self.action_spec.shape:
            raise ValueError(
                f"action shape {tuple(action.shape)} is not accepted; accepted: "
                f"{tuple(self.action_spec.shape)} in {self.action_mode!r} mode"
            )
        if action.device.type == "meta":  # shapes only: no values to play
            raise ValueError(
                "action on device 'meta' is not accepted; accepted: a tensor with values"
            )
        actions = action.detach().cpu().double().numpy().reshape(self.batch.num_snakes, -1)
        if not np.isfinite(actions).all():
            raise ValueError(
                f"action {action.tolist()} is not finite; accepted: finite values "
                "(out-of-range values are clipped to the action spec)"
            )
        return self._to_tensordict(self.batch.step(actions))

    def render(self, snake: int | None = None) -> np.ndarray:
        """RGB frames of the current state, the camera following each snake's centroid: one
        frame (H, W, 3) of snake `snake`, or with None one per snake (N, H, W, 3) for a
        batched env (as TorchRL's ``PixelRenderTransform`` and ``VideoRecorder`` take a
        batch) and the one snake's (H, W, 3) otherwise."""
        count = self.batch.num_snakes
        if snake is None:
            if not self.batch_size:
                return self.batch.render(0)
            return np.stack([self.batch.render(k) for k in range(count)])
        if isinstance(snake, bool) or not isinstance(snake, Integral) or not 0 <= snake < count:
            raise ValueError(
                f"snake={snake!r} is out of range; accepted: None or an integer in 0 to {count - 1}"
            )
        return self.batch.render(snake)

    def rollout(self, max_steps: int, *args, **kwargs):
        """TorchRL's `EnvBase.rollout`, with a one-line error for fewer than one step."""
        if isinstance(max_steps, bool) or not isinstance(max_steps, Integral) or max_steps < 1:
            raise ValueError(f"max_steps={max_steps!r} is out of range; accepted: an integer >= 1")
        return super().rollout(max_steps, *args, **kwargs)

    def __deepcopy__(self, memo):  # a copy would step the same physics clients
        raise TypeError("a SnakeEnv is not copied; accepted: SnakeEnv.from_config(env.config)")

    def __reduce_ex__(self, protocol):  # its physics clients live in this process
        raise TypeError("a SnakeEnv is not pickled; accepted: pickle its config (env.config)")

    def close(self, *, raise_if_closed: bool = True):
        batch = self.__dict__.get("batch")
        if batch is not None:
            batch.close()
        super().close(raise_if_closed=raise_if_closed)


SnakeEnv.__doc__ = SnakeEnv.__doc__.replace(
    "    {step_keys}", textwrap.indent(key_table(), "    ")
).replace("    {action_modes}", textwrap.indent(mode_table(SnakeConfig()), "    "))

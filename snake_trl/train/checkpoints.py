"""Recipe checkpoints: saving them atomically, loading them with one-line errors, and the policy
and env a checkpoint holds."""

from __future__ import annotations

import io
import math
import os
import zipfile
from numbers import Real
from pathlib import Path

import torch
from tensordict.nn import InteractionType
from torchrl.data.replay_buffers.samplers import SamplerWithoutReplacement
from torchrl.modules import ProbabilisticActor

from snake_trl.errors import ConfigError
from snake_trl.infra.files import torn_archive, write_bytes_atomic
from snake_trl.sim.config import FIELD_NAMES, SnakeConfig, unknown_fields
from snake_trl.sim.env import SnakeEnv
from snake_trl.train.config import MAX_FRAMES
from snake_trl.train.models import (
    JointFeedback,
    feedback_shape,
    make_feedback_policy,
    make_models,
)

FORMAT = 1
"""The checkpoint format this version writes and reads (a checkpoint without one is format 1,
the format before the field existed)."""


def save_atomic(obj, path: Path):
    """torch.save to memory, then to a temporary file renamed onto `path`: a kill never leaves
    a half-written file, and a failed write (a full disk) is an `OSError` naming `path`, not
    torch's serializer error."""
    buffer = io.BytesIO()
    torch.save(obj, buffer)
    write_bytes_atomic(buffer.getvalue(), path)


def load_checkpoint(path, *, for_resume: bool = False) -> dict:
    """A recipe checkpoint, with a one-line error if it is missing, unreadable or not one of
    ours (a zip whose entries fail their CRC check included: torch reads them unchecked);
    `for_resume` also asks for the training state a resume needs."""
    if not isinstance(path, str | os.PathLike):
        raise TypeError(
            f"checkpoint={path!r} ({type(path).__name__}) is not a path; accepted: a str or "
            "os.PathLike naming a .pt file"
        )
    if not str(path):
        raise ConfigError("checkpoint '' is empty; accepted: the path of a .pt file")
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"checkpoint {str(path)!r} does not exist or is not a file")
    if path.stat().st_size == 0:
        raise ConfigError(f"checkpoint {str(path)!r} is empty (0 bytes)")
    if zipfile.is_zipfile(path):
        torn = torn_archive(path)
        if torn is not None:
            raise ConfigError(
                f"checkpoint {str(path)!r} is corrupt: {torn} fails its CRC check; accepted: a "
                "checkpoint as it was saved"
            )
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as err:  # torch raises many types for a corrupt file
        reason = f"{type(err).__name__}: {err}".splitlines()[0]
        raise ConfigError(
            f"checkpoint {str(path)!r} is not readable as a torch checkpoint ({reason})"
        ) from None
    needed = {"actor", "env_kwargs"}
    if for_resume:
        needed |= {"recipe", "config", "critic", "frames", "best_score", "rng"}
    missing = sorted(needed - set(ckpt)) if isinstance(ckpt, dict) else sorted(needed)
    resumable = {"actor", "env_kwargs", "recipe"} <= set(ckpt) if isinstance(ckpt, dict) else False
    if missing and resumable and isinstance(ckpt["recipe"], str):  # a whole one, of another kind
        raise ConfigError(
            f"checkpoint {str(path)!r} is {ckpt['recipe']}'s, which has no training state "
            f"to resume (missing: {', '.join(missing)}); accepted: a checkpoint of a PPO or "
            "TRPO run (an evolution strategy's policy starts one with model.feedback_init=)"
        )
    if missing:
        raise ConfigError(
            f"checkpoint {str(path)!r} is not a snake_trl recipe checkpoint "
            f"(missing: {', '.join(missing)})"
        )
    version = ckpt.get("format", 1)
    if type(version) is not int or version != FORMAT:  # "1" and True are not the format 1
        raise ConfigError(
            f"checkpoint {str(path)!r} has format={version!r} ({type(version).__name__}); "
            f"this snake_trl reads format {FORMAT} (an int)"
        )
    bad = [
        f"{key}={_shown(ckpt[key])} (accepted: {accepted})"
        for key, (fits, accepted) in _FIELDS.items()
        if key in ckpt and not fits(ckpt[key])
    ]
    lagged = ckpt.get("lagged_actor")
    if _weights(lagged) and _weights(ckpt["actor"]) and _shapes(lagged) != _shapes(ckpt["actor"]):
        bad.append("lagged_actor (accepted: the actor's tensors, names and shapes)")
    if isinstance(ckpt["env_kwargs"], dict):
        bad += [
            f"env_kwargs.{k} (accepted: {FIELD_NAMES})" for k in unknown_fields(ckpt["env_kwargs"])
        ]
    if bad:
        raise ConfigError(
            f"checkpoint {str(path)!r} is not a snake_trl recipe checkpoint "
            f"(fields of the wrong type, out of range or unknown: {'; '.join(bad)})"
        )
    nonfinite = [
        f"{net}.{key}"
        for net in ("actor", "critic", "lagged_actor")
        for key, value in ckpt.get(net, {}).items()
        if isinstance(value, torch.Tensor)
        and value.is_floating_point()
        and not torch.isfinite(value).all()
    ]
    if nonfinite:
        raise ConfigError(
            f"checkpoint {str(path)!r} has weights that are not finite: "
            f"{', '.join(nonfinite[:3])}{' ...' if len(nonfinite) > 3 else ''}; accepted: finite"
        )
    try:
        SnakeConfig(**ckpt["env_kwargs"])
    except (ValueError, TypeError) as err:
        raise ConfigError(
            f"checkpoint {str(path)!r}: its env_kwargs are not a body this version builds "
            f"({str(err).splitlines()[0]})"
        ) from None
    return ckpt


def _shown(value) -> str:
    """A checkpoint field's value as an error names it: its repr, cut to 40 characters."""
    text = repr(value) if not isinstance(value, torch.Tensor) else f"a {value.dtype} tensor"
    text = " ".join(text.split())  # one line: a tensor inside a mapping prints on several
    return text if len(text) <= 40 else f"{text[:37]}..."


def _frame_count(value) -> bool:
    return isinstance(value, int) and not isinstance(value, bool) and 0 <= value <= MAX_FRAMES


def _weights(value) -> bool:
    """A module's state: names to dense float32 tensors, as every network here saves them (a
    sparse one fails every check on it; integers or bfloat16 would load, cast, as other
    weights)."""
    return isinstance(value, dict) and all(
        isinstance(k, str)
        and isinstance(t, torch.Tensor)
        and t.layout == torch.strided
        and t.dtype == torch.float32
        for k, t in value.items()
    )


def _shapes(weights: dict) -> dict:
    return {name: tuple(tensor.shape) for name, tensor in weights.items()}


def _groups(value) -> bool:
    """A run's config: each group a mapping (its scalars, seed and resume, as they are)."""
    return isinstance(value, dict) and all(
        isinstance(v, dict) for k, v in value.items() if k not in ("seed", "resume")
    )


def _rng_state(value) -> bool:
    """torch's RNG state: the right size, and bytes its generator accepts."""
    if not (
        isinstance(value, torch.Tensor)
        and value.dtype == torch.uint8
        and value.shape == torch.get_rng_state().shape
    ):
        return False
    try:
        torch.Generator().set_state(value)
    except RuntimeError:  # "Invalid mt19937 state"
        return False
    return True


_FIELDS = {
    "env_kwargs": (lambda v: isinstance(v, dict), "a mapping of SnakeConfig fields"),
    "actor": (_weights, "a mapping of names to dense float32 tensors"),
    "critic": (_weights, "a mapping of names to dense float32 tensors"),
    "lagged_actor": (_weights, "a mapping of names to dense float32 tensors"),
    "config": (_groups, "a mapping of config groups, each a mapping"),
    "state": (lambda v: isinstance(v, dict), "a mapping of training states"),
    "recipe": (lambda v: isinstance(v, str), "text"),
    "label": (
        lambda v: isinstance(v, str) and 0 < len(v) <= 100 and v.isprintable(),
        "printable text of 1 to 100 characters (no newline or control character)",
    ),
    "frames": (_frame_count, f"an integer in [0, {MAX_FRAMES}]"),
    "best_score": (
        lambda v: (
            isinstance(v, int | float) and not isinstance(v, bool) and -math.inf <= v < math.inf
        ),
        "a number below inf, not NaN (-inf: no evaluation yet)",
    ),
    "logger": (
        lambda v: isinstance(v, dict) and isinstance(v.get("local", {}), dict),
        "a mapping whose 'local' is a mapping",
    ),
    "rng": (_rng_state, f"torch's RNG state, {tuple(torch.get_rng_state().shape)} valid bytes"),
    "feedback": (
        lambda v: (
            isinstance(v, dict)
            and set(v) <= {"terms", "quadrature"}
            and all(isinstance(x, (int, bool)) for x in v.values())
        ),
        "a mapping of 'terms' and 'quadrature' to integers",
    ),
}
"""What each checkpoint field must be, where it is present (`load_checkpoint` checks them:
a resume or a replay of a field of the wrong type would fail deep inside torch)."""


def load_weights(module, state: dict, path, name: str = "actor") -> None:
    """`module.load_state_dict(state)`, with a one-line error naming the missing, unexpected
    or misshapen tensors of a checkpoint that does not fit."""
    try:
        module.load_state_dict(state)
    except RuntimeError as err:
        details = "; ".join(line.strip() for line in str(err).splitlines()[1:] if line.strip())
        raise ConfigError(
            f"checkpoint {str(path)!r}: its {name} does not fit this version's network "
            f"({details or err})"
        ) from None


LEGACY_LABELS = {"ppo_snake": "PPO", "trpo_snake": "TRPO"}
"""The labels of the recipes whose older checkpoints and ``eval.json`` files carry no label."""


def run_label(record: dict) -> str:
    """The label of the recipe a checkpoint or an ``eval.json`` record came from."""
    if "label" in record:
        return record["label"]
    recipe = record.get("recipe", "policy")
    return LEGACY_LABELS.get(recipe, recipe)


def load_env(path, **overrides) -> SnakeEnv:
    """Rebuild the `SnakeEnv` a checkpoint was trained on (`overrides` change its kwargs)."""
    return SnakeEnv(**{**load_checkpoint(path)["env_kwargs"], **overrides})


def load_policy(path) -> ProbabilisticActor:
    """The deterministic policy of a checkpoint: ``observation`` -> the distribution's mode,
    or for an evolution strategy's checkpoint (``"policy": "joint_feedback"``) its
    `snake_trl.train.models.JointFeedback` policy."""
    ckpt = load_checkpoint(path)
    cfg = SnakeConfig(**ckpt["env_kwargs"])
    if ckpt.get("policy") == "joint_feedback":
        policy = make_feedback_policy(cfg, **ckpt.get("feedback", {}))
        load_weights(policy.module, ckpt["actor"], path)
        return policy.eval()
    shape = feedback_shape(ckpt["actor"])
    feedback = None if shape is None else JointFeedback(cfg, **shape)
    actor, _ = make_models(
        cfg, InteractionType.DETERMINISTIC, noise=actor_noise(ckpt), feedback=feedback
    )
    load_weights(actor, ckpt["actor"], path)
    return actor.eval()


def actor_feedback(cfg, snake: SnakeConfig, checkpoint: dict | None) -> JointFeedback | None:
    """The `JointFeedback` a recipe's actor adds its network to (``model.feedback_init``), or
    None: a resumed run's has the shape its checkpoint holds (its weights come with the
    actor's); a new run's is the evolution strategy's checkpoint, on the same env."""
    if checkpoint is not None:
        shape = feedback_shape(checkpoint["actor"])
        if shape is None:
            return None
        return JointFeedback(snake, **shape).requires_grad_(bool(cfg.model.feedback_trainable))
    path = cfg.model.feedback_init
    if path is None:
        return None
    ckpt = load_checkpoint(path)
    if ckpt.get("policy") != "joint_feedback":
        raise ConfigError(
            f"model.feedback_init={path!r} is not an evolution strategy's checkpoint; accepted: "
            "a last.pt of recipes/es_snake.py"
        )
    if SnakeConfig(**ckpt["env_kwargs"]) != snake:
        raise ConfigError(
            f"model.feedback_init={path!r} was trained on another env; accepted: a checkpoint "
            "of the env this run trains on (its preset and overrides)"
        )
    feedback = JointFeedback(snake, **ckpt.get("feedback", {}))
    load_weights(feedback, ckpt["actor"], path)
    return feedback.requires_grad_(bool(cfg.model.feedback_trainable))


def actor_noise(ckpt: dict) -> str:
    """The exploration a checkpoint's actor was built for: "gsde" (its network has the gSDE
    scale) or "white" (the paper's network, which colored noise also uses)."""
    config = ckpt.get("config") if isinstance(ckpt.get("config"), dict) else {}
    exploration = config.get("exploration")
    noise = exploration.get("noise") if isinstance(exploration, dict) else None
    return "gsde" if noise == "gsde" else "white"


ACTOR_NOISES = {"gsde": "gsde", "white": "white or colored"}
"""The noises each actor `actor_noise` tells apart explores with: gSDE's has a scale network."""


def check_same_actor(checkpoint: dict, cfg) -> None:
    """A resumed run may change white noise for colored (one actor), not either for gSDE."""
    built, asked = actor_noise(checkpoint), cfg.exploration.noise
    if built != ("gsde" if asked == "gsde" else "white"):
        raise ConfigError(
            f"resume={cfg.resume!r} was trained with an actor for {ACTOR_NOISES[built]} noise, "
            f"which does not fit exploration.noise={asked!r}; accepted: {ACTOR_NOISES[built]}"
        )


def _check_same_shapes(saved: dict, now: dict, path: str):
    """The networks of a checkpoint fit only an env with the same observation and action."""
    a, b = SnakeConfig(**saved), SnakeConfig(**now)
    for name in ("num_joints", "action_mode", "include_joint_state"):
        if getattr(a, name) != getattr(b, name):
            raise ConfigError(
                f"resume={path!r} was trained with {name}={getattr(a, name)!r}; "
                f"the env now has {name}={getattr(b, name)!r}"
            )


def load_state(obj, saved: dict) -> None:
    """`obj.load_state_dict(saved)` for a training state (an optimizer, a sampler, a
    multiplier), checked by `check_state`. An optimizer keeps the settings this run built it
    with (its learning rate and every other hyperparameter of its groups): the checkpoint's
    are the parent run's, and a branch may change them (``optim.lr=``); its moments and step
    counts are the checkpoint's."""
    settings = None
    if isinstance(obj, torch.optim.Optimizer):
        settings = [{k: v for k, v in g.items() if k != "params"} for g in obj.param_groups]
    obj.load_state_dict(saved)
    if settings is not None:
        if len(settings) != len(obj.param_groups):
            raise ValueError(f"{len(obj.param_groups)} parameter groups; accepted: {len(settings)}")
        for group, own in zip(obj.param_groups, settings, strict=True):
            group.update(own)
    check_state(obj)


def check_state(obj) -> None:
    """A `ValueError` for a loaded optimizer or minibatch sampler whose contents cannot train:
    load_state_dict takes them as given, and they would fail mid-update (an Adam moment of
    another shape, a learning rate that is text, a permutation of other indices)."""

    def number(value, what):
        if isinstance(value, torch.Tensor) and value.numel() == 1:
            value = value.item()
        if isinstance(value, bool) or not isinstance(value, Real) or not math.isfinite(value):
            raise ValueError(f"{what}={value!r}; accepted: a finite number")
        if value < 0:
            raise ValueError(f"{what}={value!r}; accepted: a finite number >= 0")

    if isinstance(obj, torch.optim.Optimizer):
        for group in obj.param_groups:
            for key in ("lr", "eps", "weight_decay"):
                if key in group:
                    number(group[key], key)
            for param in group["params"]:
                for key, value in obj.state.get(param, {}).items():
                    if key == "step":
                        number(value, "step")
                    elif not (isinstance(value, torch.Tensor) and value.shape == param.shape):
                        shape = getattr(value, "shape", type(value).__name__)
                        raise ValueError(f"{key} of shape {shape}; accepted: {tuple(param.shape)}")
                    elif not torch.isfinite(value).all():
                        raise ValueError(f"{key} holds values that are not finite")
                    elif key.endswith("exp_avg_sq") and (value < 0).any():  # a mean of squares
                        raise ValueError(f"{key} holds negative values; accepted: >= 0")
    elif isinstance(obj, SamplerWithoutReplacement):
        order, size = obj._sample_list, obj.len_storage
        if size < 0:
            raise ValueError(f"len_storage={size}; accepted: >= 0")
        if order is None:
            return
        if not (isinstance(order, torch.Tensor) and order.dtype == torch.long and order.ndim == 1):
            raise ValueError("_sample_list is not a 1-D tensor of indices")
        if len(order) and (
            order.min() < 0 or order.max() >= size or len(order.unique()) < len(order)
        ):
            raise ValueError(f"_sample_list is not a draw of distinct indices in [0, {size})")

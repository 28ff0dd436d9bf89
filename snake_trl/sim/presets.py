"""Environment presets: TOML files in the top-level ``envs/`` folder (installed as
``snake_trl._presets`` by a wheel). A preset holds `SnakeEnv` keyword arguments;
``base = "other"`` starts from another preset and overrides it."""

from __future__ import annotations

import json
import os
import tomllib
from importlib import resources
from pathlib import Path

from snake_trl.sim.config import SnakeConfig

_FIELDS = set(SnakeConfig.__dataclass_fields__)


def _preset_folder():
    source = Path(__file__).resolve().parents[1] / "envs"
    if (source / "paper.toml").is_file():
        return source
    return resources.files("snake_trl._presets")


def preset_names() -> list[str]:
    """The names of the presets shipped in ``envs/``."""
    return sorted(p.name[:-5] for p in _preset_folder().iterdir() if p.name.endswith(".toml"))


def load_preset(name: str, _chain: tuple[str, ...] = ()) -> dict:
    """The `SnakeEnv` keyword arguments of preset `name`, or of the TOML file at path `name`."""
    if name in _chain:
        loop = " -> ".join([*_chain, name])
        raise ValueError(f"preset {_chain[0]!r} has a base that leads back to itself ({loop})")
    if isinstance(name, os.PathLike):
        name = os.fspath(name)
    if not isinstance(name, str):
        where = f"preset {_chain[-1]!r}: base = " if _chain else "preset "
        raise ValueError(f"{where}{name!r} is not a preset name or path")
    path = Path(name)
    if path.suffix == ".toml" and path.is_file():
        try:
            text = path.read_text()
        except UnicodeDecodeError as err:
            raise ValueError(f"preset {name!r} is not text ({err.reason})") from None
    else:
        names = preset_names()
        if name not in names:
            raise ValueError(
                f"preset {name!r} is not known; accepted: {', '.join(names)} "
                "or a path to a .toml file"
            )
        text = _preset_folder().joinpath(f"{name}.toml").read_text()
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ValueError(f"preset {name!r} is not valid TOML ({err})") from None
    base = data.pop("base", None)
    data.pop("description", None)
    unknown = set(data) - _FIELDS
    if unknown:
        raise ValueError(
            f"preset {name!r} has unknown keys {sorted(unknown)}; accepted: "
            f"{', '.join(sorted(_FIELDS))}"
        )
    return {**load_preset(base, (*_chain, name)), **data} if base else data


GAIT_KINDS = ("efficient", "fastest")


def optimized_gait(num_joints: int, kind: str = "efficient") -> dict:
    """The optimized serpenoid for `num_joints`, from ``envs/optimized_serpenoid.json``.

    ``kind="efficient"``: the least cost of transport, ``"fastest"``: the shortest time to
    target, each among the gaits that reached from the most perturbed starts of its choice.
    Returns the gait's ``amplitude``, ``omega`` and ``phase_offset`` (keyword arguments for
    `SnakeEnv`) and its means over those starts. ``recipes/optimize_serpenoid.py`` writes the
    file.
    """
    if kind not in GAIT_KINDS:
        raise ValueError(f"kind={kind!r} is not known; accepted: {', '.join(GAIT_KINDS)}")
    data = _optimized_data()
    counts = optimized_gait_counts(data)
    if num_joints not in counts:
        raise ValueError(
            f"num_joints={num_joints!r} has no optimized gait; accepted: {counts} "
            "(python recipes/optimize_serpenoid.py --joints N adds one)"
        )
    return dict(data[str(num_joints)][kind])


def optimized_gait_counts(data: dict | None = None) -> list[int]:
    """The joint counts ``envs/optimized_serpenoid.json`` holds a gait for."""
    data = _optimized_data() if data is None else data
    return sorted(int(k) for k in data if k.isdigit() and data[k])


def _optimized_data() -> dict:
    return json.loads(_preset_folder().joinpath("optimized_serpenoid.json").read_text())

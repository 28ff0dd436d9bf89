"""`parse_config`: a recipe's config built from its defaults, a saved config, ``config=``
files and ``group.field=value`` arguments, merged with OmegaConf, so that an unknown key or a
value of the wrong type is an error that names it (and where it came from). Text is literal
everywhere: ``${...}`` is those characters, never an OmegaConf interpolation.
"""

from __future__ import annotations

import dataclasses
import json
import re
import sys
import typing

import yaml
from omegaconf import OmegaConf
from omegaconf.errors import OmegaConfBaseException

from snake_trl.errors import ConfigError
from snake_trl.train.help import config_help

HELP_FLAGS = ("-h", "--help")


def parse_config(schema: type, argv: list[str] | None = None, base: dict | None = None):
    """Build `schema` from its defaults, then `base` (a saved config), then the files of any
    ``config=path`` args (YAML or JSON, such as a run's ``config.json``; in order), then the
    other ``key=value`` args.

    Raises `ConfigError` with a one-line message for unknown keys, wrong types or bad values.
    ``-h`` or ``--help`` prints `config_help` and exits 0.
    """
    argv = sys.argv[1:] if argv is None else argv
    if any(a in HELP_FLAGS for a in argv):
        print(config_help(schema, sys.modules[schema.__module__].__doc__))
        raise SystemExit(0)
    bad = [a for a in argv if "=" not in a or a.startswith("-")]
    if bad:
        raise ConfigError(
            f"arguments {bad} are not accepted; accepted: group.key=value, "
            "e.g. collector.total_frames=20000 (--help lists them)"
        )
    keys = [a.split("=", 1)[0] for a in argv if not a.startswith("config=")]
    twice = next((k for k in keys if keys.count(k) > 1), None)
    if twice:  # the last would win and the others be dropped unsaid (Hydra refuses it too)
        given = " ".join(a for a in argv if a.startswith(f"{twice}="))
        raise ConfigError(f"{twice} is given {keys.count(twice)} times ({given}); accepted: once")
    config_files = [a.split("=", 1)[1] for a in argv if a.startswith("config=")]
    files = [read_config_file(path) for path in config_files]
    argv = [a for a in argv if not a.startswith("config=")]
    args = []
    named = ["the checkpoint's saved config", *(f"config={f}" for f in config_files), *argv]
    try:
        for arg in argv:
            try:
                args.append(_override(schema, arg))
            except yaml.YAMLError as err:  # a value that is not YAML: seed=[1
                reason = str(err).splitlines()[0]
                raise ConfigError(f"{arg}: the value is not YAML ({reason})") from None
        saved = OmegaConf.create(_literal(base or {}))
        for name, tree in zip(named, [saved, *files, *args], strict=True):
            missing = sorted(OmegaConf.missing_keys(tree))
            if missing:  # merged, OmegaConf's missing-value marker would keep the default
                source = "" if name in argv else f"{name}: "
                raise ConfigError(
                    f"{source}{missing[0]}='???' is not accepted (it marks a missing value); "
                    "accepted: a value (--help lists them)"
                )
        merged = OmegaConf.merge(OmegaConf.structured(schema), saved, *files, *args)
        try:
            return OmegaConf.to_object(merged)
        except ConfigError as err:  # a range check: say where the value came from
            raise ConfigError(str(err) + _source(str(err), named, [saved, *files, *args])) from None
    except OmegaConfBaseException as err:
        culprit = _culprit(schema, named[1:], [*files, *args], OmegaConfBaseException)
        where = f" in {culprit}" if culprit.startswith("config=") else f" (from {culprit})"
        raise ConfigError(str(err).splitlines()[0] + _where(err) + where) from None
    except TypeError:  # OmegaConf's merge of a list into a mapping (or back)
        culprit = _culprit(schema, named[1:], [*files, *args], TypeError)
        raise ConfigError(
            f"{culprit}: a value of the wrong shape (a list where a mapping belongs, or "
            "back); accepted: the shape --help shows"
        ) from None


def _source(message: str, names: list[str], trees: list) -> str:
    """`` (from <name>)`` for the last of `trees` that sets the key a range check's `message`
    names (``group.key=value ...``), where that is not the command line; else ``""``."""
    key = message.split("=", 1)[0]
    for name, tree in reversed(list(zip(names, trees, strict=True))):
        if " " not in key and OmegaConf.select(tree, key, default=None) is not None:
            return "" if name.startswith(f"{key}=") else f" (from {name})"
    return ""


def _culprit(schema: type, names: list[str], trees: list, error: type) -> str:
    """The name of the first of `trees` that alone fails to merge into `schema` (or to build
    it) with `error`; else the saved config's, the one tree not among them."""
    for name, tree in zip(names, trees, strict=False):
        try:
            OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(schema), tree))
        except error:
            return name
        except (TypeError, OmegaConfBaseException, ConfigError):
            pass
    return "the config the checkpoint was trained with"


def _override(schema: type, arg: str):
    """One ``key=value`` argument as a config tree. A value for a text field (a path, a name)
    is taken literally: ``logger.run_dir=runs/a #1`` is that whole path, never YAML with a
    comment, and ``${x}`` is those characters, not an interpolation (in every field, an env
    override's too); ``null`` is None where the field admits it, and an empty value is refused.
    A switch takes ``true`` or ``false`` only. Other values are parsed as YAML."""
    key, value = arg.split("=", 1)
    if value == "":
        raise ConfigError(f"{key}='' is not accepted; accepted: a value (null where None is)")
    cls, hint = schema, None
    for part in key.split("."):
        fields = (
            {f.name: f for f in dataclasses.fields(cls)} if dataclasses.is_dataclass(cls) else {}
        )
        if part not in fields:
            if "${" in value and fields == {} and hint is not None:  # under a mapping field
                return _tree(key, _escape(value))
            _check_plain(value, f"{key}=")
            return OmegaConf.from_dotlist([arg])  # not a field: OmegaConf names the key
        hint = typing.get_type_hints(cls)[part]
        cls = hint
    if hint is bool and value.lower() not in ("true", "false"):
        raise ConfigError(f"{key}={value!r} is not accepted; accepted: true or false")
    if hint not in (str, str | None):
        if "${" in value:  # literal, as in a config= file: no value is looked up elsewhere
            raise ConfigError(
                f"{key}={value!r} is not accepted: the command line is literal (no OmegaConf "
                "interpolation); accepted: the value itself"
            )
        _check_plain(value, f"{key}=")
        return OmegaConf.from_dotlist([arg])
    literal = None if value == "null" and hint is not str else value
    if literal is not None:  # taken literally, never as an OmegaConf interpolation
        literal = _escape(literal)
    return _tree(key, literal)


def _tree(key: str, value):
    """``a.b=value`` as the config tree ``{a: {b: value}}``."""
    tree = value
    for part in reversed(key.split(".")):
        tree = {part: tree}
    return OmegaConf.create(tree)


def read_config_file(path: str, shape: str = "group: {field: value}"):
    """A ``config=path`` file as an OmegaConf tree, with a one-line error if it is missing or
    is not a YAML or JSON mapping. Its text is literal, as on the command line: ``${...}`` is
    those characters, never an OmegaConf interpolation (so a file cannot place a run by
    ``${oc.env:HOME}``, and what it says is what the run records)."""
    from pathlib import Path

    if not Path(path).is_file():
        raise ConfigError(f"config={path!r} does not exist or is not a file")
    try:
        tree = OmegaConf.load(path)
    except Exception as err:  # yaml raises its own types for a malformed file
        reason = str(err).splitlines()[0]
        raise ConfigError(f"config={path!r} is not readable as YAML or JSON ({reason})") from None
    if not OmegaConf.is_dict(tree):
        raise ConfigError(f"config={path!r} is not a mapping; accepted: {shape}")
    text = Path(path).read_text()  # it parsed, so it is text
    _check_plain(text, f"config={path!r}: ")
    if not len(tree) and yaml.safe_load(text) is None:  # not even {}
        raise ConfigError(
            f"config={path!r} is empty (no settings; a torn write?); accepted: {shape}, or {{}}"
        )
    return OmegaConf.create(_literal(OmegaConf.to_container(tree, resolve=False)))


_PLAIN = {
    "tag:yaml.org,2002:int": r"[-+]?(0|[1-9][0-9]*)",
    "tag:yaml.org,2002:float": r"[-+]?([0-9]+(\.[0-9]*)?|\.[0-9]+)([eE][-+]?[0-9]+)?"
    r"|[-+]?\.(inf|Inf|INF)|\.(nan|NaN|NAN)",
    "tag:yaml.org,2002:bool": r"true|True|TRUE|false|False|FALSE",
}
"""The spellings of a number and a switch that mean the same in YAML 1.1 (which the config's
parser speaks) and in YAML 1.2, JSON and Python."""


def _check_plain(text: str, where: str) -> None:
    """A `ConfigError` for an unquoted value of YAML `text` that YAML 1.1 reads as a number or a
    switch in another spelling than `_PLAIN`'s: ``010`` is octal 8, ``1:00`` is 60 (base 60),
    ``1_0`` is 10 and ``yes``, ``on`` and ``off`` are switches, where a reader sees 10, a time
    or a word."""
    try:
        nodes = [yaml.compose(text, Loader=yaml.SafeLoader)]
    except yaml.YAMLError:  # not YAML at all: its parser says so where it is read
        return
    while nodes:
        node = nodes.pop(0)
        if isinstance(node, yaml.ScalarNode):
            plain = _PLAIN.get(node.tag)
            if node.style is None and plain and not re.fullmatch(plain, node.value):
                read = yaml.safe_load(node.value)
                raise ConfigError(
                    f"{where}{node.value!r} is not accepted: YAML 1.1 reads it as {read!r}; "
                    "accepted: a decimal number, true or false, or quoted text"
                )
        elif isinstance(node, yaml.SequenceNode):
            nodes += node.value
        elif isinstance(node, yaml.MappingNode):
            nodes += [item for pair in node.value for item in pair]


def _where(err) -> str:
    key = getattr(err, "full_key", None)
    return f" (key: {key})" if key else ""


def to_dict(config) -> dict:
    """A config as plain data, its text as it is (``${x}`` in a path is no interpolation)."""
    return json.loads(json.dumps(dataclasses.asdict(config)))


def _literal(tree):
    """A saved config's text escaped for OmegaConf, so it merges back as the same text."""
    if isinstance(tree, dict):
        return {k: _literal(v) for k, v in tree.items()}
    if isinstance(tree, list):
        return [_literal(v) for v in tree]
    return _escape(tree) if isinstance(tree, str) else tree


def _escape(text: str) -> str:
    """`text` as OmegaConf reads it back: each ``${`` escaped, and the backslashes before it
    doubled, so that ``a\\${x}`` stays a backslash and ``${x}``."""
    return re.sub(r"(\\*)\$\{", lambda m: m[1] * 2 + "\\${", text)

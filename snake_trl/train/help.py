"""``--help`` for the recipes' configs: every field of a config dataclass, by group, with its
default and its attribute docstring."""

from __future__ import annotations

import ast
import dataclasses
import inspect
import textwrap


def field_docs(cls: type) -> dict[str, str]:
    """The attribute docstrings (the string literal under each field) of a dataclass and its
    bases."""
    docs = {}
    for klass in reversed(cls.__mro__):
        if not dataclasses.is_dataclass(klass):
            continue
        try:
            tree = ast.parse(textwrap.dedent(inspect.getsource(klass)))
        except (OSError, TypeError):
            continue
        body = tree.body[0].body
        for node, after in zip(body, body[1:], strict=False):
            if (
                isinstance(node, ast.AnnAssign)
                and isinstance(node.target, ast.Name)
                and isinstance(after, ast.Expr)
                and isinstance(after.value, ast.Constant)
                and isinstance(after.value.value, str)
            ):
                docs[node.target.id] = " ".join(after.value.value.split())
    return docs


def config_help(schema: type, doc: str | None = None) -> str:
    """Every field of a recipe config, by group, with its default and docstring."""
    lines = [doc.strip(), ""] if doc else []
    lines += [
        "Arguments: group.field=value (for example collector.total_frames=20000), and",
        "config=path: a YAML or JSON file of the same fields (a run's config.json re-runs its",
        "settings), under the group.field=value arguments.",
        "",
    ]
    defaults = schema()
    docs = field_docs(schema)
    top, groups = [], []
    for f in dataclasses.fields(schema):
        value = getattr(defaults, f.name)
        (groups if dataclasses.is_dataclass(value) else top).append((f.name, value))
    for name, value in top:
        lines.append(f"  {name}={value!r}\n      {docs.get(name, '')}")
    for group, value in groups:
        lines.append(f"\n{group}:")
        group_docs = field_docs(type(value))
        for f in dataclasses.fields(value):
            lines.append(
                f"  {group}.{f.name}={getattr(value, f.name)!r}\n      {group_docs.get(f.name, '')}"
            )
    return "\n".join(lines)

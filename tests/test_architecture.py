"""The package's layers import one way: infra <- sim <- train <- studies (the top-level
modules, the public API and the command, may import any of them)."""

import ast
from pathlib import Path

import pytest
from conftest import ROOT

PACKAGE = ROOT / "snake_trl"
ALLOWED = {
    "infra": {"infra"},
    "sim": {"sim"},
    "train": {"infra", "sim", "train"},
    "studies": {"infra", "sim", "train", "studies"},
}
MAX_MODULE_LINES, MAX_RECIPE_LINES = 400, 200


def imported_layers(path: Path) -> dict[str, int]:
    """Every ``snake_trl`` import in `path` (module level or inside a function): the layer it
    reaches (``""`` for the top-level package) and the line of the first one."""
    layers = {}
    for node in ast.walk(ast.parse(path.read_text())):
        names = []
        if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module]
        elif isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        for name in names:
            parts = name.split(".")
            if parts[0] == "snake_trl":
                layers.setdefault(parts[1] if len(parts) > 1 else "", node.lineno)
    return layers


@pytest.mark.parametrize("layer", sorted(ALLOWED))
def test_each_layer_imports_only_the_layers_below_it(layer):
    wrong = [
        f"{path.relative_to(ROOT)}:{line} imports snake_trl.{reached or '(top level)'}"
        for path in sorted((PACKAGE / layer).glob("*.py"))
        for reached, line in imported_layers(path).items()
        if reached not in ALLOWED[layer]
    ]
    assert not wrong, wrong


def test_the_check_sees_an_upward_import(tmp_path):
    module = tmp_path / "bad.py"
    module.write_text("def f():\n    from snake_trl.studies.report import render\n")
    assert imported_layers(module) == {"studies": 2}


def test_every_module_and_recipe_stays_small():
    long = [
        f"{path.relative_to(ROOT)}: {n} lines"
        for folder, limit in ((PACKAGE, MAX_MODULE_LINES), (ROOT / "recipes", MAX_RECIPE_LINES))
        for path in sorted(folder.rglob("*.py"))
        if (n := len(path.read_text().splitlines())) > limit
    ]
    assert not long, long


def test_every_layer_is_a_package_the_wheel_carries():
    import tomllib

    packages = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"][
        "packages"
    ]
    folders = {f"snake_trl.{p.parent.name}" for p in PACKAGE.glob("*/__init__.py")}
    assert folders == {f"snake_trl.{layer}" for layer in ALLOWED}
    assert folders <= set(packages), sorted(folders - set(packages))

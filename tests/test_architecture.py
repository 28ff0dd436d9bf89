"""The package's layers import one way: infra <- sim <- train <- studies (the top-level
modules, the public API and the command, may import any of them), and no module imports
itself round a circle, at module level or inside a function."""

import ast
import graphlib
from pathlib import Path

import pytest
from conftest import ROOT

PACKAGE = ROOT / "snake_trl"
ERRORS, QUIET = "errors", "quiet"
"""`snake_trl.errors`, the one home of the error classes, and `snake_trl.quiet`, of the stop
signals (`STOP_SIGNALS`): each imports nothing of the package, and every layer may import it."""
ALLOWED = {
    "infra": {ERRORS, QUIET, "infra"},
    "sim": {ERRORS, QUIET, "sim"},
    "train": {ERRORS, QUIET, "infra", "sim", "train"},
    "studies": {ERRORS, QUIET, "infra", "sim", "train", "studies"},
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


def test_the_error_classes_have_one_home_that_imports_nothing():
    assert module_imports(PACKAGE)["snake_trl.errors"] == set()
    assert module_imports(PACKAGE)["snake_trl.quiet"] == set()  # the package's first import
    defined = {
        f"{path.relative_to(ROOT)}: {node.name}"
        for path in PACKAGE.rglob("*.py")
        for node in ast.walk(ast.parse(path.read_text()))
        if isinstance(node, ast.ClassDef)
        and node.name.endswith(("Error", "Held", "Finished"))
        and path.name != "errors.py"
    }
    assert not defined, defined


def test_the_check_sees_an_upward_import(tmp_path):
    module = tmp_path / "bad.py"
    module.write_text("def f():\n    from snake_trl.studies.report import render\n")
    assert imported_layers(module) == {"studies": 2}


def module_imports(package: Path) -> dict[str, set[str]]:
    """Each module of `package` (dotted name) and the package modules it imports anywhere in
    its text (``from a.b import c`` reaches ``a.b.c`` where that is a module, else ``a.b``)."""
    root = package.parent
    names = {}
    for path in package.rglob("*.py"):
        parts = path.relative_to(root).with_suffix("").parts
        names[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path

    def module(name: str) -> str:
        while name not in names:
            name = name.rpartition(".")[0]
        return name

    graph = {}
    for name, path in names.items():
        reached = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
                if node.module.split(".")[0] == package.name:
                    reached |= {module(f"{node.module}.{a.name}") for a in node.names}
            elif isinstance(node, ast.Import):
                reached |= {
                    module(a.name) for a in node.names if a.name.split(".")[0] == package.name
                }
        graph[name] = reached - {name}
    return graph


def test_no_module_imports_round_a_circle():
    try:
        graphlib.TopologicalSorter(module_imports(PACKAGE)).prepare()
    except graphlib.CycleError as err:
        raise AssertionError(f"an import circle: {' -> '.join(err.args[1])}") from None


def test_the_circle_check_sees_an_import_inside_a_function(tmp_path):
    package = tmp_path / "pkg"
    package.mkdir()
    (package / "__init__.py").write_text("")
    (package / "a.py").write_text("from pkg.b import g\n")
    (package / "b.py").write_text("def g():\n    from pkg import a\n")
    graph = module_imports(package)
    assert graph == {"pkg": set(), "pkg.a": {"pkg.b"}, "pkg.b": {"pkg.a"}}
    try:
        graphlib.TopologicalSorter(graph).prepare()
    except graphlib.CycleError:
        pass
    else:
        raise AssertionError("the circle a -> b -> a went unseen")


def test_every_module_and_recipe_stays_small():
    long = [
        f"{path.relative_to(ROOT)}: {n} lines"
        for folder, limit in (
            (PACKAGE, MAX_MODULE_LINES),
            (ROOT / "recipes", MAX_RECIPE_LINES),
            (ROOT / "experiments", MAX_RECIPE_LINES),
        )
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

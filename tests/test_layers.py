"""The package's layers: imports point one way (``python -m pytest tests/test_layers.py`` checks it).

Sub-packages, lowest first: ``core`` (leaves) <- ``config`` (the params schema) <- ``sim`` (the simulator);
the ML side (``reward``, ``features``) sees only ``core``; ``capture`` records images in the simulator (and mines
with the reward model); ``rl`` composes them; ``reporting`` reads JSON only; ``grid`` is the scale-out.
Read from the source by AST (nothing is executed).
"""

from __future__ import annotations

import ast
import re

import pytest

from conftest import ROOT
from import_graph import closure, cycles, direct_imports

PACKAGE = sorted((ROOT / "pepperlift").rglob("*.py"))
STAGES = sorted((ROOT / "stages").glob("*.py"))
SUBPACKAGES = sorted(p.name for p in (ROOT / "pepperlift").iterdir() if (p / "__init__.py").is_file())
#: What each sub-package may import of the package (directly). A new sub-package needs a row here.
ALLOWED = {
    "core": {"core"},
    "config": {"core", "config"},
    "sim": {"core", "config", "sim"},
    "reward": {"core", "reward"},
    "features": {"core", "features"},
    "capture": {"core", "config", "sim", "reward", "capture"},
    "rl": {"core", "config", "sim", "reward", "features", "rl"},
    "reporting": {"core", "reporting"},
    "grid": {"core", "config", "rl", "grid"},
}
#: Stage plumbing shared by the stage scripts (not a stage itself).
PLUMBING = {"stages/common.py"}
#: The pipeline's stages never load these (tools for probes and tests).
PROBE_ONLY = {"pepperlift/rl/probing.py"}
MAX_LINES = 400


def _names(paths) -> set[str]:
    return {str(path.relative_to(ROOT)) for path in paths}


def _subpackage(path) -> str | None:
    parts = path.relative_to(ROOT).parts
    return parts[1] if parts[0] == "pepperlift" and len(parts) > 2 else None


def test_every_module_is_in_a_subpackage_with_a_row():
    assert sorted(ALLOWED) == SUBPACKAGES
    assert [p.name for p in (ROOT / "pepperlift").glob("*.py")] == ["__init__.py"]


def test_no_import_circle():
    assert cycles(PACKAGE + STAGES) == []


@pytest.mark.parametrize("package", sorted(ALLOWED))
def test_a_subpackage_imports_only_the_layers_below_it(package):
    for path in sorted((ROOT / "pepperlift" / package).rglob("*.py")):
        reached = {_subpackage(target) for target in direct_imports(path)} - {None}
        assert reached <= ALLOWED[package], f"{path.relative_to(ROOT)} imports {sorted(reached - ALLOWED[package])}"


@pytest.mark.parametrize("module", ["joints", "io", "dataset", "numerics", "stats", "sheets", "timing"])
def test_leaf_modules_import_nothing_of_the_package(module):
    assert _names(direct_imports(ROOT / "pepperlift" / "core" / f"{module}.py")) == set()


def test_config_is_schema_only():
    reached = set().union(*(closure(p) for p in (ROOT / "pepperlift" / "config").glob("*.py")))
    assert {name for name in _names(reached) if not name.startswith("pepperlift/config/")} == {"pepperlift/core/joints.py"}


@pytest.mark.parametrize("package", ["reward", "features"])
def test_the_ml_side_never_reaches_the_simulator(package):
    for path in (ROOT / "pepperlift" / package).glob("*.py"):
        reached = {_subpackage(target) for target in closure(path)}
        assert reached & {"sim", "capture", "rl"} == set(), path


def test_every_init_is_a_docstring_only():
    """The import graph leaves ``__init__.py`` out (DVC deps, layers): that is sound only while they run nothing."""
    for path in (ROOT / "pepperlift").rglob("__init__.py"):
        body = ast.parse(path.read_text()).body
        assert len(body) == 1 and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant), path


def test_library_never_imports_a_stage():
    for path in PACKAGE:
        assert not any(p.parent.name == "stages" for p in direct_imports(path)), path


def test_no_stage_imports_another_stage():
    for path in STAGES:
        others = _names(p for p in direct_imports(path) if p.parent.name == "stages") - PLUMBING
        assert others == set(), f"{path.name} imports {sorted(others)}"


def test_no_stage_loads_probe_only_code():
    for path in STAGES:
        assert _names(closure(path)) & PROBE_ONLY == set(), path.name


def test_no_module_is_longer_than_the_limit():
    long = {name: n for name in _names(PACKAGE + STAGES) if (n := len((ROOT / name).read_text().splitlines())) > MAX_LINES}
    assert long == {}, f"split these by responsibility (over {MAX_LINES} lines)"


def test_no_sys_path_edit_outside_the_tests():
    """Scripts import the installed package and their folder's helper; nothing edits the import path."""
    edits = re.compile(r"sys\.path\.(insert|append|extend)|sys\.path\s*[+]?=")
    found = [str(path.relative_to(ROOT)) for folder in ("pepperlift", "stages", "benchmarks", "probes")
             for path in (ROOT / folder).rglob("*.py") if edits.search(path.read_text())]
    assert found == []

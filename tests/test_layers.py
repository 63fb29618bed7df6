"""The package's layers: imports point one way (``python -m pytest tests/test_layers.py`` checks it).

leaves (joints, io, dataset) <- config <- sim <- robot/task <- scene <- env <- representations/policy,
and the ML side (classifier, reward, pca, encoders) never reaches the simulator.
"""

from __future__ import annotations

import pytest

from conftest import ROOT
from import_graph import closure, cycles, direct_imports

PACKAGE = sorted((ROOT / "pepperlift").glob("*.py"))
STAGES = sorted((ROOT / "stages").glob("*.py"))
SIMULATOR = {"pepperlift/sim.py", "pepperlift/robot.py", "pepperlift/task.py", "pepperlift/scene.py",
             "pepperlift/capture.py", "pepperlift/demo.py", "pepperlift/meshes.py"}
#: Stage plumbing shared by the stage scripts (not a stage itself).
PLUMBING = {"stages/common.py"}


def _names(paths) -> set[str]:
    return {str(path.relative_to(ROOT)) for path in paths}


def test_no_import_circle():
    assert cycles(PACKAGE + STAGES) == []


@pytest.mark.parametrize("module", ["joints", "io", "dataset", "numerics", "stats"])
def test_leaf_modules_import_nothing_of_the_package(module):
    assert _names(direct_imports(ROOT / "pepperlift" / f"{module}.py")) == set()


def test_config_is_schema_only():
    assert _names(closure(ROOT / "pepperlift" / "config.py")) == {"pepperlift/config.py", "pepperlift/joints.py"}


@pytest.mark.parametrize("module", ["classifier", "reward", "pca", "encoders", "dataset"])
def test_the_ml_side_never_imports_the_simulator(module):
    assert _names(closure(ROOT / "pepperlift" / f"{module}.py")) & SIMULATOR == set()


def test_library_never_imports_a_stage():
    for path in PACKAGE:
        assert not any(p.parent.name == "stages" for p in direct_imports(path)), path


def test_no_stage_imports_another_stage():
    for path in STAGES:
        others = _names(p for p in direct_imports(path) if p.parent.name == "stages") - PLUMBING
        assert others == set(), f"{path.name} imports {sorted(others)}"

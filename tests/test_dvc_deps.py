"""DVC deps match the code: every file a stage's script imports (directly or not, read by AST) is a dep.

A stage whose deps miss a module it imports would not re-run when that module changes: DVC's cache
would be silently wrong. The check reads ``dvc.yaml``, ``ablation/dvc.yaml`` and ``spread/dvc.yaml`` as they are written.
"""

from __future__ import annotations

import re

import pytest
import yaml

from conftest import ROOT
from import_graph import closure

PIPELINES = ("dvc.yaml", "ablation/dvc.yaml", "spread/dvc.yaml")
#: Files a stage imports but deliberately does not depend on, with the reason. Empty: none today.
ALLOWED_MISSING: dict[str, str] = {}


def stages(pipeline: str) -> dict[str, dict]:
    return yaml.safe_load((ROOT / pipeline).read_text())["stages"]


def script(stage: dict) -> str:
    match = re.match(r"python (stages/\w+\.py)\b", stage["cmd"])
    assert match, f"cmd {stage['cmd']!r} does not run a stage script"
    return match.group(1)


def missing_deps(stage: dict) -> list[str]:
    """Repository files imported by the stage's script that neither a dep nor a folder dep covers."""
    deps = [str(dep).rstrip("/") for dep in stage.get("deps", [])]
    needed = sorted(str(path.relative_to(ROOT)) for path in closure(ROOT / script(stage)))
    return [name for name in needed if name not in ALLOWED_MISSING
            and not any(name == dep or name.startswith(dep + "/") for dep in deps)]


@pytest.mark.parametrize("pipeline, name", [(p, n) for p in PIPELINES for n in stages(p)])
def test_every_imported_file_is_a_dep_of_the_stage(pipeline, name):
    assert missing_deps(stages(pipeline)[name]) == [], (
        f"{pipeline}: stage {name} imports these files but does not list them in deps")


def test_a_missing_dep_is_found():
    """The check fails on a planted gap: train_policy without pepperlift/sim/task.py (imported via the scene)."""
    stage = stages("dvc.yaml")["train_policy"]
    assert missing_deps(stage) == []
    planted = {**stage, "deps": [dep for dep in stage["deps"] if dep != "pepperlift/sim/task.py"]}
    assert missing_deps(planted) == ["pepperlift/sim/task.py"]


def test_deps_name_only_files_that_exist():
    """A stale dep (a renamed module) would make DVC fail or track nothing; templated paths are skipped."""
    for pipeline in PIPELINES:
        for name, stage in stages(pipeline).items():
            for dep in stage.get("deps", []):
                if dep.startswith(("stages/", "pepperlift/")) and "${" not in dep:
                    assert (ROOT / dep).exists(), f"{pipeline}: stage {name}: dep {dep} does not exist"


def extra_deps(stage: dict) -> list[str]:
    """Code deps (``.py`` files of the repository) that the stage's script does not import, directly or not."""
    needed = {str(path.relative_to(ROOT)) for path in closure(ROOT / script(stage))}
    return [dep for dep in stage.get("deps", []) if str(dep).endswith(".py") and dep not in needed]


@pytest.mark.parametrize("pipeline, name", [(p, n) for p in PIPELINES for n in stages(p)])
def test_no_stage_depends_on_code_it_does_not_import(pipeline, name):
    """The other half of "deps are the imports": a stale code dep re-runs a stage (hours, for a policy cell)
    when a module it never loads changes."""
    assert extra_deps(stages(pipeline)[name]) == [], (
        f"{pipeline}: stage {name} lists code deps it does not import")


def test_an_extra_dep_is_found():
    stage = stages("dvc.yaml")["report"]
    assert extra_deps({**stage, "deps": [*stage["deps"], "pepperlift/grid/cli.py"]}) == ["pepperlift/grid/cli.py"]


@pytest.mark.parametrize("pipeline", PIPELINES)
def test_no_stage_lists_a_dep_twice(pipeline):
    for name, stage in stages(pipeline).items():
        deps = [str(dep) for dep in stage.get("deps", [])]
        assert len(deps) == len(set(deps)), f"{pipeline}: stage {name} lists {sorted({d for d in deps if deps.count(d) > 1})} twice"

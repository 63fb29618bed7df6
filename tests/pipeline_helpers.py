"""Helpers of the smoke pipeline checks (tests/test_pipeline.py, tests/test_pipeline_faults.py): DVC and
stage commands in a reproduced copy, what they ran, and params edits."""

from __future__ import annotations

import hashlib
import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import yaml

from conftest import smoke_copy

BIN = Path(sys.executable).parent
ENV = {**os.environ, "PATH": f"{BIN}{os.pathsep}{os.environ['PATH']}", "PYTHONUNBUFFERED": "1"}
CELL = "ddpg-rewards15-s0"
CELL_ARGS = ["--algo", "ddpg", "--representation", "rewards15", "--seed", "0"]


def run(repo: Path, *args: str, timeout: int = 3600, check: bool = True) -> subprocess.CompletedProcess:
    result = subprocess.run(list(args), cwd=repo, env=ENV, stdin=subprocess.DEVNULL, capture_output=True,
                            text=True, timeout=timeout)
    if check and result.returncode != 0:
        raise AssertionError(f"{' '.join(args)} failed ({result.returncode}):\n{result.stdout[-3000:]}\n"
                             f"{result.stderr[-3000:]}")
    return result


def dvc(repo: Path, *args: str, **kwargs) -> subprocess.CompletedProcess:
    return run(repo, str(BIN / "dvc"), *args, **kwargs)


def ran(result: subprocess.CompletedProcess | str) -> set[str]:
    """Stages that `dvc repro` (its result, or its output) actually ran (not skipped, not restored from the
    run cache)."""
    output = result if isinstance(result, str) else result.stdout
    return set(re.findall(r"^Running stage '([^']+)'", output, re.MULTILINE))


def ran_or_restored(result: subprocess.CompletedProcess) -> set[str]:
    """Stages that ran, or whose locked outputs DVC checked out of its cache instead of running them."""
    return ran(result) | set(re.findall(r"^Stage '([^']+)' is cached - skipping run", result.stdout, re.MULTILINE))


def stage_names(repo: Path) -> set[str]:
    return set(dvc(repo, "stage", "list", "--name-only").stdout.split())


def tree_hashes(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def files(root: Path) -> dict[str, str]:
    """sha256 of every file the pipeline writes (data, models, metrics, reports)."""
    return {f"{name}/{path}": digest for name in ("data", "models", "metrics", "reports")
            for path, digest in tree_hashes(root / name).items()}


def snapshot(repo: Path) -> dict[str, str]:
    """``files`` and the lock: everything a failed stage must leave as it was."""
    return files(repo) | {"dvc.lock": hashlib.sha256((repo / "dvc.lock").read_bytes()).hexdigest()}


def run_cache_entries(repo: Path) -> int:
    runs = repo / ".dvc" / "cache" / "runs"
    return sum(1 for p in runs.rglob("*") if p.is_file()) if runs.exists() else 0


def edit_params(repo: Path, path: str, value) -> None:
    data = yaml.safe_load((repo / "params.yaml").read_text())
    *parents, leaf = path.split(".")
    node = data
    for part in parents:
        node = node[part]
    if value is KeyError:
        del node[leaf]
    else:
        node[leaf] = value
    (repo / "params.yaml").write_text(yaml.safe_dump(data, sort_keys=False))


def up_to_date(root: Path) -> bool:
    return "up to date" in dvc(root, "status", "dvc.yaml").stdout


def reproduced_smoke_copy(tmp_path_factory, root: Path) -> tuple[Path, str]:
    """``smoke_copy`` at ``root`` with the smoke pipeline reproduced (its outputs, lock and DVC cache), and
    the output of the `dvc repro` that built it. One `dvc repro` serves the whole test session: the first
    fixture to ask runs it in a folder shared by all pytest-xdist workers, under a file lock; each module's
    read-only checks (``repo``) and each check that changes something (``own_repo``) then work on their own
    copy, so no check sees another's edits."""
    from filelock import FileLock

    base = tmp_path_factory.getbasetemp()
    shared = base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base  # the workers' common folder
    built, output = shared / "smoke-reproduced", shared / "smoke-reproduced.out"
    with FileLock(str(shared / "smoke-reproduced.lock")):
        if not output.exists():
            shutil.rmtree(built, ignore_errors=True)  # a build interrupted in an earlier module
            result = dvc(smoke_copy(built), "repro", check=False)
            output.write_text(json.dumps({"returncode": result.returncode, "stdout": result.stdout,
                                          "stderr": result.stderr}))  # a failed build fails every module, once
    record = json.loads(output.read_text())
    if record["returncode"] != 0:
        raise AssertionError(f"smoke `dvc repro` failed ({record['returncode']}):\n{record['stdout'][-3000:]}\n"
                             f"{record['stderr'][-3000:]}")
    # DVC's state database (.dvc/tmp) keys file hashes by inode: the copy starts without it.
    shutil.copytree(built, root, symlinks=True,
                    ignore=lambda folder, names: ["tmp"] if Path(folder) == built / ".dvc" else [])
    return root, record["stdout"]

"""The smoke pipeline through a local Ray cluster (`python -m pepperlift.grid run`) records what a
sequential `dvc repro` of the same commit records. Heavy (two smoke pipelines): `make test-scaleout`,
which CI runs after `make test`; `make test` leaves it out (marker ``scaleout``)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from conftest import smoke_copy
from pepperlift.core.host import TIMING_DIR

pytestmark = pytest.mark.scaleout

BIN = Path(sys.executable).parent
ENV = {**os.environ, "PATH": f"{BIN}{os.pathsep}{os.environ['PATH']}", "PYTHONUNBUFFERED": "1"}
#: Outputs that differ between two runs of the same commit, and why (everything else must match bit for bit).
NOT_BIT_REPRODUCIBLE = {str(TIMING_DIR): "wall-clock seconds and the host they were measured on"}


def sh(root: Path, *args: str, timeout: int = 3600) -> subprocess.CompletedProcess:
    result = subprocess.run(list(args), cwd=root, env=ENV, capture_output=True, text=True, timeout=timeout,
                            stdin=subprocess.DEVNULL)
    assert result.returncode == 0, (f"{args} exited {result.returncode}:\n{result.stdout[-3000:]}\n"
                                    f"{result.stderr[-3000:]}")
    return result


def reproducible(path: str) -> bool:
    return not any(path == prefix or path.startswith(prefix + "/") for prefix in NOT_BIT_REPRODUCIBLE)


def lock_hashes(root: Path) -> dict[str, dict[str, str]]:
    """stage -> path -> md5 of every dep and out in dvc.lock that is bit-reproducible, with params and cmd."""
    stages = yaml.safe_load((root / "dvc.lock").read_text())["stages"]
    return {name: {"cmd": entry["cmd"], "params": json.dumps(entry.get("params", {}), sort_keys=True),
                   **{item["path"]: item.get("md5") for kind in ("deps", "outs") for item in entry.get(kind, [])
                      if reproducible(item["path"])}}
            for name, entry in stages.items()}


def test_the_smoke_grid_through_ray_records_what_a_sequential_repro_records(tmp_path):
    sequential, distributed = smoke_copy(tmp_path / "sequential"), smoke_copy(tmp_path / "grid")
    start = time.perf_counter()
    sh(sequential, str(BIN / "dvc"), "repro")
    print(f"\nsequential smoke `dvc repro`: {time.perf_counter() - start:.0f} s", file=sys.stderr)
    record = tmp_path / "grid.json"
    start = time.perf_counter()
    sh(distributed, sys.executable, "-m", "pepperlift.grid", "run", "--record", str(record))
    print(f"smoke `python -m pepperlift.grid run` (local Ray, {os.cpu_count()} CPUs): "
          f"{time.perf_counter() - start:.0f} s", file=sys.stderr)
    outcome = json.loads(record.read_text())
    assert set(outcome["state"].values()) == {"ran"} and not outcome["errors"]
    assert "up to date" in sh(distributed, str(BIN / "dvc"), "status", "dvc.yaml").stdout
    assert "Running stage" not in sh(distributed, str(BIN / "dvc"), "repro").stdout
    assert lock_hashes(distributed) == lock_hashes(sequential)  # models, archives and metrics bit for bit
    # the per-cell overhead of the distributed path: all but the stage's own `dvc repro`
    for name, stage in sorted(outcome["runs"].items()):
        s = stage["seconds"]
        print(f"{name}: repro {s['repro']:.1f} s, workspace {s['workspace']:.1f}, pull {s['pull']:.1f}, "
              f"push {s['push']:.1f}, integrate {s['integrate']:.1f}", file=sys.stderr)

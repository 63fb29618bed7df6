"""Where a smoke `dvc repro` spends its time: a smoke copy as the tests make it (``tests/conftest.smoke_copy``),
then one `dvc repro` with every thread variable at 1 (as a `make test` worker has them), timed by DVC's own
lines. Per stage: from "Running stage" to "Updating lock file" (its command, hashing and caching its outputs);
between stages: from "Updating lock file" to the next "Running stage" (writing the lock, checking the next
stage). Writes metrics/benchmark_smoke_repro.json.

    python tests/smoke_repro.py [--keep /tmp/smoke]
"""

from __future__ import annotations

import argparse
import platform
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

from conftest import smoke_copy  # noqa: E402
from pepperlift.grid.dvc import THREAD_VARS, dvc_env  # noqa: E402
from pepperlift.core.io import write_json  # noqa: E402

LINE = re.compile(r"^(Running stage '([^']+)'|Updating lock file)")


def timed_repro(root: Path) -> tuple[float, list[tuple[float, str, str | None]]]:
    """The wall seconds of `dvc repro` in ``root`` and its (seconds since start, kind, stage) lines."""
    env = dvc_env({name: "1" for name in THREAD_VARS})  # the grid's: this venv's bin first on PATH
    start = time.perf_counter()
    events = []
    with subprocess.Popen([str(Path(sys.executable).parent / "dvc"), "repro"], cwd=root, env=env, stdin=subprocess.DEVNULL,
                          stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True) as process:
        for line in process.stdout:
            match = LINE.match(line)
            if match:
                events.append((time.perf_counter() - start, "running" if match.group(2) else "locked", match.group(2)))
        if process.wait() != 0:
            raise SystemExit(f"smoke `dvc repro` in {root} exited {process.returncode}")
    return time.perf_counter() - start, events


def summarize(total: float, events: list[tuple[float, str, str | None]]) -> dict:
    stages, between = {}, []
    for (at, kind, stage), (next_at, next_kind, _) in zip(events, events[1:]):
        if kind == "running" and next_kind == "locked":
            stages[stage] = round(next_at - at, 2)
        elif kind == "locked" and next_kind == "running":
            between.append(round(next_at - at, 2))
    return {"seconds": round(total, 1), "stages": len(stages), "stage_seconds": stages,
            "between_stages_seconds": round(sum(between), 1), "between_stages": between}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--keep", type=Path, default=None, help="build here and keep it (must not exist)")
    args = parser.parse_args()
    if args.keep is not None and args.keep.exists():
        parser.error(f"--keep: {args.keep} exists")
    root = args.keep or Path(tempfile.mkdtemp(prefix="smoke-repro-")) / "repo"
    root.mkdir(parents=True)
    try:
        total, events = timed_repro(smoke_copy(root))
    finally:
        if args.keep is None:
            shutil.rmtree(root.parent, ignore_errors=True)
    figures = summarize(total, events) | {"cpu": platform.processor() or platform.machine(),
                                          "avx512": "avx512f" in Path("/proc/cpuinfo").read_text()}
    write_json(ROOT / "metrics" / "benchmark_smoke_repro.json", figures)
    slowest = sorted(figures["stage_seconds"].items(), key=lambda item: -item[1])[:8]
    print(f"smoke dvc repro: {figures['seconds']} s, {figures['stages']} stages, "
          f"{figures['between_stages_seconds']} s between stages; slowest: "
          + ", ".join(f"{name} {seconds} s" for name, seconds in slowest))


if __name__ == "__main__":
    main()

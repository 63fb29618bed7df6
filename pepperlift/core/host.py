"""Where and how long a stage ran: its timing file.

Every figure that is a wall-clock time (seconds, latencies, rates per second) and the CPU it was measured
on go into one file per result under :data:`TIMING_DIR` (``metrics/timing/<result>.json``), never into
the result itself: a result depends on its inputs only, so a rerun writes the same bytes and DVC can check
it by hash, while a timing file changes on every run by design. The numerical libraries' kernels depend on
the instruction set (docs/reproducibility.md), so the host records which extensions the CPU has.
"""

from __future__ import annotations

import os
import platform
from pathlib import Path

from pepperlift.core.io import write_json
from pepperlift.core.numerics import in_force

#: The one folder (relative to the project root) of the outputs whose purpose is a time: everything else a
#: stage writes is byte-identical on a rerun (tests/test_pipeline.py checks it on the smoke pipeline).
TIMING_DIR = Path("metrics") / "timing"

#: Instruction-set extensions that change which kernels the numerical libraries run (x86 names).
KERNEL_FLAGS = ("sse4_2", "avx", "avx2", "fma", "avx512f", "avx512_vnni", "avx512_bf16", "amx_tile")


def cpu(cpuinfo: Path = Path("/proc/cpuinfo")) -> dict:
    """``{"machine", "model", "kernel_flags", "cpus", "numerics"}``: the architecture, the CPU's model name, which
    of :data:`KERNEL_FLAGS` it has (``None`` where ``cpuinfo`` cannot be read), the CPUs this process may use and
    the kernel switches in force (:func:`pepperlift.core.numerics.in_force`)."""
    model = flags = None
    try:
        text = cpuinfo.read_text()
    except OSError:
        text = ""
    for line in text.splitlines():
        key, _, value = line.partition(":")
        if key.strip() == "model name" and model is None:
            model = value.strip()
        elif key.strip() == "flags" and flags is None:
            present = set(value.split())
            flags = [flag for flag in KERNEL_FLAGS if flag in present]
    cpus = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return {"machine": platform.machine(), "model": model or platform.processor() or None,
            "kernel_flags": flags, "cpus": cpus, "numerics": in_force()}


def timing_file(root: Path, result: str) -> Path:
    """Where the timing of result ``result`` (its path under ``metrics/``, without ``.json``) is written."""
    return Path(root) / TIMING_DIR / f"{result}.json"


def write_timing(root: Path, result: str, figures: dict) -> Path:
    """Write ``figures`` (wall-clock seconds, latencies) and this process's :func:`cpu` as the timing file of
    ``result`` (see :func:`timing_file`), atomically."""
    return write_json(timing_file(root, result), {**figures, "host": cpu()})

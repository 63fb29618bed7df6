"""The CPU a stage ran on, recorded in its metrics.

TensorFlow's and torch's CPU kernels depend on the instruction set, so trained weights do too: the same
seeds give other classifiers on an AVX2-only CPU than on one with AVX-512 (docs/reproducibility.md). A
result records where it was computed, so that a user can tell such a difference from a bug.
"""

from __future__ import annotations

import os
import platform
from pathlib import Path

#: Instruction-set extensions that change which kernels the numerical libraries run (x86 names).
KERNEL_FLAGS = ("sse4_2", "avx", "avx2", "fma", "avx512f", "avx512_vnni", "avx512_bf16", "amx_tile")


def cpu(cpuinfo: Path = Path("/proc/cpuinfo")) -> dict:
    """``{"machine", "model", "kernel_flags", "cpus"}``: the architecture, the CPU's model name, which of
    :data:`KERNEL_FLAGS` it has (``None`` where ``cpuinfo`` cannot be read) and the CPUs this process may use."""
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
            "kernel_flags": flags, "cpus": cpus}

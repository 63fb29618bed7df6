"""The same kernels on every x86-64 CPU: environment variables that the numerical libraries read once, at load.

TensorFlow, torch and MKL choose their kernels by the CPU they find: AVX-512 code on a CPU that has it, AVX2
code elsewhere, and their sums come out in another order, so the same seeds train other weights on another
CPU (docs/reproducibility.md). :func:`pin` sets, where the user has not set them already, the switches that
make them run their AVX2 code on every CPU that has AVX2:

- ``TF_ENABLE_ONEDNN_OPTS=0``: TensorFlow's own (Eigen) kernels instead of oneDNN's, which dispatch by CPU;
- ``ONEDNN_MAX_CPU_ISA`` / ``DNNL_MAX_CPU_ISA=AVX2``: oneDNN (in torch, and in TensorFlow if it is turned on)
  no further than AVX2;
- ``ATEN_CPU_CAPABILITY=avx2``: torch's vectorised kernels at AVX2;
- ``MKL_CBWR=AVX2`` and ``MKL_ENABLE_INSTRUCTIONS=AVX2``: MKL's conditional numerical reproducibility mode.

It must run before any of these libraries is imported: ``stages/common.py`` calls it first, so every stage
does, and ``tests/conftest.py`` for the tests. A variable the user set keeps the user's value (for example
``ATEN_CPU_CAPABILITY=avx512`` for speed), and :func:`pepperlift.core.host.cpu` records the values in force.

What it cannot pin, measured in docs/reproducibility.md: ONNX Runtime's MLAS (the reward model's inference)
picks its kernels by CPU with no switch; NumPy's OpenBLAS (PCA) does too, through ``OPENBLAS_CORETYPE``,
which this workplace sets on some CPUs to avoid wrong results and which the project leaves alone; Eigen and
MLAS size their blocks by the CPU's caches. A leaf module: it imports nothing of this package.
"""

from __future__ import annotations

import os

#: variable -> value: the switches :func:`pin` sets when they are unset.
PINNED = {
    "TF_ENABLE_ONEDNN_OPTS": "0",
    "ONEDNN_MAX_CPU_ISA": "AVX2",
    "DNNL_MAX_CPU_ISA": "AVX2",
    "ATEN_CPU_CAPABILITY": "avx2",
    "MKL_CBWR": "AVX2",
    "MKL_ENABLE_INSTRUCTIONS": "AVX2",
}


def pin(environ: dict | None = None) -> dict[str, str]:
    """Set each of :data:`PINNED` in ``environ`` (default ``os.environ``) where it is unset; return the
    values in force afterwards."""
    environ = os.environ if environ is None else environ
    for name, value in PINNED.items():
        environ.setdefault(name, value)
    return in_force(environ)


def in_force(environ: dict | None = None) -> dict[str, str | None]:
    """The values of :data:`PINNED`'s variables now (``None``: unset), for the host record."""
    environ = os.environ if environ is None else environ
    return {name: environ.get(name) for name in PINNED}

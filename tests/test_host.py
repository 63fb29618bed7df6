"""The CPU record that stage metrics carry (pepperlift.core.host)."""

from __future__ import annotations

from pepperlift.core.host import cpu

CPUINFO = """processor\t: 0
vendor_id\t: AuthenticAMD
model name\t: AMD EPYC 7B13
flags\t\t: fpu sse4_2 avx avx2 fma avx512f
processor\t: 1
model name\t: AMD EPYC 7B13
flags\t\t: fpu sse4_2 avx avx2 fma avx512f
"""


def test_the_model_and_the_kernel_flags_come_from_cpuinfo(tmp_path):
    path = tmp_path / "cpuinfo"
    path.write_text(CPUINFO)
    host = cpu(path)
    assert host["model"] == "AMD EPYC 7B13"
    assert host["kernel_flags"] == ["sse4_2", "avx", "avx2", "fma", "avx512f"]  # fpu is not a kernel flag
    assert host["cpus"] >= 1 and host["machine"]


def test_an_unreadable_cpuinfo_leaves_the_flags_unknown_not_empty(tmp_path):
    host = cpu(tmp_path / "missing")
    assert host["kernel_flags"] is None  # unknown, which an empty list (no extensions) would misstate

"""The numerical libraries' kernels are pinned in every stage (pepperlift.core.numerics, called by stages/common.py)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

from conftest import ROOT
from pepperlift.core.host import cpu
from pepperlift.core.numerics import PINNED, in_force, pin

PROBE = """
import json, os
import common  # what every stage imports first
import torch
from tensorflow.python.util import _pywrap_util_port
print(json.dumps({"environ": {name: os.environ.get(name) for name in common.numerics.PINNED},
                  "torch": torch.backends.cpu.get_cpu_capability(), "onednn": _pywrap_util_port.IsMklEnabled()}))
"""


def _stage_process(**environ) -> dict:
    env = {key: value for key, value in os.environ.items() if key not in PINNED}
    env.update(environ, TF_CPP_MIN_LOG_LEVEL="3")
    result = subprocess.run([sys.executable, "-c", PROBE], cwd=ROOT / "stages", env=env, capture_output=True,
                            text=True, timeout=300, stdin=subprocess.DEVNULL)
    assert result.returncode == 0, result.stderr[-2000:]
    return json.loads(result.stdout.strip().splitlines()[-1])


def test_a_stage_runs_tensorflow_and_torch_on_their_avx2_kernels_whatever_the_cpu():
    """Started with none of the switches set (as a user's shell would), a stage process has them all, TensorFlow
    runs its own kernels instead of oneDNN's and torch its AVX2 ones, on an AVX-512 CPU too."""
    seen = _stage_process()
    assert seen["environ"] == PINNED
    assert seen["onednn"] is False and seen["torch"] == "AVX2"


def test_a_switch_the_user_set_keeps_the_users_value():
    seen = _stage_process(ATEN_CPU_CAPABILITY="default")
    assert seen["environ"]["ATEN_CPU_CAPABILITY"] == "default" and seen["torch"] == "DEFAULT"
    assert {k: v for k, v in seen["environ"].items() if k != "ATEN_CPU_CAPABILITY"} == {
        k: v for k, v in PINNED.items() if k != "ATEN_CPU_CAPABILITY"}


def test_pin_sets_only_what_is_unset_and_the_host_record_names_what_is_in_force():
    environ = {"MKL_CBWR": "COMPATIBLE", "PATH": "/bin"}
    assert pin(environ) == {**PINNED, "MKL_CBWR": "COMPATIBLE"} == in_force(environ)
    assert environ["PATH"] == "/bin"
    assert cpu()["numerics"] == in_force()  # this test process pinned them too (tests/conftest.py)

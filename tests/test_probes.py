"""Every probe and benchmark script starts: ``--help`` prints its usage and exits 0 (its imports, the shared
helper's included, resolve without any edit of the import path)."""

from __future__ import annotations

import subprocess
import sys

import pytest

from conftest import ROOT

SCRIPTS = sorted(str(p.relative_to(ROOT)) for folder in ("probes", "benchmarks")
                 for p in (ROOT / folder).glob("[a-z]*.py"))


def test_the_probes_are_apart_from_the_benchmarks():
    assert {s.split("/")[0] for s in SCRIPTS} == {"probes", "benchmarks"}
    assert (ROOT / "probes" / "_shared.py").is_file()


@pytest.mark.parametrize("script", SCRIPTS)
def test_help(script):
    result = subprocess.run([sys.executable, script, "--help"], cwd=ROOT, capture_output=True, text=True, timeout=300,
                            stdin=subprocess.DEVNULL)
    assert result.returncode == 0, result.stderr[-2000:]
    assert result.stdout.startswith("usage: " + script.split("/")[1]), result.stdout[:200]


@pytest.mark.parametrize("item, named", [("arm.joint_speed", "arm.joint_speed"),
                                         ("arm.joint_speed=-1", "arm.joint_speed"),
                                         ("scene.physics_hz=fast", "scene.physics_hz")])
def test_a_bad_speed_lever_fails_naming_it_before_writing_anything(item, named, tmp_path):
    out = tmp_path / "speed.json"
    result = subprocess.run([sys.executable, "benchmarks/speed_compare.py", "--set", item, "--out", str(out)],
                            cwd=ROOT, capture_output=True, text=True, timeout=300, stdin=subprocess.DEVNULL)
    assert result.returncode == 2, result.stderr[-2000:]
    assert named in result.stderr and "Traceback" not in result.stderr
    assert not out.exists()

"""qiBullet mesh installation: explicit licence acceptance, clear errors, never reads stdin."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from pepperlift.sim import meshes


def run_cli(args, home, **env):
    environ = {k: v for k, v in os.environ.items() if k not in (meshes.ACCEPT_ENV, meshes.INTERPRETER_ENV)}
    environ.update(HOME=str(home), **env)
    return subprocess.run([sys.executable, "-m", "pepperlift.sim.meshes", *args], capture_output=True, text=True,
                          stdin=subprocess.DEVNULL, env=environ, timeout=600)


def test_install_without_acceptance_fails_and_touches_nothing(tmp_path):
    result = run_cli(["install"], tmp_path)
    assert result.returncode == 2
    assert "QIBULLET_ACCEPT_LICENSE=1" in result.stderr and "LICENSE" in result.stderr
    assert not (tmp_path / ".qibullet").exists()


def test_unusable_installer_python_is_named(tmp_path):
    result = run_cli(["install"], tmp_path, QIBULLET_ACCEPT_LICENSE="1",
                     QIBULLET_INSTALLER_PYTHON=str(tmp_path / "no-such-python"))
    assert result.returncode == 2
    assert "QIBULLET_INSTALLER_PYTHON" in result.stderr and "no-such-python" in result.stderr


def test_check_reports_missing_meshes(tmp_path):
    result = run_cli(["check"], tmp_path)
    assert result.returncode == 2 and "not installed" in result.stderr and "make setup" in result.stderr


def test_scene_without_meshes_fails_clearly_with_stdin_closed(tmp_path):
    """qiBullet itself would delete ~/.qibullet and block on input(); the scene refuses first."""
    code = ("from pepperlift.sim.world import Simulator\n"
            "Simulator(240, 10).spawn_pepper()\n")
    environ = dict(os.environ, HOME=str(tmp_path))
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            stdin=subprocess.DEVNULL, env=environ, timeout=120)
    assert result.returncode != 0
    assert "MeshesError" in result.stderr and "make setup" in result.stderr
    assert not (tmp_path / ".qibullet").exists()


def test_real_install_into_fresh_home_then_skip(tmp_path):
    first = run_cli(["install", "--accept-license"], tmp_path)
    assert first.returncode == 0, first.stderr
    folder = tmp_path / ".qibullet" / meshes.resources_version()
    assert (folder / "pepper.urdf").is_file() and (folder / "meshes" / "pepper").is_dir()
    assert meshes.missing_files(folder) == []
    assert [p.name for p in (tmp_path / ".qibullet").iterdir()] == [meshes.resources_version()]
    again = run_cli(["install"], tmp_path)  # no acceptance needed to skip a complete install
    assert again.returncode == 0 and "already installed" in again.stdout


def test_incomplete_install_is_detected(tmp_path, monkeypatch):
    monkeypatch.setenv("HOME", str(tmp_path))
    folder = meshes.resources_dir()
    folder.mkdir(parents=True)
    (folder / "pepper.urdf").write_text("<robot/>")
    assert not meshes.is_installed()
    with pytest.raises(meshes.MeshesError, match="incomplete"):
        meshes.require_installed()

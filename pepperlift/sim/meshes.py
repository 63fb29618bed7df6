"""Install qiBullet's Pepper meshes by running qiBullet's own EULA installer.

qiBullet 1.4.6 ships its meshes encrypted; only its compiled installer
(``robot_data/installers/meshes_installer_3X.pyc``, X <= 9) extracts them. This
module never decrypts or decompiles anything: it finds a Python <= 3.9
interpreter, runs that installer after explicit licence acceptance, copies the
URDFs as ``qibullet.tools._install_resources`` does, and moves the result into
qiBullet's resources folder in one rename. It never reads stdin.

CLI: ``python -m pepperlift.sim.meshes install [--accept-license]`` and
``python -m pepperlift.sim.meshes check``.
"""

from __future__ import annotations

import argparse
import glob
import importlib.util
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

from pepperlift.core.io import staged_folder

ACCEPT_ENV = "QIBULLET_ACCEPT_LICENSE"
INTERPRETER_ENV = "QIBULLET_INSTALLER_PYTHON"
SUPPORTED_MINORS = (5, 6, 7, 8, 9)
URDFS = ("pepper.urdf", "nao.urdf", "romeo.urdf")
_VERIFIED: set[Path] = set()

_RUN_INSTALLER = """
import sys
import meshes_installer_3{minor} as installer
ok = installer._install_meshes(sys.argv[1], agreement=True)
sys.exit(0 if ok else 3)
"""


class MeshesError(RuntimeError):
    """The Pepper meshes are missing or cannot be installed; the message says what to do."""


def qibullet_dir() -> Path:
    """Folder of the installed qibullet package, found without importing it."""
    spec = importlib.util.find_spec("qibullet")
    if spec is None or spec.origin is None:
        raise MeshesError("qibullet is not installed in this Python; run `make setup`.")
    return Path(spec.origin).parent


def resources_version() -> str:
    """qiBullet's RESOURCES_VERSION, read from its tools module's source text."""
    for line in (qibullet_dir() / "tools.py").read_text().splitlines():
        if line.startswith("RESOURCES_VERSION"):
            return line.split("=", 1)[1].strip().strip("\"'")
    raise MeshesError("cannot find RESOURCES_VERSION in qibullet/tools.py")


def resources_dir() -> Path:
    """Where qiBullet looks for meshes and URDFs: ~/.qibullet/<RESOURCES_VERSION>."""
    return Path(os.path.expanduser("~")) / ".qibullet" / resources_version()


def license_path() -> Path:
    """The EULA text shipped in the qibullet wheel."""
    return qibullet_dir() / "robot_data" / "LICENSE"


def missing_files(folder: Path) -> list[str]:
    """Files the installation at ``folder`` lacks (empty when complete).

    Completeness is checked against the names and sizes listed in the
    (encrypted) meshes.zip's directory, which zip keeps in clear text.
    """
    missing = [name for name in URDFS if not (folder / name).is_file()]
    with zipfile.ZipFile(qibullet_dir() / "robot_data" / "meshes.zip") as archive:
        for info in archive.infolist():
            if info.is_dir():
                continue
            target = folder / info.filename
            if not target.is_file() or target.stat().st_size != info.file_size:
                missing.append(info.filename)
    return missing


def is_installed() -> bool:
    """True when qiBullet's resources folder holds every mesh and URDF."""
    folder = resources_dir()
    return folder.is_dir() and not missing_files(folder)


def require_installed() -> Path:
    """Return the resources folder, or raise MeshesError telling how to install.

    A folder found complete is remembered for the rest of the process.
    """
    folder = resources_dir()
    if folder in _VERIFIED:
        return folder
    if not folder.is_dir():
        raise MeshesError(
            f"qiBullet's Pepper meshes are not installed (no {folder}). Run `make setup` "
            f"(it accepts the EULA at {license_path()}) or "
            f"`{ACCEPT_ENV}=1 python -m pepperlift.sim.meshes install`."
        )
    missing = missing_files(folder)
    if missing:
        raise MeshesError(
            f"qiBullet's resources in {folder} are incomplete ({len(missing)} files missing, "
            f"e.g. {missing[0]}). Run `{ACCEPT_ENV}=1 python -m pepperlift.sim.meshes install`."
        )
    _VERIFIED.add(folder)
    return folder


def _python_minor(interpreter: str) -> int | None:
    """Minor version of a Python 3 interpreter, or None if it does not run."""
    try:
        out = subprocess.run(
            [interpreter, "-c", "import sys; print(sys.version_info[0], sys.version_info[1])"],
            capture_output=True, text=True, stdin=subprocess.DEVNULL, timeout=30,
        )
    except (OSError, subprocess.TimeoutExpired):
        return None
    if out.returncode != 0:
        return None
    major, minor = out.stdout.split()
    return int(minor) if major == "3" else None


def find_installer_python() -> tuple[str, int]:
    """Interpreter for qiBullet's installer: $QIBULLET_INSTALLER_PYTHON, python3.9, a pyenv 3.9."""
    explicit = os.environ.get(INTERPRETER_ENV)
    if explicit:
        minor = _python_minor(explicit)
        if minor not in SUPPORTED_MINORS:
            raise MeshesError(
                f"{INTERPRETER_ENV}={explicit} is not a runnable Python 3.5-3.9 "
                "(qiBullet's installer exists only for those). Point it at one, e.g. "
                "/root/.pyenv/versions/3.9.18/bin/python3.9."
            )
        return explicit, minor
    pyenv_root = os.environ.get("PYENV_ROOT", os.path.expanduser("~/.pyenv"))
    candidates = [shutil.which("python3.9")] + sorted(
        glob.glob(os.path.join(pyenv_root, "versions", "3.9*", "bin", "python3.9")), reverse=True
    )
    for candidate in filter(None, candidates):
        minor = _python_minor(candidate)
        if minor == 9:
            return candidate, minor
    raise MeshesError(
        "No Python 3.9 found for qiBullet's mesh installer (it exists only as .pyc files for "
        f"Python <= 3.9). Install one (e.g. `pyenv install 3.9.18`) or set {INTERPRETER_ENV} "
        "to a Python 3.5-3.9 interpreter."
    )


def install(accept_license: bool) -> Path:
    """Install the meshes unless already complete; return qiBullet's resources folder."""
    target = resources_dir()
    if target.is_dir() and not missing_files(target):
        print(f"qiBullet meshes already installed in {target}")
        return target
    if not accept_license:
        raise MeshesError(
            "Installing qiBullet's Pepper meshes requires accepting SoftBank Robotics' EULA "
            f"({license_path()}). Read it, then rerun with {ACCEPT_ENV}=1 or --accept-license."
        )
    interpreter, minor = find_installer_python()
    installers = qibullet_dir() / "robot_data" / "installers"
    if not (installers / f"meshes_installer_3{minor}.pyc").is_file():
        raise MeshesError(f"qibullet lacks {installers}/meshes_installer_3{minor}.pyc")
    with staged_folder(target, prefix=".install-") as staging:
        staging.chmod(0o755)
        result = subprocess.run(
            [interpreter, "-c", _RUN_INSTALLER.format(minor=minor), str(staging)],
            capture_output=True, text=True, stdin=subprocess.DEVNULL, timeout=600,
            env={**os.environ, "PYTHONPATH": str(installers)},  # qiBullet's installer module, for that interpreter
        )
        if result.returncode != 0:
            raise MeshesError(
                f"qiBullet's installer ({interpreter}) failed with exit {result.returncode}:\n"
                + (result.stdout + result.stderr)[-2000:]
            )
        for urdf in URDFS:
            shutil.copy2(qibullet_dir() / "robot_data" / urdf, staging / urdf)
        missing = missing_files(staging)
        if missing:
            raise MeshesError(f"installer finished but {len(missing)} files are missing: {missing[:5]}")
    print(f"qiBullet meshes installed in {target} with {interpreter} (EULA accepted: {license_path()})")
    return target


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m pepperlift.sim.meshes", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    inst = sub.add_parser("install", help="install the meshes (skips when complete)")
    inst.add_argument("--accept-license", action="store_true", help=f"accept the EULA (or set {ACCEPT_ENV}=1)")
    sub.add_parser("check", help="exit 0 when installed and complete")
    args = parser.parse_args(argv)
    try:
        if args.command == "install":
            install(args.accept_license or os.environ.get(ACCEPT_ENV) == "1")
        else:
            print(f"qiBullet meshes complete in {require_installed()}")
    except MeshesError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())

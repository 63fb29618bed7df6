"""Model artifacts: a folder of files plus ``manifest.json`` with the sha256 and size of each.

Writers fill a staging folder (:func:`pepperlift.core.io.staged_folder`), call :func:`write_manifest` in it,
and the folder is renamed into place when they are done (nothing half-written is ever visible at the
final path).
Readers go through :func:`verified_file`, which refuses a file whose hash differs from the
manifest: truncated, modified, or not one of this project's outputs.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from pepperlift.core.io import atomic_write_bytes

MANIFEST = "manifest.json"


class ArtifactError(ValueError):
    """An artifact is missing, tampered with, truncated or of a refused kind."""


def sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def write_manifest(folder: Path, files: list[str], **extra) -> dict:
    """Hash ``files`` (names inside ``folder``) and write the manifest with ``extra`` entries."""
    folder = Path(folder)
    manifest = {"files": {name: {"sha256": sha256(folder / name), "bytes": (folder / name).stat().st_size}
                          for name in files}, **extra}
    atomic_write_bytes(folder / MANIFEST, (json.dumps(manifest, indent=2, sort_keys=True) + "\n").encode())
    return manifest


def read_manifest(folder: Path, error: type[ArtifactError] = ArtifactError) -> dict:
    path = Path(folder) / MANIFEST
    if not path.is_file():
        raise error(f"{folder}: no {MANIFEST}; it is not an output of this pipeline (or was not finished)")
    try:
        manifest = json.loads(path.read_text())
        if not isinstance(manifest.get("files"), dict):
            raise ValueError("no 'files' mapping")
    except (ValueError, AttributeError) as problem:
        raise error(f"{path}: not a valid manifest ({problem})") from None
    return manifest


def verified_file(folder: Path, name: str, error: type[ArtifactError] = ArtifactError) -> Path:
    """Path of ``name`` in ``folder`` after checking it against the manifest's sha256."""
    folder = Path(folder)
    try:
        expected = read_manifest(folder, error)["files"][name]["sha256"]
    except (KeyError, TypeError) as problem:
        raise error(f"{folder}: no valid {MANIFEST} entry for {name} ({problem})") from None
    path = folder / name
    if not path.is_file():
        raise error(f"{path}: missing")
    actual = sha256(path)
    if actual != expected:
        raise error(f"{path}: sha256 {actual[:12]}... does not match the manifest ({expected[:12]}...);"
                    " the file is truncated or was modified")
    return path


def onnx_session(path: Path, threads: int, error: type[ArtifactError] = ArtifactError):
    """An ONNX Runtime CPU session with ``threads`` intra-op threads for a verified file."""
    import onnxruntime

    options = onnxruntime.SessionOptions()
    options.intra_op_num_threads = threads
    options.inter_op_num_threads = 1
    try:
        return onnxruntime.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
    except Exception as problem:  # onnxruntime raises its own exception types
        raise error(f"{path}: ONNX Runtime cannot load it ({problem})") from None

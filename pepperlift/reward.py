"""The exported reward model: files, sha256 manifest, safe loading and fast inference.

``export_reward_model`` writes ``reward.keras`` (Keras 3 format), ``reward.onnx`` (the same
network through Keras's ONNX export) and ``manifest.json`` (sha256 and size of every file,
the preprocessing, the chosen configuration). ``RewardModel.load`` refuses anything that
does not match its manifest, any ``.h5`` file, and Keras models containing Lambda layers,
and loads Keras files with ``safe_mode=True``. The reward is the softmax probability of
success, computed by ONNX Runtime (or Keras, for checking).
"""

from __future__ import annotations

import hashlib
import json
import shutil
import tempfile
import zipfile
from pathlib import Path

import numpy as np

from pepperlift.classifier import preprocess, success_probability
from pepperlift.io import atomic_write_bytes

MANIFEST = "manifest.json"
KERAS_FILE = "reward.keras"
ONNX_FILE = "reward.onnx"
RUNTIMES = ("onnx", "keras")


class RewardModelError(ValueError):
    """The reward model is missing, tampered with, or of a refused kind."""


def sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _contains_lambda(config) -> bool:
    if isinstance(config, dict):
        if config.get("class_name") == "Lambda":
            return True
        return any(_contains_lambda(value) for value in config.values())
    if isinstance(config, list):
        return any(_contains_lambda(value) for value in config)
    return False


def check_keras_file(path: Path) -> None:
    """Refuse .h5 files, non-.keras archives and models with Lambda layers (arbitrary code)."""
    path = Path(path)
    if path.suffix.lower() in (".h5", ".hdf5"):
        raise RewardModelError(f"{path}: HDF5 (.h5) models are refused; use the .keras format")
    if path.suffix != ".keras" or not zipfile.is_zipfile(path):
        raise RewardModelError(f"{path}: not a Keras 3 .keras archive")
    with zipfile.ZipFile(path) as archive:
        try:
            config = json.loads(archive.read("config.json"))
        except (KeyError, ValueError) as error:
            raise RewardModelError(f"{path}: no readable config.json ({error})") from None
    if _contains_lambda(config):
        raise RewardModelError(f"{path}: models containing Lambda layers are refused (they embed code)")


def load_keras(path: Path):
    """Load a checked .keras file with safe_mode=True."""
    import keras

    check_keras_file(path)
    return keras.saving.load_model(path, safe_mode=True, compile=False)


def export_reward_model(model, out_dir: Path, size: tuple[int, int], chosen: dict) -> Path:
    """Write the model files and manifest into ``out_dir`` (replaced atomically as a whole)."""
    out_dir = Path(out_dir)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", dir=out_dir.parent))
    try:
        model(np.zeros((1, size[1], size[0], 3), np.float32), training=False)  # build it for export
        model.save(staging / KERAS_FILE)
        model.export(str(staging / ONNX_FILE), format="onnx", verbose=False)
        files = {name: {"sha256": sha256(staging / name), "bytes": (staging / name).stat().st_size}
                 for name in (KERAS_FILE, ONNX_FILE)}
        manifest = {"files": files, "input": {"width": size[0], "height": size[1], "channels": 3,
                                              "dtype": "uint8 RGB, resized with PIL bilinear"},
                    "output": "2 logits; reward = softmax(logits)[1]", "chosen": chosen}
        atomic_write_bytes(staging / MANIFEST, (json.dumps(manifest, indent=2, sort_keys=True) + "\n").encode())
        if out_dir.exists():
            shutil.rmtree(out_dir)
        staging.rename(out_dir)
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        raise
    return out_dir


def verified_file(model_dir: Path, name: str) -> Path:
    """Path of ``name`` in ``model_dir`` after checking it against the manifest's sha256."""
    model_dir = Path(model_dir)
    try:
        manifest = json.loads((model_dir / MANIFEST).read_text())
        expected = manifest["files"][name]["sha256"]
    except (OSError, ValueError, KeyError) as error:
        raise RewardModelError(f"{model_dir}: no valid {MANIFEST} entry for {name} ({error})") from None
    path = model_dir / name
    if not path.is_file():
        raise RewardModelError(f"{path}: missing")
    actual = sha256(path)
    if actual != expected:
        raise RewardModelError(f"{path}: sha256 {actual[:12]}... does not match the manifest ({expected[:12]}...);"
                               " the file is truncated or was modified")
    return path


class RewardModel:
    """Success probability of camera frames, from a verified export."""

    def __init__(self, model_dir: Path, runtime: str = "onnx", threads: int = 2) -> None:
        if runtime not in RUNTIMES:
            raise RewardModelError(f"unknown reward runtime {runtime!r}; choose one of {list(RUNTIMES)}")
        self.model_dir = Path(model_dir)
        if not (self.model_dir / MANIFEST).is_file():
            raise RewardModelError(f"{self.model_dir}: no {MANIFEST}; export the model with the export_reward stage")
        try:
            manifest = json.loads((self.model_dir / MANIFEST).read_text())
            self.size = (int(manifest["input"]["width"]), int(manifest["input"]["height"]))
        except (ValueError, KeyError, TypeError) as error:
            raise RewardModelError(f"{self.model_dir / MANIFEST}: not a valid manifest ({error})") from None
        self.runtime = runtime
        if runtime == "keras":
            self._keras = load_keras(verified_file(self.model_dir, KERAS_FILE))
        else:
            import onnxruntime

            options = onnxruntime.SessionOptions()
            options.intra_op_num_threads = threads
            options.inter_op_num_threads = 1
            path = verified_file(self.model_dir, ONNX_FILE)
            try:
                self._session = onnxruntime.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])
            except Exception as error:  # onnxruntime raises its own exception types
                raise RewardModelError(f"{path}: ONNX Runtime cannot load it ({error})") from None
            self._input = self._session.get_inputs()[0].name

    def logits(self, images: np.ndarray) -> np.ndarray:
        """Logits of a batch of preprocessed uint8 images (n, height, width, 3)."""
        batch = np.ascontiguousarray(images, dtype=np.float32)
        if self.runtime == "keras":
            return np.asarray(self._keras(batch, training=False))
        return self._session.run(None, {self._input: batch})[0]

    def __call__(self, frames: np.ndarray) -> np.ndarray:
        """Success probabilities of raw RGB frames (n, H, W, 3) or one frame (H, W, 3)."""
        frames = np.asarray(frames)
        single = frames.ndim == 3
        batch = frames[None] if single else frames
        images = np.stack([preprocess(frame, self.size) for frame in batch])
        probability = success_probability(self.logits(images))
        return probability[0] if single else probability

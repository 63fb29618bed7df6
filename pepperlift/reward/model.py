"""The exported reward model: files, sha256 manifest, safe loading and fast inference.

``export_reward_model`` writes ``reward.keras`` (Keras 3 format), ``reward.onnx`` (the same
network through Keras's ONNX export) and ``manifest.json`` (sha256 and size of every file,
the preprocessing, the chosen configuration). ``RewardModel.load`` refuses anything that
does not match its manifest, any ``.h5`` file, and Keras models containing Lambda layers,
and loads Keras files with ``safe_mode=True``. The reward is the softmax probability of
success, computed by ONNX Runtime (or Keras, for checking).
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np

from pepperlift.core.artifacts import MANIFEST, ArtifactError, onnx_session, read_manifest, verified_file, write_manifest
from pepperlift.reward.classifier import save_model, success_probability
from pepperlift.core.dataset import preprocess
from pepperlift.core.io import staged_folder

KERAS_FILE = "reward.keras"
ONNX_FILE = "reward.onnx"
RUNTIMES = ("onnx", "keras")


class RewardModelError(ArtifactError):
    """The reward model is missing, tampered with, or of a refused kind."""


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
    try:
        return keras.saving.load_model(path, safe_mode=True, compile=False)
    except Exception as error:  # Keras, h5py and zipfile raise many kinds for a damaged archive
        raise RewardModelError(f"{path}: Keras cannot load it ({type(error).__name__}: {error})") from None


def canonicalise_onnx(path: Path) -> None:
    """Rename tf2onnx's counter-numbered nodes, tensors and initializers by graph order, in place.

    tf2onnx numbers generated names from process-global counters, so two exports of the same
    weights differ in bytes; after this they are identical (the computation is unchanged).
    """
    import onnx

    model = onnx.load(str(path))
    graph = model.graph
    keep = {v.name for v in graph.input} | {v.name for v in graph.output}
    initializers = {init.name for init in graph.initializer}
    mapping: dict[str, str] = {}
    for node in graph.node:
        for name in node.input:
            if name in initializers and name not in mapping:
                mapping[name] = f"w{len(mapping)}"
    produced = 0
    for index, node in enumerate(graph.node):
        node.name = f"node{index}"
        for name in node.output:
            if name not in keep and name not in mapping:
                mapping[name] = f"t{produced}"
                produced += 1
    for node in graph.node:
        node.input[:] = [mapping.get(name, name) for name in node.input]
        node.output[:] = [mapping.get(name, name) for name in node.output]
    for item in list(graph.initializer) + list(graph.value_info):
        item.name = mapping.get(item.name, item.name)
    def order(init) -> tuple:
        renamed = init.name.startswith("w") and init.name[1:].isdigit()
        return (0, int(init.name[1:]), "") if renamed else (1, 0, init.name)

    ordered = sorted(graph.initializer, key=order)
    graph.ClearField("initializer")
    graph.initializer.extend(ordered)
    onnx.checker.check_model(model)
    onnx.save(model, str(path))


def export_reward_model(model, out_dir: Path, size: tuple[int, int], chosen: dict) -> Path:
    """Write the model files and manifest into ``out_dir`` (replaced atomically as a whole)."""
    with staged_folder(out_dir) as staging:
        model(np.zeros((1, size[1], size[0], 3), np.float32), training=False)  # build it for export
        save_model(model, staging / KERAS_FILE)
        model.export(str(staging / ONNX_FILE), format="onnx", verbose=False)
        canonicalise_onnx(staging / ONNX_FILE)
        write_manifest(staging, [KERAS_FILE, ONNX_FILE],
                       input={"width": size[0], "height": size[1], "channels": 3,
                              "dtype": "uint8 RGB, resized with PIL bilinear"},
                       output="2 logits; reward = softmax(logits)[1]", chosen=chosen)
    return Path(out_dir)


def classifier_runs(metrics_dir: Path, epochs, batch_sizes) -> dict[str, dict]:
    """The round-1 grid's metrics (``<metrics_dir>/e<epochs>-b<batch>.json``), in grid order."""
    names = [f"e{e}-b{b}" for e in epochs for b in batch_sizes]
    return {name: json.loads((Path(metrics_dir) / f"{name}.json").read_text()) for name in names}


def choose_classifier(runs: dict[str, dict]) -> str:
    """The configuration with the best validation accuracy (ties: lower validation loss, then the
    order of ``runs``); test scores are never looked at."""
    names = list(runs)
    return max(names, key=lambda n: (runs[n]["val"]["accuracy"], -runs[n]["val"]["loss"], -names.index(n)))


class RewardModel:
    """Success probability of camera frames, from a verified export."""

    def __init__(self, model_dir: Path, runtime: str = "onnx", threads: int = 2) -> None:
        if runtime not in RUNTIMES:
            raise RewardModelError(f"unknown reward runtime {runtime!r}; choose one of {list(RUNTIMES)}")
        self.model_dir = Path(model_dir)
        if not (self.model_dir / MANIFEST).is_file():
            raise RewardModelError(f"{self.model_dir}: no {MANIFEST}; export the model with the export_reward stage")
        manifest = read_manifest(self.model_dir, RewardModelError)
        try:
            self.size = (int(manifest["input"]["width"]), int(manifest["input"]["height"]))
        except (ValueError, KeyError, TypeError) as error:
            raise RewardModelError(f"{self.model_dir / MANIFEST}: not a valid manifest ({error})") from None
        self.runtime = runtime
        if runtime == "keras":
            self._keras = load_keras(verified_file(self.model_dir, KERAS_FILE, RewardModelError))
        else:
            path = verified_file(self.model_dir, ONNX_FILE, RewardModelError)
            self._session = onnx_session(path, threads, RewardModelError)
            self._input = self._session.get_inputs()[0].name

    def logits(self, images: np.ndarray) -> np.ndarray:
        """Logits of a batch of preprocessed uint8 images (n, height, width, 3)."""
        batch = np.ascontiguousarray(images, dtype=np.float32)
        if self.runtime == "keras":
            return np.asarray(self._keras(batch, training=False))
        return self._session.run(None, {self._input: batch})[0]

    def frame_logits(self, frames: np.ndarray) -> np.ndarray:
        """Logits (n, 2) of raw RGB frames (n, H, W, 3)."""
        return self.logits(np.stack([preprocess(frame, self.size) for frame in np.asarray(frames)]))

    def __call__(self, frames: np.ndarray, temperature: float = 1.0) -> np.ndarray:
        """Success probabilities of raw RGB frames (n, H, W, 3) or one frame (H, W, 3).

        ``temperature`` T > 1 softens them: softmax(logits / T)[success] (no decision at 0.5 changes).
        """
        frames = np.asarray(frames)
        single = frames.ndim == 3
        probability = tempered_probability(self.frame_logits(frames[None] if single else frames), temperature)
        return probability[0] if single else probability


def tempered_probability(logits: np.ndarray, temperature: float = 1.0) -> np.ndarray:
    """softmax(logits / temperature)[:, 1]; temperature 1 is exactly the classifier's probability."""
    if not temperature > 0:
        raise ValueError(f"temperature must be > 0, got {temperature!r}")
    logits = np.asarray(logits, dtype=np.float64)
    return success_probability(logits if temperature == 1.0 else logits / temperature)


#: What the exported reward model is held to (reported in metrics/reward_model.json).
TARGET_TEST_ACCURACY = 0.98
TARGET_P50_MS = 1.0
#: ONNX Runtime and Keras must agree on every test image's probability to within this.
MAX_RUNTIME_DIFF = 1e-5


def runtime_difference(model, exported: RewardModel, images: np.ndarray,
                       batch_size: int = 256) -> tuple[float, np.ndarray]:
    """Largest |Keras - exported| success probability over ``images``, and the exported model's
    probabilities; RewardModelError above MAX_RUNTIME_DIFF."""
    from pepperlift.reward.classifier import predict_logits

    keras_p = success_probability(predict_logits(model, images))
    exported_p = np.concatenate([success_probability(exported.logits(images[i:i + batch_size]))
                                 for i in range(0, len(images), batch_size)])
    difference = float(np.abs(keras_p - exported_p).max())
    if difference > MAX_RUNTIME_DIFF:
        raise RewardModelError(f"ONNX and Keras disagree by {difference:.2e} (> {MAX_RUNTIME_DIFF})")
    return difference, exported_p


def latency_ms(model, folder: Path, image: np.ndarray, threads: int, repeats: int) -> dict[str, dict]:
    """Batch-1 latency of the Keras model (eager and tf.function) and of the exported ONNX model."""
    import tensorflow as tf

    from pepperlift.core.timing import timed_ms

    one = image[None].astype(np.float32)
    compiled = tf.function(lambda x: model(x, training=False))
    onnx_model, single_thread = RewardModel(folder, "onnx", threads), RewardModel(folder, "onnx", 1)
    return {
        "keras_call": timed_ms(lambda: model(one, training=False), max(10, repeats // 10)),
        "keras_tf_function": timed_ms(lambda: compiled(one), repeats),
        f"onnx_fp32_{threads}_threads": timed_ms(lambda: onnx_model.logits(one), repeats),
        "onnx_fp32_1_thread": timed_ms(lambda: single_thread.logits(one), repeats),
    }

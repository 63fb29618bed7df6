"""The reward classifier: TensorFlow's image-classification tutorial CNN, trained on captured sessions.

Images are checked (present, complete, right size) and resized once by
:func:`pepperlift.core.dataset.load_split` (whose ``preprocess`` the environment also uses at inference
time), then fed through a seeded ``tf.data`` pipeline. The network outputs two logits; the reward is the
softmax probability of class 1 (success).
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np

from pepperlift.core.dataset import Split
from pepperlift.core.io import canonical_zip


def _quiet_tensorflow() -> None:
    """Keep TensorFlow's C++ start-up logging to warnings (set before its first import)."""
    os.environ.setdefault("TF_CPP_MIN_LOG_LEVEL", "2")


def build_model(size: tuple[int, int]):
    """The tutorial CNN: Rescaling -> 3 x (Conv 3x3 same ReLU + MaxPool) -> Dense 128 -> 2 logits."""
    _quiet_tensorflow()
    import keras
    from keras import layers

    width, height = size
    # Every layer named (the names Keras gives the first model a process builds): its automatic names count
    # up within a process, and they are part of the saved archive.
    return keras.Sequential([
        keras.Input((height, width, 3), name="image"),
        layers.Rescaling(1.0 / 255, name="rescaling"),
        layers.Conv2D(16, 3, padding="same", activation="relu", name="conv2d"),
        layers.MaxPooling2D(name="max_pooling2d"),
        layers.Conv2D(32, 3, padding="same", activation="relu", name="conv2d_1"),
        layers.MaxPooling2D(name="max_pooling2d_1"),
        layers.Conv2D(64, 3, padding="same", activation="relu", name="conv2d_2"),
        layers.MaxPooling2D(name="max_pooling2d_2"),
        layers.Flatten(name="flatten"),
        layers.Dense(128, activation="relu", name="dense"),
        layers.Dense(2, name="logits"),
    ], name="reward_classifier")


#: What a saved model's ``metadata.json`` says for ``date_saved`` (Keras writes the save time there).
FIXED_DATE_SAVED = "1980-01-01@00:00:00"


def _renumber_shared_objects(config, numbers: dict[int, int]):
    """``config`` with each ``shared_object_id`` (Keras writes a Python ``id()``, a memory address) replaced
    by its order of first appearance: objects shared before are shared after, and the ids are the same on
    every save."""
    if isinstance(config, dict):
        return {key: (numbers.setdefault(value, len(numbers) + 1) if key == "shared_object_id"
                      else _renumber_shared_objects(value, numbers)) for key, value in config.items()}
    if isinstance(config, list):
        return [_renumber_shared_objects(value, numbers) for value in config]
    return config


def _canonical_keras_entry(name: str, data: bytes) -> bytes:
    if name == "metadata.json":
        return json.dumps({**json.loads(data), "date_saved": FIXED_DATE_SAVED}).encode()
    if name == "config.json":
        return json.dumps(_renumber_shared_objects(json.loads(data), {})).encode()
    return data


def save_model(model, path: str | Path) -> Path:
    """Save a Keras model as a ``.keras`` archive whose bytes depend on the model only: no save time, no
    memory addresses, fixed zip entry times (``model.save`` alone writes a new file on every save)."""
    model.save(path)
    return canonical_zip(path, _canonical_keras_entry)


def seed_everything(seed: int) -> None:
    """Seed Python, NumPy and TensorFlow, and make TF ops deterministic."""
    _quiet_tensorflow()
    import keras
    import tensorflow as tf

    keras.utils.set_random_seed(seed)
    tf.config.experimental.enable_op_determinism()


def dataset(split: Split, batch_size: int, shuffle: bool, seed: int):
    """A tf.data pipeline over a split (shuffled with a fixed seed, reshuffled each epoch)."""
    _quiet_tensorflow()
    import tensorflow as tf

    data = tf.data.Dataset.from_tensor_slices((split.images, split.labels))
    if shuffle:
        data = data.shuffle(len(split.labels), seed=seed, reshuffle_each_iteration=True)
    return data.batch(batch_size).prefetch(tf.data.AUTOTUNE)


def success_probability(logits: np.ndarray) -> np.ndarray:
    """Softmax probability of class 1 from (n, 2) logits, computed stably."""
    logits = np.asarray(logits, dtype=np.float64)
    shifted = logits - logits.max(axis=1, keepdims=True)
    exp = np.exp(shifted)
    return (exp[:, 1] / exp.sum(axis=1)).astype(np.float32)


def scores(labels: np.ndarray, probability: np.ndarray, threshold: float = 0.5) -> dict:
    """Accuracy, precision, recall, log loss and confusion counts of success predictions."""
    predicted = (probability >= threshold).astype(np.int64)
    tp = int(((predicted == 1) & (labels == 1)).sum())
    tn = int(((predicted == 0) & (labels == 0)).sum())
    fp = int(((predicted == 1) & (labels == 0)).sum())
    fn = int(((predicted == 0) & (labels == 1)).sum())
    clipped = np.clip(probability.astype(np.float64), 1e-7, 1 - 1e-7)
    loss = -np.mean(labels * np.log(clipped) + (1 - labels) * np.log(1 - clipped))
    return {
        "n": int(len(labels)),
        "accuracy": round((tp + tn) / len(labels), 6),
        "precision": round(tp / (tp + fp), 6) if tp + fp else 0.0,
        "recall": round(tp / (tp + fn), 6) if tp + fn else 0.0,
        "loss": round(float(loss), 6),
        "confusion": {"tn": tn, "fp": fp, "fn": fn, "tp": tp},
    }


def predict_logits(model, images: np.ndarray, batch_size: int = 256) -> np.ndarray:
    return np.concatenate([np.asarray(model(images[i:i + batch_size], training=False))
                           for i in range(0, len(images), batch_size)])


def train(train_split: Split, val_split: Split, size, epochs: int, batch_size: int, learning_rate: float,
          seed: int, live=None):
    """Train one configuration; log per-epoch loss/accuracy to a dvclive ``live`` if given."""
    _quiet_tensorflow()
    import keras

    seed_everything(seed)
    model = build_model(size)
    model.compile(optimizer=keras.optimizers.Adam(learning_rate, name="adam"),
                  loss=keras.losses.SparseCategoricalCrossentropy(from_logits=True),
                  metrics=["accuracy"])

    class _Log(keras.callbacks.Callback):
        def on_epoch_end(self, epoch, logs=None):
            if live is not None:
                for name, value in (logs or {}).items():
                    live.log_metric(name.replace("val_", "val/") if name.startswith("val_") else f"train/{name}",
                                    float(value))
                live.next_step()

    start = time.perf_counter()
    history = model.fit(dataset(train_split, batch_size, True, seed), epochs=epochs,
                        validation_data=dataset(val_split, 256, False, seed), verbose=2, callbacks=[_Log()])
    return model, history.history, time.perf_counter() - start

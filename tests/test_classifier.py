"""Reward classifier and exported reward model: learning, determinism, runtimes, safe loading."""

from __future__ import annotations

import json
import re
import shutil
import zipfile

import keras
import numpy as np
import pytest
from PIL import Image

from pepperlift.reward.classifier import FIXED_DATE_SAVED, build_model, predict_logits, save_model, scores, success_probability, train
from pepperlift.core.io import FIXED_ZIP_TIME
from pepperlift.core.dataset import DatasetError, load_split, preprocess
from pepperlift.reward.model import KERAS_FILE, MANIFEST, ONNX_FILE, RewardModel, RewardModelError, check_keras_file, load_keras

SIZE = (160, 120)
SOURCE = (320, 240)


def test_loaded_split_is_preprocessed_and_labelled(splits, smoke_params):
    train_split = splits["train"]
    assert train_split.images.shape[1:] == (120, 160, 3) and train_split.images.dtype == np.uint8
    assert int(train_split.labels.sum()) == 2 * smoke_params.capture.success_per_session


def test_tiny_training_learns_above_chance(trained, splits):
    model, history = trained
    assert history["loss"][-1] < history["loss"][0]
    val = splits["val"]
    result = scores(val.labels, success_probability(predict_logits(model, val.images)))
    majority = max(val.labels.mean(), 1 - val.labels.mean())
    assert result["accuracy"] > majority, result


def test_same_seed_same_weights_and_the_same_archive_bytes(splits, tmp_path):
    runs = [train(splits["train"], splits["val"], SIZE, 1, 8, 1e-3, seed=11)[0] for _ in range(2)]
    for a, b in zip(runs[0].get_weights(), runs[1].get_weights()):
        np.testing.assert_array_equal(a, b)
    first, second = (save_model(model, tmp_path / f"{i}.keras") for i, model in enumerate(runs))
    assert first.read_bytes() == second.read_bytes()  # Keras alone writes the save time and id()s into each
    with zipfile.ZipFile(first) as archive:
        assert json.loads(archive.read("metadata.json"))["date_saved"] == FIXED_DATE_SAVED
        ids = re.findall(r'"shared_object_id": (\d+)', archive.read("config.json").decode())
        assert ids and set(ids) == {"1"}  # one dtype policy shared by every layer, numbered, not an address
        assert {info.date_time for info in archive.infolist()} == {FIXED_ZIP_TIME}
    loaded = load_keras(first)
    np.testing.assert_array_equal(predict_logits(loaded, splits["val"].images),
                                  predict_logits(runs[0], splits["val"].images))


def test_onnx_runtime_agrees_with_keras(exported, trained, splits):
    images = np.concatenate([splits["train"].images, splits["val"].images])
    keras_p = success_probability(predict_logits(trained[0], images))
    onnx_model = RewardModel(exported, "onnx")
    assert np.abs(success_probability(onnx_model.logits(images)) - keras_p).max() <= 1e-5
    keras_model = RewardModel(exported, "keras")
    assert np.abs(success_probability(keras_model.logits(images)) - keras_p).max() <= 1e-6


def test_reward_of_raw_frames_is_a_probability(exported, smoke_capture):
    frame = np.asarray(Image.open(next((smoke_capture / "session_00" / "success").glob("*.png"))))
    model = RewardModel(exported)
    single, batch = model(frame), model(np.stack([frame, frame]))
    assert 0.0 <= single <= 1.0 and batch.shape == (2,) and batch[0] == pytest.approx(single)


def test_reward_model_on_raw_frames_equals_keras_on_preprocessed_frames(exported, trained, smoke_capture):
    """What the env pays (RewardModel on full-size camera frames) is the trained Keras model's probability
    of the same frames after the classifier's own preprocessing: no resize or dtype drift in between."""
    files = sorted((smoke_capture / "session_00" / "success").glob("*.png"))[:3]
    files += sorted((smoke_capture / "session_00" / "failure").glob("*.png"))[:3]
    frames = np.stack([np.asarray(Image.open(path)) for path in files])
    assert frames.shape[1:] == (SOURCE[1], SOURCE[0], 3)
    keras_p = success_probability(predict_logits(trained[0], np.stack([preprocess(f, SIZE) for f in frames])))
    for runtime, tolerance in (("keras", 1e-6), ("onnx", 1e-5)):
        reward = RewardModel(exported, runtime)(frames)
        assert reward.shape == (6,) and np.abs(reward - keras_p).max() <= tolerance, runtime


@pytest.mark.parametrize("name", [KERAS_FILE, ONNX_FILE])
@pytest.mark.parametrize("damage", ["truncate", "flip", "random"])
def test_tampered_model_files_fail_the_hash_check(exported, tmp_path, name, damage):
    copy = shutil.copytree(exported, tmp_path / "reward")
    path = copy / name
    data = path.read_bytes()
    path.write_bytes({"truncate": data[: len(data) // 2], "flip": data[:-1] + bytes([data[-1] ^ 1]),
                      "random": np.random.default_rng(0).bytes(len(data))}[damage])
    with pytest.raises(RewardModelError, match="does not match the manifest"):
        RewardModel(copy, "keras" if name == KERAS_FILE else "onnx")


def test_missing_manifest_is_refused(exported, tmp_path):
    copy = shutil.copytree(exported, tmp_path / "reward")
    (copy / MANIFEST).unlink()
    with pytest.raises(RewardModelError, match="no manifest.json"):
        RewardModel(copy)


def test_h5_and_lambda_models_are_refused(tmp_path):
    h5 = tmp_path / "model.h5"
    h5.write_bytes(b"\x89HDF\r\n\x1a\n")
    with pytest.raises(RewardModelError, match="HDF5"):
        load_keras(h5)
    inputs = keras.Input((4,))
    lambda_model = keras.Model(inputs, keras.layers.Lambda(lambda x: x * 2)(inputs))
    path = tmp_path / "lambda.keras"
    lambda_model.save(path)
    with pytest.raises(RewardModelError, match="Lambda"):
        check_keras_file(path)
    plain = tmp_path / "plain.keras"
    build_model(SIZE).save(plain)
    check_keras_file(plain)  # the tutorial CNN itself passes


def test_bad_images_are_listed(smoke_capture, tmp_path):
    copy = shutil.copytree(smoke_capture / "session_00", tmp_path / "session_00")
    records = [json.loads(line) for line in (copy / "index.jsonl").read_text().splitlines()]
    truncated, small, missing = (copy / records[i]["file"] for i in range(3))
    truncated.write_bytes(truncated.read_bytes()[:500])
    Image.new("RGB", (100, 80)).save(small)
    missing.unlink()
    with pytest.raises(DatasetError) as error:
        load_split(tmp_path, [0], SOURCE, SIZE)
    message = str(error.value)
    assert "3 bad image(s)" in message
    for path in (truncated, small, missing):
        assert str(path) in message
    assert "100x80" in message

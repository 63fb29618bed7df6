"""The second classifier round's search for hard frames (pepperlift.capture.mining) and the model choice."""

from __future__ import annotations

import json

import numpy as np
from PIL import Image

from pepperlift.core.dataset import load_split, read_index
from pepperlift.capture.mining import KerasScorer, mine_shard
from pepperlift.reward.model import choose_classifier

from conftest import SIZE, SOURCE


def _mining_params(smoke_params, **update):
    return smoke_params.model_copy(update={"mining": smoke_params.mining.model_copy(update=update)})


def test_mined_frames_are_the_ones_scored_above_the_threshold_and_read_like_a_capture(smoke_params, trained, tmp_path):
    model_path = tmp_path / "model.keras"
    trained[0].save(model_path)
    params = _mining_params(smoke_params, episodes=2, steps=4, min_probability=1e-4, workers=1)
    summary = mine_shard(params, model_path, 0, tmp_path / "mined" / "session_00")
    records = read_index(tmp_path / "mined" / "session_00")
    assert records and summary["frames_kept"] == len(records)  # something was mined, or the checks below check nothing
    assert summary["negative"] + summary["positive"] == len(records)
    assert {r["episode"] for r in records} <= {0, 1} and all(0 <= r["step"] < 4 for r in records)
    score = KerasScorer(model_path, SIZE)
    for record in records:  # the PNG on disk is the frame that was scored (lossless), and it passed the threshold
        image = np.asarray(Image.open(tmp_path / "mined" / "session_00" / record["file"]))
        assert abs(score(image) - record["round1_probability"]) < 1e-5
        assert record["round1_probability"] >= 1e-4
        assert record["file"].startswith("success/" if record["label"] else "failure/")
    split = load_split(tmp_path / "mined", [0], SOURCE, SIZE)
    assert split.labels.tolist() == [r["label"] for r in records]


def test_mining_does_not_depend_on_how_many_workers_share_the_episodes(smoke_params, trained, tmp_path):
    model_path = tmp_path / "model.keras"
    trained[0].save(model_path)
    one = _mining_params(smoke_params, episodes=3, steps=3, min_probability=1e-6, workers=1)
    two = _mining_params(smoke_params, episodes=3, steps=3, min_probability=1e-6, workers=2)
    mine_shard(one, model_path, 0, tmp_path / "one" / "session_00")
    for shard in (0, 1):
        mine_shard(two, model_path, shard, tmp_path / "two" / f"session_{shard:02d}")

    def frames(folder, sessions):
        return sorted(json.dumps(r, sort_keys=True) for s in sessions for r in read_index(folder / f"session_{s:02d}"))

    single = frames(tmp_path / "one", [0])
    assert single == frames(tmp_path / "two", [0, 1])
    assert len(single) > 0


def test_the_classifier_is_chosen_on_validation_accuracy_then_loss_then_grid_order():
    def run(val_accuracy, val_loss, test_accuracy):
        return {"val": {"accuracy": val_accuracy, "loss": val_loss}, "test": {"accuracy": test_accuracy}}

    assert choose_classifier({"a": run(0.9, 0.3, 1.0), "b": run(0.95, 0.5, 0.5)}) == "b"
    assert choose_classifier({"a": run(0.95, 0.3, 0.5), "b": run(0.95, 0.2, 0.1)}) == "b"
    assert choose_classifier({"a": run(0.95, 0.2, 0.1), "b": run(0.95, 0.2, 0.9)}) == "a"

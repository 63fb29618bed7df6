"""Stage export_reward: export and benchmark the reward model (the second-round classifier).

The configuration was chosen on validation accuracy (never test) by retrain_classifier, which
also trained it with the mined frames when ``mining.episodes`` > 0. Writes models/reward/ (reward.keras, reward.onnx,
manifest.json with sha256), metrics/reward_model.json, and reports/reward/*.csv for dvc plots.
"""

from __future__ import annotations

import json
import sys

import numpy as np

from common import ROOT, exit_cleanly_on_sigterm, load_params
from pepperlift.classifier import DatasetError, load_split, predict_logits, success_probability
from pepperlift.io import atomic_write_bytes, write_json
from pepperlift.reward import RewardModel, classifier_runs, export_reward_model, load_keras
from pepperlift.timing import timed_ms

TARGET_TEST_ACCURACY = 0.98
TARGET_P50_MS = 1.0
MAX_RUNTIME_DIFF = 1e-5


def main() -> None:
    params = load_params()
    exit_cleanly_on_sigterm()
    cfg = params.classifier
    runs = classifier_runs(ROOT / "metrics" / "classifier", cfg.epochs, cfg.batch_sizes)
    names = list(runs)
    round2 = json.loads((ROOT / "metrics" / "classifier_round2.json").read_text())
    best, mined = round2["config"]["name"], round2["mined_frames"]
    model = load_keras(ROOT / "models" / "classifier_round2" / "model.keras")
    size = (cfg.width, cfg.height)
    try:
        test = load_split(ROOT / "data" / "capture", cfg.test_sessions, (params.camera.width, params.camera.height),
                          size)
    except DatasetError as error:
        print(f"error: {error}", file=sys.stderr)
        raise SystemExit(2) from None
    chosen = {"config": best, **runs[best]["config"], "round": 2 if mined else 1, "mined_frames": mined}
    out = export_reward_model(model, ROOT / "models" / "reward", size, chosen)

    keras_p = success_probability(predict_logits(model, test.images))
    onnx_model = RewardModel(out, "onnx", params.reward.threads)
    onnx_p = np.concatenate([success_probability(onnx_model.logits(test.images[i:i + 256]))
                             for i in range(0, len(test.images), 256)])
    max_diff = float(np.abs(keras_p - onnx_p).max())
    if max_diff > MAX_RUNTIME_DIFF:
        raise SystemExit(f"error: ONNX and Keras disagree by {max_diff:.2e} (> {MAX_RUNTIME_DIFF})")

    import tensorflow as tf

    one = test.images[:1].astype(np.float32)
    compiled = tf.function(lambda x: model(x, training=False))
    single_thread = RewardModel(out, "onnx", 1)
    repeats = params.reward.latency_repeats
    latency = {
        "keras_call": timed_ms(lambda: model(one, training=False), max(10, repeats // 10)),
        "keras_tf_function": timed_ms(lambda: compiled(one), repeats),
        f"onnx_fp32_{params.reward.threads}_threads": timed_ms(lambda: onnx_model.logits(one), repeats),
        "onnx_fp32_1_thread": timed_ms(lambda: single_thread.logits(one), repeats),
    }
    runtime_key = f"onnx_fp32_{params.reward.threads}_threads"
    test_scores = round2["round2"]["test"]
    write_json(ROOT / "metrics" / "reward_model.json", {
        "chosen": best,
        "selected_on": "validation accuracy (ties: lower validation loss, then grid order)",
        "round": 2 if mined else 1,
        "mined_frames": mined,
        "round1_test_accuracy": round2["round1"]["test"]["accuracy"],
        "round1_test_confusion": round2["round1"]["test"]["confusion"],
        "search_false_positives": {name: (round2[name]["audit"] or {}).get("false_positive_rate")
                                   for name in ("round1", "round2")},
        "val_accuracy": round2["round2"]["val"]["accuracy"],
        "test_accuracy": test_scores["accuracy"],
        "test_precision": test_scores["precision"],
        "test_recall": test_scores["recall"],
        "test_confusion": test_scores["confusion"],
        "mean_test_accuracy_all_configs": round(float(np.mean([runs[n]["test"]["accuracy"] for n in names])), 6),
        "onnx_vs_keras_max_abs_diff": max_diff,
        "latency_ms_batch1": latency,
        "runtime_in_env": runtime_key,
        "targets": {"test_accuracy": TARGET_TEST_ACCURACY, "p50_ms": TARGET_P50_MS},
        "meets_accuracy_target": test_scores["accuracy"] >= TARGET_TEST_ACCURACY,
        "meets_latency_target": latency[runtime_key]["p50_ms"] <= TARGET_P50_MS,
    })
    reports = ROOT / "reports" / "reward"
    rows = ["actual,predicted"] + [f"{int(a)},{int(p >= 0.5)}" for a, p in zip(test.labels, onnx_p)]
    atomic_write_bytes(reports / "test_confusion.csv", ("\n".join(rows) + "\n").encode())
    rows = ["config,val_accuracy,test_accuracy"] + [
        f"{n},{runs[n]['val']['accuracy']},{runs[n]['test']['accuracy']}" for n in names]
    atomic_write_bytes(reports / "configs.csv", ("\n".join(rows) + "\n").encode())
    print(f"chose {best} (round {chosen['round']}): val {round2['round2']['val']['accuracy']:.4f}, test {test_scores['accuracy']:.4f}; "
          f"ONNX p50 {latency[runtime_key]['p50_ms']:.2f} ms; max |ONNX - Keras| = {max_diff:.1e}")


if __name__ == "__main__":
    main()

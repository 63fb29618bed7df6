"""Stage export_reward: export and benchmark the reward model (the second-round classifier).

The configuration was chosen on validation accuracy (never test) by retrain_classifier, which
also trained it with the mined frames when ``mining.episodes`` > 0. Writes models/reward/ (reward.keras, reward.onnx,
manifest.json with sha256), metrics/reward_model.json (its headline: metrics/headline_reward_model.json),
and reports/reward/*.csv for dvc plots.
"""

from __future__ import annotations

import argparse
import json

import numpy as np

from common import ROOT, all_or_nothing, exit_cleanly_on_sigterm, fail, load_params
from pepperlift.core.dataset import DatasetError, load_split
from pepperlift.core.host import timing_file, write_timing
from pepperlift.core.io import atomic_write_bytes, csv_bytes, write_json
from pepperlift.reward.model import TARGET_P50_MS, TARGET_TEST_ACCURACY, RewardModel, RewardModelError, classifier_runs, export_reward_model, latency_ms, load_keras, runtime_difference


def main() -> None:
    argparse.ArgumentParser(description=__doc__).parse_args()  # only --help: the stage reads params.yaml
    params = load_params()
    exit_cleanly_on_sigterm()
    cfg = params.classifier
    runs = classifier_runs(ROOT / "metrics" / "classifier", cfg.epochs, cfg.batch_sizes)
    names = list(runs)
    round2 = json.loads((ROOT / "metrics" / "classifier_round2.json").read_text())
    best, mined = round2["config"]["name"], round2["mined_frames"]
    try:
        model = load_keras(ROOT / "models" / "classifier_round2" / "model.keras")
    except RewardModelError as error:
        fail(error)
    size = (cfg.width, cfg.height)
    try:
        test = load_split(ROOT / "data" / "capture", cfg.test_sessions, (params.camera.width, params.camera.height),
                          size)
    except DatasetError as error:
        fail(error)
    chosen = {"config": best, **runs[best]["config"], "round": 2 if mined else 1, "mined_frames": mined}
    reports = ROOT / "reports" / "reward"
    outputs = [ROOT / "metrics" / "reward_model.json", timing_file(ROOT, "reward_model"),
               ROOT / "metrics" / "headline_reward_model.json", reports / "test_confusion.csv", reports / "configs.csv"]
    with all_or_nothing([ROOT / "models" / "reward"], outputs):
        out = export_reward_model(model, ROOT / "models" / "reward", size, chosen)
        exported = RewardModel(out, "onnx", params.reward.threads)
        try:
            max_diff, onnx_p = runtime_difference(model, exported, test.images)
        except RewardModelError as error:
            fail(error)
        latency = latency_ms(model, out, test.images[0], params.reward.threads, params.reward.latency_repeats)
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
            "runtime_in_env": runtime_key,
            "targets": {"test_accuracy": TARGET_TEST_ACCURACY},
            "meets_accuracy_target": test_scores["accuracy"] >= TARGET_TEST_ACCURACY,
        })
        write_timing(ROOT, "reward_model", {  # the latency is this CPU's
            "latency_ms_batch1": latency, "runtime_in_env": runtime_key, "target_p50_ms": TARGET_P50_MS,
            "meets_latency_target": latency[runtime_key]["p50_ms"] <= TARGET_P50_MS})
        write_json(ROOT / "metrics" / "headline_reward_model.json", {  # the reward model's row of `dvc metrics show`
            "reward_test_accuracy": test_scores["accuracy"], "reward_test_recall": test_scores["recall"]})
        atomic_write_bytes(reports / "test_confusion.csv", csv_bytes(
            ["actual", "predicted"], [[int(a), int(p >= 0.5)] for a, p in zip(test.labels, onnx_p)]))
        atomic_write_bytes(reports / "configs.csv", csv_bytes(
            ["config", "val_accuracy", "test_accuracy"],
            [[n, runs[n]["val"]["accuracy"], runs[n]["test"]["accuracy"]] for n in names]))
    print(f"chose {best} (round {chosen['round']}): val {round2['round2']['val']['accuracy']:.4f}, test {test_scores['accuracy']:.4f}; "
          f"ONNX p50 {latency[runtime_key]['p50_ms']:.2f} ms; max |ONNX - Keras| = {max_diff:.1e}")


if __name__ == "__main__":
    main()

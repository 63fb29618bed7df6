"""Stage retrain_classifier: the second classifier round -> models/classifier_round2, metrics/classifier_round2.json.

The round-1 configuration chosen on validation is trained again from scratch (same seed, epochs and
batch size) with the mined frames (data/mined) added to its training sessions; with nothing mined
(``mining.episodes: 0``, the paper) the round-1 model is kept unchanged. Validation and test sessions
are those of round 1, so both rounds are scored on the same images; the search of
``pepperlift.capture.mining`` then runs on fresh episodes against each round, counting what still fools it.
"""

from __future__ import annotations

import argparse
import shutil
import sys

import numpy as np

from common import ROOT, all_or_nothing, exit_cleanly_on_sigterm, load_params, worker_pool
from pepperlift.reward.classifier import predict_logits, save_model, scores, success_probability, train
from pepperlift.core.dataset import DatasetError, Split, load_split, read_index
from pepperlift.core.host import timing_file, write_timing
from pepperlift.core.io import staged_folder, write_json
from pepperlift.capture.mining import audit
from pepperlift.reward.model import choose_classifier, classifier_runs

MINED = ROOT / "data" / "mined"
OUT = ROOT / "models" / "classifier_round2"


def _audit(job):
    return audit(*job)


def main() -> None:
    argparse.ArgumentParser(description=__doc__).parse_args()  # only --help: the stage reads params.yaml
    params = load_params()
    exit_cleanly_on_sigterm()
    cfg = params.classifier
    runs = classifier_runs(ROOT / "metrics" / "classifier", cfg.epochs, cfg.batch_sizes)
    chosen = choose_classifier(runs)
    epochs, batch_size = runs[chosen]["config"]["epochs"], runs[chosen]["config"]["batch_size"]
    size, source = (cfg.width, cfg.height), (params.camera.width, params.camera.height)
    mined_sessions = sorted(int(p.name.split("_")[1]) for p in MINED.glob("session_*") if read_index(p))
    try:
        splits = {name: load_split(ROOT / "data" / "capture", sessions, source, size) for name, sessions in
                  (("train", cfg.train_sessions), ("val", cfg.val_sessions), ("test", cfg.test_sessions))}
        if mined_sessions:
            splits["mined"] = load_split(MINED, mined_sessions, source, size)
    except DatasetError as error:
        print(f"error: {error}", file=sys.stderr)
        raise SystemExit(2) from None

    outputs = [ROOT / "metrics" / "classifier_round2.json", timing_file(ROOT, "classifier_round2")]
    with all_or_nothing([OUT], outputs):
        with staged_folder(OUT) as staging:
            if "mined" in splits:
                train_split = Split(np.concatenate([splits["train"].images, splits["mined"].images]),
                                    np.concatenate([splits["train"].labels, splits["mined"].labels]),
                                    splits["train"].files + splits["mined"].files)
                model, _, seconds = train(train_split, splits["val"], size, epochs, batch_size, cfg.learning_rate,
                                          params.seed)
                save_model(model, staging / "model.keras")
                results = {split: scores(data.labels, success_probability(predict_logits(model, data.images)))
                           for split, data in splits.items()}
            else:
                shutil.copyfile(ROOT / "models" / "classifier" / chosen / "model.keras", staging / "model.keras")
                seconds, results = 0.0, {split: runs[chosen][split] for split in ("train", "val", "test")}
            audits = {}
            if params.mining.audit_episodes:
                jobs = [(params, path, params.mining.audit_episodes) for path in
                        (ROOT / "models" / "classifier" / chosen / "model.keras", staging / "model.keras")]
                with worker_pool(2) as pool:
                    audits = dict(zip(("round1", "round2"), pool.map(_audit, jobs)))
        write_json(ROOT / "metrics" / "classifier_round2.json", {
            "config": {"name": chosen, "epochs": epochs, "batch_size": batch_size, "learning_rate": cfg.learning_rate},
            "mined_frames": int(len(splits["mined"].labels)) if "mined" in splits else 0,
            "round1": {"val": runs[chosen]["val"], "test": runs[chosen]["test"], "audit": audits.get("round1")},
            "round2": {**results, "audit": audits.get("round2")},
        })
        write_timing(ROOT, "classifier_round2", {"train_seconds": round(seconds, 1)})
    summary = ", ".join(f"{name} {a['false_positives']}/{a['frames_scored']} FP" for name, a in audits.items())
    print(f"round 2 of {chosen}: val {results['val']['accuracy']:.4f}, test {results['test']['accuracy']:.4f}; "
          f"search audit: {summary or 'off'}")


if __name__ == "__main__":
    main()

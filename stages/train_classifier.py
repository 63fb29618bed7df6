"""Stage train_classifier (a DVC matrix cell): train one (epochs, batch size) configuration.

Writes models/classifier/<name>/model.keras, metrics/classifier/<name>.json (train/val/test
accuracy, precision, recall, confusion) and reports/classifier/<name>/ (dvclive curves).
"""

from __future__ import annotations

import argparse
import sys

from common import ROOT, all_or_nothing, exit_cleanly_on_sigterm, load_params
from pepperlift.reward.classifier import predict_logits, save_model, scores, success_probability, train
from pepperlift.core.dataset import DatasetError, load_split
from pepperlift.core.host import timing_file, write_timing
from pepperlift.core.io import staged_folder, write_json


def config_name(epochs: int, batch_size: int) -> str:
    return f"e{epochs}-b{batch_size}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--epochs", type=int, required=True)
    parser.add_argument("--batch-size", type=int, required=True)
    args = parser.parse_args()
    params = load_params()
    cfg = params.classifier
    if args.epochs not in cfg.epochs or args.batch_size not in cfg.batch_sizes:
        print(f"error: --epochs {args.epochs} --batch-size {args.batch_size} is not in the grid "
              f"classifier.epochs={list(cfg.epochs)} x classifier.batch_sizes={list(cfg.batch_sizes)}",
              file=sys.stderr)
        raise SystemExit(2)
    exit_cleanly_on_sigterm()
    size, source = (cfg.width, cfg.height), (params.camera.width, params.camera.height)
    capture_dir = ROOT / "data" / "capture"
    try:
        splits = {name: load_split(capture_dir, sessions, source, size) for name, sessions in
                  (("train", cfg.train_sessions), ("val", cfg.val_sessions), ("test", cfg.test_sessions))}
    except DatasetError as error:
        print(f"error: {error}", file=sys.stderr)
        raise SystemExit(2) from None

    from dvclive import Live

    name = config_name(args.epochs, args.batch_size)
    model_dir = ROOT / "models" / "classifier" / name
    live_dir = ROOT / "reports" / "classifier" / name
    metrics = ROOT / "metrics" / "classifier" / f"{name}.json"
    with all_or_nothing([model_dir, live_dir], [metrics, timing_file(ROOT, f"classifier/{name}")]):
        with staged_folder(live_dir) as live_staging, staged_folder(model_dir) as model_staging:
            with Live(dir=str(live_staging), save_dvc_exp=False, dvcyaml=None, report=None) as live:
                model, history, seconds = train(splits["train"], splits["val"], size, args.epochs, args.batch_size,
                                                cfg.learning_rate, params.seed, live)
            results = {split: scores(data.labels, success_probability(predict_logits(model, data.images)))
                       for split, data in splits.items()}
            save_model(model, model_staging / "model.keras")
        write_json(metrics, {
            "config": {"epochs": args.epochs, "batch_size": args.batch_size, "learning_rate": cfg.learning_rate},
            **results,
            "history": {key: [round(float(v), 6) for v in values] for key, values in history.items()},
        })
        write_timing(ROOT, f"classifier/{name}", {"train_seconds": round(seconds, 1)})
    print(f"{name}: val accuracy {results['val']['accuracy']:.4f}, test accuracy {results['test']['accuracy']:.4f}")


if __name__ == "__main__":
    main()

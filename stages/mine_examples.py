"""Stage mine_examples: hard frames for the second classifier round -> data/mined, metrics/mining.json.

The search (``pepperlift.capture.mining``) runs against the round-1 classifier chosen on validation, one
process per ``mining.workers`` shard; data/mined (``session_XX`` folders like a capture) is written
in a temporary folder and renamed into place when every shard is complete.
"""

from __future__ import annotations

import argparse
import time

from common import ROOT, all_or_nothing, exit_cleanly_on_sigterm, load_params, worker_pool
from pepperlift.core.io import staged_folder
from pepperlift.core.host import timing_file, write_timing
from pepperlift.core.io import write_json
from pepperlift.capture.mining import mine_shard
from pepperlift.reward.model import choose_classifier, classifier_runs

OUT = ROOT / "data" / "mined"


def _run(job):
    return mine_shard(*job)


def main() -> None:
    argparse.ArgumentParser(description=__doc__).parse_args()  # only --help: the stage reads params.yaml
    params = load_params()
    exit_cleanly_on_sigterm()
    cfg = params.classifier
    chosen = choose_classifier(classifier_runs(ROOT / "metrics" / "classifier", cfg.epochs, cfg.batch_sizes))
    model_path = ROOT / "models" / "classifier" / chosen / "model.keras"
    shards = min(params.mining.workers, max(1, params.mining.episodes))
    start = time.perf_counter()
    with all_or_nothing([OUT], [ROOT / "metrics" / "mining.json", timing_file(ROOT, "mining")]):
        with staged_folder(OUT) as staging:
            jobs = [(params, model_path, shard, staging / f"session_{shard:02d}") for shard in range(shards)]
            with worker_pool(shards) as pool:
                summaries = pool.map(_run, jobs)
        totals = {key: sum(s[key] for s in summaries) for key in ("frames_kept", "negative", "positive", "false_positives")}
        scored = params.mining.episodes * params.mining.steps
        write_json(ROOT / "metrics" / "mining.json", {
            "round1_classifier": chosen, "episodes": params.mining.episodes, "frames_scored": scored, **totals,
            "round1_false_positive_rate": round(totals["false_positives"] / scored, 6) if scored else 0.0,
            "shards": summaries,
        })
        write_timing(ROOT, "mining", {"seconds": round(time.perf_counter() - start, 1)})
    print(f"mined {totals['frames_kept']} frames scored >= {params.mining.min_probability} by {chosen} "
          f"({totals['false_positives']} false positives) from {scored} frames into {OUT}")


if __name__ == "__main__":
    main()

"""Stage ablation_revalidate (ablation/dvc.yaml, a matrix cell): a study cell's kept actor on more validation episodes.

Loads the actor that stage ablation_cell kept (models/ablation/<cell>) and plays ``revalidation.episodes``
(ablation/revalidation.yaml) deterministic episodes seeded ``ablation.validation_seed + k``, in the env the
cell was scored in, without retraining. The cell's own validation episodes are the first of them, and the
record says whether they came out the same. Writes metrics/ablation_revalidation/<cell>.json.
"""

from __future__ import annotations

import argparse
import json
import time

import yaml

from common import ROOT, all_or_nothing, exit_cleanly_on_sigterm, fail, load_params
from pepperlift.reporting.ablation import parse_revalidation
from pepperlift.core.artifacts import ArtifactError
from pepperlift.rl.env import EnvSettings
from pepperlift.rl.evaluation import summarize
from pepperlift.core.host import timing_file, write_timing
from pepperlift.core.io import write_json
from pepperlift.rl.spec import ALGORITHMS, grid_params
from pepperlift.rl.storage import load_policy
from pepperlift.rl.training import play

REVALIDATION = ROOT / "ablation" / "revalidation.yaml"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--setting", required=True)
    parser.add_argument("--algo", required=True, choices=sorted(ALGORITHMS))
    parser.add_argument("--seed", type=int, required=True)
    args = parser.parse_args()
    params = load_params(then=lambda base: grid_params(base, args.setting))
    cfg = params.ablation
    try:
        episodes, settings = parse_revalidation(yaml.safe_load(REVALIDATION.read_text()), list(cfg.run),
                                                cfg.validation_episodes)
    except (OSError, yaml.YAMLError, ValueError) as error:
        fail(error)
    if args.setting not in settings:
        fail(f"{REVALIDATION.relative_to(ROOT)}: revalidation.settings {settings} does not name {args.setting!r}")
    cell = f"{args.setting}-{args.algo}-{cfg.representation}-s{args.seed}"
    try:
        own = json.loads((ROOT / "metrics" / "ablation" / f"{cell}.json").read_text())["validation"]
    except (OSError, ValueError, KeyError) as error:
        fail(f"cell {cell} has no validation record to extend (run its ablation_cell stage first): {error}")
    exit_cleanly_on_sigterm()
    settings_env = EnvSettings.from_params(params, ROOT / "models" / "reward", reward_threads=1)
    try:
        model, manifest = load_policy(ROOT / "models" / "ablation" / cell)
        if manifest.get("algorithm") != args.algo:
            fail(f"models/ablation/{cell}: its manifest names algorithm {manifest.get('algorithm')!r}, not {args.algo!r}")
        start = time.perf_counter()
        played = play(model, settings_env, cfg.representation, ROOT / "models" / "representations" / cfg.representation,
                      1, cfg.validation_seed, episodes)
    except ArtifactError as error:
        fail(error)
    validation = summarize(played)
    first = summarize(played[:own["episodes"]])
    matches = all(first[key] == own[key] for key in ("episodes", "gt_success_rate", "predicted_success_rate",
                                                     "disagreement_rate", "avg_reward", "mean_episode_length"))
    record = ROOT / "metrics" / "ablation_revalidation" / f"{cell}.json"
    with all_or_nothing([], [record, timing_file(ROOT, f"ablation_revalidation/{cell}")]):
        write_json(record, {
            "cell": cell, "setting": args.setting, "algorithm": args.algo, "seed": args.seed,
            "validation": {"seed": cfg.validation_seed, **validation},
            "gt_failures": [e.seed for e in played if not e.gt_success],
            "disagreements": [e.seed for e in played if e.gt_success != e.ended_on_success],
            "matches_cell_validation": matches,
        })
        write_timing(ROOT, f"ablation_revalidation/{cell}", {"seconds": round(time.perf_counter() - start, 1)})
    print(f"{cell}: validation GT success {validation['gt_success_rate']:.3f} {validation['gt_success_ci95']} "
          f"(predicted {validation['predicted_success_rate']:.3f}, disagreement {validation['disagreement_rate']:.3f}) "
          f"over {validation['episodes']} episodes; its first {own['episodes']} "
          f"{'match' if matches else 'DIFFER FROM'} the cell's own")


if __name__ == "__main__":
    main()

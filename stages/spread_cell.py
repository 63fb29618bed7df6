"""Stage spread_cell (spread/dvc.yaml, a matrix cell): one spread x representation x algorithm x seed.

Trains the representation with the lever setting ``spread.setting`` (the grid's, or another) for ``spread.timesteps``
while each cube lies up to ``--spread`` m sideways of its place (``scene.cube_jitter_y``), the demonstrator aiming at
the true cube where ``spread.track_cube`` says so, then plays ``spread.episodes`` test episodes (seeds ``evaluation.seed + k``)
with the trained actor and, for a cell with demonstrations, with the actor right after them (``bc_only``: cloning,
no RL step; the very same episodes), and ``spread.validation_episodes`` validation episodes (seeds
``ablation.validation_seed + k``) with the trained actor: what a lever setting is chosen on. Writes
models/spread/<cell>/ (policy, cloned actor, episodes.csv),
metrics/spread/<cell>.json and its seconds and host in metrics/timing/spread/<cell>.json; <cell> is
``<spread>-<algo>-<representation>-s<seed>``.
"""

from __future__ import annotations

import argparse
import time

from common import ROOT, all_or_nothing, exit_cleanly_on_sigterm, fail, load_params
from pepperlift.config.base import ConfigError
from pepperlift.core.host import timing_file, write_timing
from pepperlift.core.io import write_json
from pepperlift.rl.env import EnvSettings
from pepperlift.rl.evaluation import cell_figures, paired_gt, summarize
from pepperlift.rl.spec import spread_cell, spread_params
from pepperlift.rl.storage import CLONED_FILE, load_policy, policy_zip, save_policy
from pepperlift.rl.training import TIMING_KEYS, play, train_policy


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--spread", required=True, help="one of spread.spreads, as DVC writes it (0.03)")
    parser.add_argument("--algo", required=True)
    parser.add_argument("--representation", required=True)
    parser.add_argument("--seed", type=int, required=True)
    args = parser.parse_args()
    params = load_params()
    try:
        params = spread_params(params, args.spread)
        spec = spread_cell(params, args.algo, args.representation, args.seed)
    except ConfigError as error:
        fail(error)
    exit_cleanly_on_sigterm()
    study = params.spread
    cell = f"{args.spread}-{spec.name}"
    settings = EnvSettings.from_params(params, ROOT / "models" / "reward", reward_threads=1)
    resource = ROOT / "models" / "representations" / spec.representation
    model_dir = ROOT / "models" / "spread" / cell
    metrics = ROOT / "metrics" / "spread" / f"{cell}.json"
    cloned = {}
    with all_or_nothing([model_dir], [metrics, timing_file(ROOT, f"spread/{cell}")]):
        model, log, summary = train_policy(spec, settings, resource, progress=lambda steps, episodes: print(
            f"{cell}: {steps} steps, {episodes} episodes", flush=True),
            on_cloned=lambda cloned_model: cloned.update(zip=policy_zip(cloned_model)))
        save_policy(model, model_dir, spec, {"episodes.csv": log.csv()}, cloned=cloned.get("zip"))
        start = time.perf_counter()
        test_episodes = play(model, settings, spec.representation, resource, 1, params.evaluation.seed,
                             study.episodes)
        record = {"spread": float(args.spread), "track_cube": bool(spec.demo_aimer is not None),
                  **cell_figures(spec, summary["timesteps"], test_episodes)}
        if "zip" in cloned:  # the cloning-only control, on the very same test episodes
            actor, _ = load_policy(model_dir, file=CLONED_FILE)
            clone_episodes = play(actor, settings, spec.representation, resource, 1, params.evaluation.seed,
                                  record["episodes"])
            record["bc_only"] = {**summarize(clone_episodes), "paired": paired_gt(test_episodes, clone_episodes)}
        if study.validation_episodes:  # what a lever setting is chosen on: never the test episodes
            record["validation"] = {"seed": params.ablation.validation_seed, **summarize(
                play(model, settings, spec.representation, resource, 1, params.ablation.validation_seed,
                     study.validation_episodes))}
        record["train"] = {key: summary[key] for key in ("episodes", "gt_success_rate", "predicted_success_rate",
                                                         "gradient_updates")}
        record["demonstrations"] = summary["demonstrations"]
        if "interventions" in summary:  # a lever's, where it is on
            record["interventions"] = summary["interventions"]
        write_json(metrics, record)
        write_timing(ROOT, f"spread/{cell}", {**{key: summary[key] for key in TIMING_KEYS},
                                              "test_seconds": round(time.perf_counter() - start, 1)})
    print(f"{cell}: test GT success {record['gt_success_rate']:.3f} {record['gt_success_ci95']} over "
          f"{record['episodes']} episodes" + (f", cloning only {record['bc_only']['gt_success_rate']:.3f}"
                                               if "bc_only" in record else ""))


if __name__ == "__main__":
    main()

"""Stage ablation_cell (ablation/dvc.yaml, a matrix cell): one lever setting x algorithm x seed.

Trains ``ablation.representation`` for ``ablation.timesteps`` (or the setting's own
``policy.timesteps.<representation>``, the budget lever) with the setting's overrides merged over params, then plays ``ablation.validation_episodes`` deterministic validation episodes
(seeded ``ablation.validation_seed + k``, never the test seeds). Writes
models/ablation/<cell>/ (policy + episodes.csv), metrics/ablation/<cell>.json and its seconds and host in
metrics/timing/ablation/<cell>.json.
"""

from __future__ import annotations

import argparse
import dataclasses

from common import ROOT, all_or_nothing, exit_cleanly_on_sigterm, load_params
from pepperlift.rl.env import EnvSettings
from pepperlift.rl.evaluation import summarize
from pepperlift.core.host import timing_file, write_timing
from pepperlift.core.io import write_json
from pepperlift.rl.spec import ALGORITHMS, TrainSpec, grid_params
from pepperlift.rl.storage import save_policy
from pepperlift.rl.training import TIMING_KEYS, first_gt_success, play, train_policy


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--setting", required=True)
    parser.add_argument("--algo", required=True, choices=sorted(ALGORITHMS))
    parser.add_argument("--seed", type=int, required=True)
    args = parser.parse_args()
    params = load_params(then=lambda base: grid_params(base, args.setting))
    cfg = params.ablation
    exit_cleanly_on_sigterm()
    # The budget is ablation.timesteps, unless the setting is a budget lever (policy.timesteps.<representation>).
    timesteps = cfg.settings[args.setting].get("policy", {}).get("timesteps", {}).get(cfg.representation,
                                                                                       cfg.timesteps)
    spec = dataclasses.replace(TrainSpec.from_params(params, args.algo, cfg.representation, args.seed),
                               timesteps=timesteps)
    cell = f"{args.setting}-{spec.name}"
    settings = EnvSettings.from_params(params, ROOT / "models" / "reward", reward_threads=1)
    resource = ROOT / "models" / "representations" / cfg.representation
    model_dir = ROOT / "models" / "ablation" / cell
    metrics = ROOT / "metrics" / "ablation" / f"{cell}.json"
    with all_or_nothing([model_dir], [metrics, timing_file(ROOT, f"ablation/{cell}")]):
        model, log, summary = train_policy(spec, settings, resource, progress=lambda steps, episodes: print(
            f"{cell}: {steps} steps, {episodes} episodes", flush=True))
        save_policy(model, model_dir, spec, {"episodes.csv": log.csv()})
        episodes = play(model, settings, cfg.representation, resource, 1, cfg.validation_seed,
                        cfg.validation_episodes)
        validation = summarize(episodes)
        write_json(metrics, {
            "cell": cell, "setting": args.setting, "overrides": cfg.settings[args.setting],
            "algorithm": args.algo, "seed": args.seed, "timesteps": summary["timesteps"],
            "deviations": summary["deviations"],
            "train": {key: summary[key] for key in ("episodes", "gt_success_rate", "predicted_success_rate",
                                                    "mean_episode_reward", "mean_episode_length")},
            "first_gt_success_step": first_gt_success(log.episodes),
            "demonstrations": summary["demonstrations"], "selection": summary["selection"],
            **{key: summary[key] for key in ("interventions",) if key in summary},  # a lever's, where it is on
            "gradient_updates": summary["gradient_updates"],
            "validation": {"seed": cfg.validation_seed, **validation},
        })
        write_timing(ROOT, f"ablation/{cell}", {key: summary[key] for key in TIMING_KEYS})
    print(f"{cell}: validation GT success {validation['gt_success_rate']:.3f} "
          f"(predicted {validation['predicted_success_rate']:.3f}) over {validation['episodes']} episodes; "
          f"training GT {summary['gt_success_rate']:.3f}, first at step {first_gt_success(log.episodes)}, "
          f"{summary['train_seconds']} s")


if __name__ == "__main__":
    main()

"""Stage train_policy (a DVC matrix cell): train one algorithm x representation x seed policy.

Writes models/policies/<cell>/ (policy.zip, and cloned.zip for a cell with demonstrations: the model after them,
before any RL step; sha256 manifest; episodes.csv),
metrics/policies/<cell>.json (budget, protocol deviations, training success),
metrics/timing/policies/<cell>.json (its seconds and host) and reports/policies/<cell>/ (dvclive training curves).
"""

from __future__ import annotations

import shutil

from common import ROOT, all_or_nothing, exit_cleanly_on_sigterm, load_cell
from pepperlift.rl.env import EnvSettings
from pepperlift.core.host import timing_file, write_timing
from pepperlift.core.io import staged_folder, write_json
from pepperlift.rl.spec import grid_cell, grid_params
from pepperlift.rl.storage import policy_zip, save_policy
from pepperlift.rl.training import TIMING_KEYS, train_policy


def main() -> None:
    params, spec = load_cell(__doc__, grid_params, grid_cell)
    exit_cleanly_on_sigterm()
    settings = EnvSettings.from_params(params, ROOT / "models" / "reward", reward_threads=1)
    resource = ROOT / "models" / "representations" / spec.representation
    model_dir = ROOT / "models" / "policies" / spec.name
    live_dir = ROOT / "reports" / "policies" / spec.name
    metrics = ROOT / "metrics" / "policies" / f"{spec.name}.json"
    for leftover in live_dir.parent.glob(f".{spec.name}.*"):  # a killed (SIGKILL) run's staging folder
        shutil.rmtree(leftover, ignore_errors=True)
    from dvclive import Live

    timing = timing_file(ROOT, f"policies/{spec.name}")
    cloned = {}
    with all_or_nothing([model_dir, live_dir], [metrics, timing]):
        with staged_folder(live_dir) as staging:
            with Live(dir=str(staging), save_dvc_exp=False, dvcyaml=None, report=None) as live:
                model, log, summary = train_policy(spec, settings, resource, live,
                                                   progress=lambda steps, episodes: print(
                                                       f"{spec.name}: {steps} steps, {episodes} episodes", flush=True),
                                                   on_cloned=lambda cloned_model: cloned.update(
                                                       zip=policy_zip(cloned_model)))
            save_policy(model, model_dir, spec, {"episodes.csv": log.csv()}, cloned=cloned.get("zip"))
        write_json(metrics, {key: value for key, value in summary.items() if key not in TIMING_KEYS})
        write_timing(ROOT, f"policies/{spec.name}", {key: summary[key] for key in TIMING_KEYS})
    print(f"{spec.name}: {summary['timesteps']} steps in {summary['train_seconds']} s, "
          f"{summary['episodes']} episodes, GT success {summary['gt_success_rate']:.3f}")


if __name__ == "__main__":
    main()

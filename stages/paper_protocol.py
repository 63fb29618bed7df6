"""Stage paper_protocol (a DVC matrix cell): the paper's protocol beside one cell of the grid.

Trains the cell's algorithm x representation x seed with the lever setting ``policy.paper_protocol.setting``
(``sb3_defaults``: SB3's defaults, no demonstrations, the last actor kept) at the grid's budget for that
representation, then plays the grid's test episodes (``evaluation.seed + k``, as evaluate_policy does): the
``paper_protocol`` control of Table 1. Writes models/paper_protocol/<cell>/ (policy + episodes.csv),
metrics/eval/paper_protocol/<cell>.json (the figures of metrics/eval/<cell>.json), reports/eval/paper_protocol/<cell>.csv
(one row per test episode) and its seconds and host in metrics/timing/eval/paper_protocol/<cell>.json.
"""

from __future__ import annotations

import argparse

from common import ROOT, all_or_nothing, exit_cleanly_on_sigterm, fail, load_params
from pepperlift.core.host import timing_file, write_timing
from pepperlift.core.io import atomic_write_bytes, write_json
from pepperlift.rl.env import EnvSettings
from pepperlift.rl.evaluation import cell_figures, episodes_csv
from pepperlift.rl.spec import TrainSpec, grid_params
from pepperlift.rl.storage import save_policy
from pepperlift.rl.training import TIMING_KEYS, play, train_policy


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--algo", required=True)
    parser.add_argument("--representation", required=True)
    parser.add_argument("--seed", type=int, required=True)
    args = parser.parse_args()
    params = load_params(then=lambda base: grid_params(base, base.policy.paper_protocol.setting))
    control = params.policy.paper_protocol
    for value, allowed, key in ((args.algo, params.policy.algorithms, "policy.algorithms"),
                                (args.representation, control.representations, "policy.paper_protocol.representations"),
                                (args.seed, control.seeds, "policy.paper_protocol.seeds")):
        if value not in allowed:
            fail(f"{value!r} is not in {key} {list(allowed)}")
    exit_cleanly_on_sigterm()
    spec = TrainSpec.from_params(params, args.algo, args.representation, args.seed)
    settings = EnvSettings.from_params(params, ROOT / "models" / "reward", reward_threads=1)
    resource = ROOT / "models" / "representations" / spec.representation
    model_dir = ROOT / "models" / "paper_protocol" / spec.name
    metrics = ROOT / "metrics" / "eval" / "paper_protocol" / f"{spec.name}.json"
    episodes_file = ROOT / "reports" / "eval" / "paper_protocol" / f"{spec.name}.csv"
    timing = timing_file(ROOT, f"eval/paper_protocol/{spec.name}")
    with all_or_nothing([model_dir], [metrics, episodes_file, timing]):
        model, log, summary = train_policy(spec, settings, resource, progress=lambda steps, episodes: print(
            f"paper protocol {spec.name}: {steps} steps, {episodes} episodes", flush=True))
        save_policy(model, model_dir, spec, {"episodes.csv": log.csv()})
        episodes = play(model, settings, spec.representation, resource, params.evaluation.timesteps,
                        params.evaluation.seed, params.evaluation.min_episodes[spec.representation])
        record = {**cell_figures(spec, summary["timesteps"], episodes), "setting": control.setting,
                  "train": {key: summary[key] for key in ("episodes", "gt_success_rate", "predicted_success_rate")}}
        atomic_write_bytes(episodes_file, episodes_csv(episodes))
        write_json(metrics, record)
        write_timing(ROOT, f"eval/paper_protocol/{spec.name}", {key: summary[key] for key in TIMING_KEYS})
    print(f"paper protocol {spec.name}: GT success {record['gt_success_rate']:.3f} {record['gt_success_ci95']} "
          f"(predicted {record['predicted_success_rate']:.3f}) over {record['episodes']} test episodes; "
          f"{summary['train_seconds']} s")


if __name__ == "__main__":
    main()

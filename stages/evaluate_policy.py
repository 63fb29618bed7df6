"""Stage evaluate_policy (a DVC matrix cell): test one trained policy with deterministic actions.

Writes metrics/eval/<cell>.json (the Table 1 figures, ground truth beside them; for a cell trained from
demonstrations also ``bc_only``, the same figures of its model right after them, before any RL step, on the same
test episodes) and
reports/eval/<cell>.csv (one row per test episode, for dvc plots); its seconds and host in
metrics/timing/eval/<cell>.json.
"""

from __future__ import annotations

import time

from common import ROOT, all_or_nothing, exit_cleanly_on_sigterm, fail, load_cell
from pepperlift.core.artifacts import ArtifactError
from pepperlift.rl.env import EnvSettings
from pepperlift.rl.evaluation import cell_figures, episodes_csv, evaluate, paired_gt, summarize
from pepperlift.core.host import timing_file, write_timing
from pepperlift.core.io import atomic_write_bytes, write_json
from pepperlift.rl.spec import grid_cell, grid_params
from pepperlift.rl.storage import CLONED_FILE, load_policy, load_trained_cell


def main() -> None:
    params, spec = load_cell(__doc__, grid_params, grid_cell)
    exit_cleanly_on_sigterm()
    settings = EnvSettings.from_params(params, ROOT / "models" / "reward", reward_threads=1)
    try:
        model, manifest, env = load_trained_cell(spec, settings, ROOT / "models" / "policies",
                                                 ROOT / "models" / "representations")
    except ArtifactError as error:
        fail(error)
    start = time.perf_counter()
    controls = {}
    try:
        episodes = evaluate(model, env, params.evaluation.timesteps, params.evaluation.seed,
                            params.evaluation.min_episodes[spec.representation])
        if CLONED_FILE in manifest["files"]:  # the behaviour-cloning-only control, on the very same episodes
            cloned, _ = load_policy(ROOT / "models" / "policies" / spec.name, file=CLONED_FILE)
            clone_episodes = evaluate(cloned, env, 1, params.evaluation.seed, len(episodes))
            controls["bc_only"] = {**summarize(clone_episodes), "paired": paired_gt(episodes, clone_episodes)}
    except ArtifactError as error:
        fail(error)
    finally:
        env.close()
    summary = {**cell_figures(spec, manifest["timesteps"], episodes), **controls}
    episodes_file = ROOT / "reports" / "eval" / f"{spec.name}.csv"
    metrics = ROOT / "metrics" / "eval" / f"{spec.name}.json"
    with all_or_nothing([], [episodes_file, metrics, timing_file(ROOT, f"eval/{spec.name}")]):
        atomic_write_bytes(episodes_file, episodes_csv(episodes))
        write_json(metrics, summary)
        write_timing(ROOT, f"eval/{spec.name}", {"seconds": round(time.perf_counter() - start, 1)})
    print(f"{spec.name}: avg reward {summary['avg_reward']:.3f}, avg task success {summary['avg_task_success_pct']:.2f} %,"
          f" GT success {summary['gt_success_rate']:.3f} over {summary['episodes']} episodes")


if __name__ == "__main__":
    main()

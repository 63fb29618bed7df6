"""Stage evaluate_scripted: the scripted demonstrator on the test episodes, the control beside every cell.

Plays the grasp of ``policy.setting`` (its aim and retries: what the demonstrations play) on the test episodes
(seeds ``evaluation.seed + k``: as many as the largest ``evaluation.min_episodes``, and at least
``evaluation.timesteps`` steps, so they are the first test episodes of every cell), clean and with the
demonstrations' noise ``policy.demonstrations.sigma``. It reads no observation: where a policy matches it, the
state taught it nothing more than the script. Writes metrics/scripted.json (``clean`` and ``noisy``: the Table 1
figures and the seeds that ground truth failed; both ``null`` with a ``reason`` where ``arm.action_mode`` has no
scripted grasp) and its seconds to metrics/timing/scripted.json.
"""

from __future__ import annotations

import argparse
import time

from common import ROOT, all_or_nothing, exit_cleanly_on_sigterm, load_params
from pepperlift.core.host import timing_file, write_timing
from pepperlift.core.io import write_json
from pepperlift.rl.demonstrations import GraspAimer, ScriptedDemonstrator
from pepperlift.rl.env import EnvSettings, make
from pepperlift.rl.evaluation import evaluate, summarize
from pepperlift.rl.spec import grid_params

SCRIPTED = ROOT / "metrics" / "scripted.json"


def main() -> None:
    argparse.ArgumentParser(description=__doc__).parse_args()  # only --help: the stage reads params.yaml
    params = load_params(then=grid_params)  # what the grid trains with (policy.setting)
    exit_cleanly_on_sigterm()
    demos = params.policy.demonstrations
    episodes = max(params.evaluation.min_episodes.values())
    record = {"setting": params.policy.setting, "seed": params.evaluation.seed, "sigma": demos.sigma}
    try:
        aimer = GraspAimer(params.demo, params.arm, demos.aim, params.env.action_margin)
        cycle = aimer.cycle()
    except ValueError as error:
        record.update(clean=None, noisy=None, reason=str(error))
        with all_or_nothing([], [SCRIPTED, timing_file(ROOT, "scripted")]):
            write_json(SCRIPTED, record)
            write_timing(ROOT, "scripted", {"seconds": 0.0})
        print(f"scripted control: none ({error})")
        return
    start = time.perf_counter()
    env = make(EnvSettings.from_params(params, ROOT / "models" / "reward", reward_threads=1))
    try:
        for name, sigma in (("clean", 0.0), ("noisy", demos.sigma)):
            played = evaluate(ScriptedDemonstrator(cycle, sigma, params.seed, aimer, env), env,
                              params.evaluation.timesteps,
                              params.evaluation.seed, episodes)
            record[name] = {**summarize(played), "gt_failures": [e.seed for e in played if not e.gt_success]}
            print(f"scripted {name} (sigma {sigma:g}): GT success {record[name]['gt_success_rate']:.3f} "
                  f"{record[name]['gt_success_ci95']} over {record[name]['episodes']} episodes")
    finally:
        env.close()
    record["cycle"] = cycle
    with all_or_nothing([], [SCRIPTED, timing_file(ROOT, "scripted")]):
        write_json(SCRIPTED, record)
        write_timing(ROOT, "scripted", {"seconds": round(time.perf_counter() - start, 1)})


if __name__ == "__main__":
    main()

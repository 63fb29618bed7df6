"""Stage spread_scripted (spread/dvc.yaml, one per spread): the scripted demonstrator on the spread's test episodes.

The controls of the spread study: with each cube up to ``--spread`` m sideways (``scene.cube_jitter_y``), the grasp
of ``spread.setting`` (its aim and retries) on the first ``spread.episodes`` test episodes (seeds
``evaluation.seed + k``, those of every spread cell): open loop (``open_loop``: the grasp of the nominal cube, what
a state without the cube's position can learn at best), aimed at the true cube (``tracked``: what the demonstrations
play when ``spread.track_cube`` is on) and that with the demonstrations' noise (``tracked_noisy``). It reads no
observation. Writes metrics/spread_scripted/<spread>.json (each ``null`` with a ``reason`` where ``arm.action_mode``
has no scripted grasp) and its seconds to metrics/timing/spread_scripted/<spread>.json.
"""

from __future__ import annotations

import argparse
import time

from common import ROOT, all_or_nothing, exit_cleanly_on_sigterm, fail, load_params
from pepperlift.config.base import ConfigError
from pepperlift.core.host import timing_file, write_timing
from pepperlift.core.io import write_json
from pepperlift.rl.demonstrations import GraspAimer, ScriptedDemonstrator
from pepperlift.rl.env import EnvSettings, make
from pepperlift.rl.evaluation import evaluate, summarize
from pepperlift.rl.spec import spread_params

VARIANTS = ("open_loop", "tracked", "tracked_noisy")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--spread", required=True, help="one of spread.spreads, as DVC writes it (0.03)")
    args = parser.parse_args()
    params = load_params()
    try:
        params = spread_params(params, args.spread)
    except ConfigError as error:
        fail(error)
    exit_cleanly_on_sigterm()
    demos, study = params.policy.demonstrations, params.spread
    record = {"spread": float(args.spread), "setting": params.spread.setting, "seed": params.evaluation.seed,
              "sigma": demos.sigma}
    outputs = [ROOT / "metrics" / "spread_scripted" / f"{args.spread}.json",
               timing_file(ROOT, f"spread_scripted/{args.spread}")]
    start = time.perf_counter()
    aimers = {"open_loop": GraspAimer(params.demo, params.arm, demos.aim.model_copy(update={"track_cube": False}),
                                      params.env.action_margin),
              "tracked": GraspAimer(params.demo, params.arm, demos.aim.model_copy(update={"track_cube": True}),
                                    params.env.action_margin)}
    try:
        nominal = aimers["open_loop"].cycle()
    except ValueError as error:
        record.update({variant: None for variant in VARIANTS}, reason=str(error))
        nominal = None
    if nominal is not None:
        env = make(EnvSettings.from_params(params, ROOT / "models" / "reward", reward_threads=1))
        try:
            for variant, aimer, sigma in (("open_loop", aimers["open_loop"], 0.0), ("tracked", aimers["tracked"], 0.0),
                                          ("tracked_noisy", aimers["tracked"], demos.sigma)):
                played = evaluate(ScriptedDemonstrator(nominal, sigma, params.seed, aimer, env), env, 1,
                                  params.evaluation.seed, study.episodes)
                record[variant] = {**summarize(played), "gt_failures": [e.seed for e in played if not e.gt_success]}
                print(f"spread {args.spread}, scripted {variant}: GT success {record[variant]['gt_success_rate']:.3f} "
                      f"{record[variant]['gt_success_ci95']} over {record[variant]['episodes']} episodes", flush=True)
        finally:
            env.close()
    with all_or_nothing([], outputs):
        write_json(outputs[0], record)
        write_timing(ROOT, f"spread_scripted/{args.spread}", {"seconds": round(time.perf_counter() - start, 1)})


if __name__ == "__main__":
    main()

"""The scripted grasp on validation resets with the cubes spread sideways: aimed at the true cube or open loop.

What the spread study's demonstrator can show before any policy trains (docs/spread.md): the grid's lever setting
(``policy.setting``: its grasp, aim and retries) played clean, or with ``--sigma`` noise, on the first ``--episodes``
validation resets (seeds ``ablation.validation_seed + k``, never the test ones) with ``scene.cube_jitter_y`` at
``--spread`` and ``scene.cube_jitter_xy`` at ``--ahead``. Needs models/reward (`dvc repro export_reward`).

    python probes/spread_grasp.py --spread 0.05 [--open-loop] [--ahead 0.01] [--episodes 100] [--sigma 0]

Prints one JSON line: GT success with its 95 % Wilson interval, predicted success, env steps and seconds.
"""

from __future__ import annotations

import argparse
import json
import time

from _shared import ROOT, load_params
from pepperlift.config.base import ConfigError
from pepperlift.config.params import with_overrides
from pepperlift.rl.demonstrations import GraspAimer, ScriptedDemonstrator
from pepperlift.rl.env import EnvSettings, make
from pepperlift.rl.evaluation import evaluate, summarize
from pepperlift.rl.spec import grid_params


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--spread", type=float, required=True, help="scene.cube_jitter_y (m)")
    parser.add_argument("--ahead", type=float, default=0.01, help="scene.cube_jitter_xy (m, default 0.01)")
    parser.add_argument("--open-loop", action="store_true", help="the nominal cube's grasp (default: aimed)")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--sigma", type=float, default=0.0, help="noise on each command (default 0: clean)")
    args = parser.parse_args()
    if args.episodes < 1 or args.sigma < 0:
        parser.error("--episodes must be >= 1 and --sigma >= 0")
    base = load_params(grid_params)
    try:
        params = with_overrides(base, {"scene": {"cube_jitter_xy": args.ahead, "cube_jitter_y": args.spread},
                                       "policy": {"demonstrations": {"aim": {"track_cube": not args.open_loop}}}},
                                source="params.yaml + probe arguments")
    except ConfigError as error:
        parser.exit(2, f"error: {error}\n")
    aimer = GraspAimer(params.demo, params.arm, params.policy.demonstrations.aim, params.env.action_margin)
    env = make(EnvSettings.from_params(params, ROOT / "models" / "reward"))
    start = time.perf_counter()
    try:
        played = evaluate(ScriptedDemonstrator(aimer.cycle(), args.sigma, params.seed, aimer, env), env, 1,
                          params.ablation.validation_seed, args.episodes)
    finally:
        env.close()
    figures = summarize(played)
    print(json.dumps({"spread": args.spread, "ahead": args.ahead, "aimed": not args.open_loop, "sigma": args.sigma,
                      **{key: figures[key] for key in ("episodes", "gt_success_rate", "gt_success_ci95",
                                                       "predicted_success_rate", "timesteps")},
                      "seconds": round(time.perf_counter() - start, 1)}))


if __name__ == "__main__":
    main()

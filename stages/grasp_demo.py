"""Stage grasp_demo: the scripted grab-and-lift, its filmstrips and its measured success rate.

Also a small CLI: `python stages/grasp_demo.py --seed 7 --out /tmp/film.png [--miss]`
runs one scripted episode and writes only its filmstrip.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from common import ROOT, all_or_nothing, exit_cleanly_on_sigterm, load_params
from pepperlift.sim.demo import filmstrip, run_grab_and_lift
from pepperlift.core.host import timing_file, write_timing
from pepperlift.core.io import write_json, write_png
from pepperlift.sim.scene import GrabLiftScene


def episode_summary(frames) -> dict:
    lift = max(c.bottom_z - f.state.table_top_z for f in frames for c in f.state.cubes)
    return {"success": frames[-1].success, "success_per_frame": [f.success for f in frames],
            "max_cube_lift_m": round(max(lift, 0.0), 4)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--seed", type=int, help="run one episode with this seed and write only --out")
    parser.add_argument("--miss", action="store_true", help="the deliberate miss (shoulder roll offset)")
    parser.add_argument("--out", default=str(ROOT / "reports" / "grasp_filmstrip.png"))
    args = parser.parse_args()
    params = load_params()
    exit_cleanly_on_sigterm()
    with GrabLiftScene(params.scene, params.camera, params.arm, params.grasp) as scene:
        if args.seed is not None:
            frames = run_grab_and_lift(scene, params.demo, np.random.default_rng(args.seed), miss=args.miss)
            write_png(args.out, filmstrip(frames))
            print(f"wrote {args.out}; ground-truth success at the end: {frames[-1].success}")
            return
        start = time.perf_counter()
        grab = run_grab_and_lift(scene, params.demo, np.random.default_rng(params.seed))
        miss = run_grab_and_lift(scene, params.demo, np.random.default_rng(params.seed), miss=True)
        trials = [run_grab_and_lift(scene, params.demo, np.random.default_rng(params.seed + i))[-1].success
                  for i in range(params.demo.trials)]
        elapsed = time.perf_counter() - start
    grab_png, miss_png = ROOT / "reports" / "grasp_filmstrip.png", ROOT / "reports" / "grasp_miss_filmstrip.png"
    metrics = ROOT / "metrics" / "grasp_demo.json"
    with all_or_nothing([], [grab_png, miss_png, metrics, timing_file(ROOT, "grasp_demo")]):
        write_png(grab_png, filmstrip(grab))
        write_png(miss_png, filmstrip(miss))
        write_json(metrics, {
            "grab": episode_summary(grab),
            "deliberate_miss": episode_summary(miss),
            "scripted_success_rate": sum(trials) / len(trials),
            "scripted_trials": len(trials),
        })
        write_timing(ROOT, "grasp_demo", {"seconds": round(elapsed, 2)})
    print(f"grab success {grab[-1].success}, miss success {miss[-1].success}, "
          f"scripted success rate {sum(trials)}/{len(trials)}")


if __name__ == "__main__":
    main()

"""Benchmark the simulator: physics step, render at three resolutions, one RL-sized action.

Run: `make bench` (or `.venv/bin/python benchmarks/sim_bench.py [--repeats N]`).
Prints a table and writes metrics/benchmark_sim.json. Target: one action + 160x120 render <= 40 ms.
Also times one action with and without `scene.fixed_unused_joints` (Pepper's 30 joints the task
never moves fixed in a derived URDF, or qiBullet's full model), alternating twice, since the
host's speed drifts.
"""

from __future__ import annotations

import argparse
import os
import platform
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent

from pepperlift.core import numerics  # noqa: E402

numerics.pin()  # before TensorFlow, torch or MKL load, as every stage does

from pepperlift.config.params import read_params  # noqa: E402
from pepperlift.core.io import write_json  # noqa: E402
from pepperlift.sim.scene import GrabLiftScene  # noqa: E402
from pepperlift.core.timing import timed_ms  # noqa: E402

RESOLUTIONS = ((320, 240), (160, 120), (80, 60))
TARGET_ACTION_MS = 40.0


def action_by_model(params, repeats: int, rounds: int = 2) -> dict:
    """p50 ms of one action on the fixed-joint model and on the full model, in alternating rounds."""
    out: dict[str, list[float]] = {"fixed_unused_joints": [], "full_model": []}
    for _ in range(rounds):
        for key, fixed in (("fixed_unused_joints", True), ("full_model", False)):
            scene_config = params.scene.model_copy(update={"fixed_unused_joints": fixed})
            rng = np.random.default_rng(params.seed)
            with GrabLiftScene(scene_config, params.camera, params.arm, params.grasp) as scene:
                scene.reset(rng)
                moves = iter(rng.uniform(-1, 1, size=(repeats + 1, 4)))
                out[key].append(timed_ms(lambda: scene.act(next(moves)), repeats)["p50_ms"])
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=100)
    parser.add_argument("--out", type=Path, default=ROOT / "metrics" / "benchmark_sim.json")
    args = parser.parse_args()
    params = read_params(ROOT / "params.yaml")
    rng = np.random.default_rng(params.seed)
    with GrabLiftScene(params.scene, params.camera, params.arm, params.grasp) as scene:
        scene.reset(rng)
        commands = rng.uniform(-1, 1, size=(args.repeats * 4, 4))
        moves = iter(commands)

        def physics_step():
            scene.sim.step(1)

        scene.arm.drive(scene.arm.command_to_angles(commands[0]))
        results = {"physics_step": timed_ms(physics_step, args.repeats * 5)}
        for width, height in RESOLUTIONS:
            results[f"render_{width}x{height}"] = timed_ms(lambda: scene.render(width, height), args.repeats)
        results["action"] = timed_ms(lambda: scene.act(next(moves)), args.repeats)
        for width, height in RESOLUTIONS[:2]:
            results[f"action_plus_render_{width}x{height}"] = timed_ms(
                lambda: (scene.act(next(moves)), scene.render(width, height)), args.repeats)
        steps = scene.steps_per_action
    by_model = action_by_model(params, args.repeats)
    report = {
        "command": "python benchmarks/sim_bench.py --repeats %d" % args.repeats,
        "profile": params.profile,
        "physics_hz": params.scene.physics_hz,
        "steps_per_action": steps,
        "arm_only_collisions": params.scene.arm_only_collisions,
        "fixed_unused_joints": params.scene.fixed_unused_joints,
        "action_p50_ms_by_model": by_model,
        "target_action_plus_render_160x120_ms": TARGET_ACTION_MS,
        "meets_target": results["action_plus_render_160x120"]["p50_ms"] <= TARGET_ACTION_MS,
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version(), "platform": platform.platform()},
        "timings": results,
    }
    write_json(args.out, report)
    print(f"{'what':32s} {'p50 ms':>9s} {'p95 ms':>9s}")
    for name, figures in results.items():
        print(f"{name:32s} {figures['p50_ms']:9.2f} {figures['p95_ms']:9.2f}")
    print(f"one action, p50 ms per round: fixed unused joints {by_model['fixed_unused_joints']}, "
          f"full model {by_model['full_model']}")
    print(f"{steps} physics steps per action; target action + 160x120 render <= {TARGET_ACTION_MS} ms: "
          f"{'met' if report['meets_target'] else 'NOT met'}; wrote {args.out}")


if __name__ == "__main__":
    main()

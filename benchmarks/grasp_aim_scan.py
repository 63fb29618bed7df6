"""Where should the demonstrated grasp close? A scan of ``policy.demonstrations.aim`` on validation resets.

Plays the demo's grasp (descend open, close, lift and show; ``reach`` actions) open loop with each
shoulder roll x show pose given, on the validation resets (``ablation.validation_seed + k``, never the
test seeds), and records the ground-truth success, the predicted success (the reward model ended the
episode) and, for each failed reset, the cube's jitter (dx, dy in cm, yaw in rad). ``--retry`` repeats
the three commands until the episode ends (what the demonstrations play, without their noise).

    python benchmarks/grasp_aim_scan.py --rolls -0.00872665 -0.02 -0.03 --show=0.1,0.8,-0.3 --show=-0.1,0.6,-0.3 \
        [--episodes 40] [--retry]        # writes metrics/grasp_aim_scan[-retry].json
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "stages"))

from common import load_params  # noqa: E402
from pepperlift.config import DemonstrationAim  # noqa: E402
from pepperlift.demonstrations import grasp_cycle  # noqa: E402
from pepperlift.env import EnvSettings, make  # noqa: E402
from pepperlift.io import write_json  # noqa: E402


def _pose(text: str) -> tuple[float, float, float]:
    values = tuple(float(x) for x in text.split(","))
    if len(values) != 3:
        raise argparse.ArgumentTypeError(f"a show pose is pitch,elbow,roll (3 numbers), got {text!r}")
    return values


def play(env, commands, seed: int, retry: bool, max_steps: int, cube) -> tuple[bool, bool, list[float]]:
    """One reset: (GT success at some step, ended by the reward model, the cube's jitter)."""
    env.reset(seed=seed)
    offset = jitter(env, cube.name, cube.xy)
    gt = False
    for step in range(max_steps if retry else len(commands)):
        _, _, terminated, truncated, info = env.step(np.asarray(commands[step % len(commands)], np.float32))
        gt |= info["is_success"]
        if terminated or truncated:
            return gt, terminated, offset
    return gt, False, offset


def jitter(env, name: str, nominal) -> list[float]:
    """The cube's offset from its nominal pose after the reset: dx, dy (cm), yaw (rad)."""
    import pybullet

    position, orientation = env.unwrapped.scene.sim.pose(name)
    yaw = pybullet.getEulerFromQuaternion(orientation)[2]
    return [round(float(position[0] - nominal[0]) * 100, 2), round(float(position[1] - nominal[1]) * 100, 2),
            round(float(yaw), 2)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rolls", type=float, nargs="+", required=True, help="RShoulderRoll of the grasp (rad)")
    parser.add_argument("--show", type=_pose, action="append", required=True,
                        help="a show pose pitch,elbow,roll (rad); repeat for more (--show=-0.1,0.6,-0.3)")
    parser.add_argument("--episodes", type=int, default=40)
    parser.add_argument("--retry", action="store_true", help="repeat the grasp until the episode ends")
    args = parser.parse_args()
    params = load_params()
    base = EnvSettings.from_params(params, ROOT / "models" / "reward")
    arm = base.arm.model_copy(update={"action_mode": "reach"})
    env = make(EnvSettings(base.scene, base.camera, arm, base.grasp, base.env, base.reward_model, base.reward_runtime))
    cube = next(c for c in params.scene.cubes if c.name == params.demo.cube)
    seed0 = params.ablation.validation_seed
    rows = []
    try:
        for roll in args.rolls:
            for show in args.show:
                aim = DemonstrationAim(shoulder_roll=roll, show_pose=show)
                commands = grasp_cycle(params.demo, arm, aim)
                start = time.perf_counter()
                gt = predicted = 0
                failures = []
                for k in range(args.episodes):
                    success, ended, offset = play(env, commands, seed0 + k, args.retry,
                                                  params.env.max_episode_steps, cube)
                    gt, predicted = gt + success, predicted + ended
                    if not success:
                        failures.append({"k": k, "jitter": offset})
                rows.append({"shoulder_roll": roll, "show_pose": list(show), "gt_successes": gt,
                             "predicted_successes": predicted, "episodes": args.episodes, "failures": failures,
                             "seconds": round(time.perf_counter() - start, 1)})
                print(f"roll {roll:+.4f} show {show}: GT {gt}/{args.episodes}, predicted {predicted}/{args.episodes}; "
                      f"failed resets (dx, dy cm, yaw): {[f['jitter'] for f in failures]}", flush=True)
    finally:
        env.close()
    write_json(ROOT / "metrics" / f"grasp_aim_scan{'-retry' if args.retry else ''}.json",
               {"validation_seed": seed0, "retry": args.retry, "rows": rows})


if __name__ == "__main__":
    main()

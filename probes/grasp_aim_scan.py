"""Where should the demonstrated grasp close? A scan of ``policy.demonstrations.aim`` on validation resets.

Plays the demo's grasp (descend open, close, lift and show; ``reach`` actions) open loop with each
shoulder roll x show pose given, on the validation resets (``ablation.validation_seed + k``, never the
test seeds), and records the ground-truth success, the predicted success (the reward model ended the
episode) and, for each failed reset, the cube's jitter (dx, dy in cm, yaw in rad) and whether the cube
was ever lifted off the table in the hand with fewer contacts than the GT predicate needs. ``--retry`` repeats
the three commands until the episode ends (what the demonstrations play, without their noise);
``--retry-aim ROLL[,PITCH[,ELBOW]]`` (repeatable, with ``--retry``) aims the second, third, ... attempt
elsewhere (its shoulder roll and, optionally, the pitch it descends to and its elbow roll), cycling through the list
after the first attempt at the row's roll: can a retry that moves its grasp catch the cubes one
grasp misses?

    python probes/grasp_aim_scan.py --rolls -0.00872665 -0.02 -0.03 --show=0.1,0.8,-0.3 --show=-0.1,0.6,-0.3 \
        [--episodes 40] [--retry [--retry-aim=-0.065 --retry-aim=-0.00872665,0.5,0.05 ...]] [--out FILE]
                                         # writes metrics/grasp_aim_scan[-retry[-aims]].json or FILE
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np


from _shared import ROOT, in_hand_in_air, load_params
from pepperlift.config.learning import DemonstrationAim  # noqa: E402
from pepperlift.rl.demonstrations import grasp_cycle  # noqa: E402
from pepperlift.rl.env import EnvSettings, make  # noqa: E402
from pepperlift.core.io import write_json  # noqa: E402


def _pose(text: str) -> tuple[float, float, float]:
    values = tuple(float(x) for x in text.split(","))
    if len(values) != 3:
        raise argparse.ArgumentTypeError(f"a show pose is pitch,elbow,roll (3 numbers), got {text!r}")
    return values


def play(env, cycles, seed: int, retry: bool, max_steps: int, cube) -> tuple[bool, bool, list[float], int | None]:
    """One reset: (GT success at some step, ended by the reward model, the cube's jitter, the most hand
    contacts the cube had at a step where it was lifted off the table but not held by the GT predicate's
    contact count, or None). ``cycles``: the grasp's commands for each attempt (attempt a plays
    ``cycles[a % len(cycles)]``)."""
    env.reset(seed=seed)
    offset = jitter(env, cube.name, cube.xy)
    gt = False
    lifted_contacts = None
    length = len(cycles[0])
    for step in range(max_steps if retry else length):
        attempt, phase = divmod(step, length)
        _, _, terminated, truncated, info = env.step(np.asarray(cycles[attempt % len(cycles)][phase], np.float32))
        gt |= info["is_success"]
        lifted_contacts = _lifted_contacts(env, cube.name, lifted_contacts)
        if terminated or truncated:
            return gt, terminated, offset, lifted_contacts
    return gt, False, offset, lifted_contacts


def _lifted_contacts(env, name: str, so_far: int | None) -> int | None:
    """``so_far``, or the cube's hand contacts if it is now lifted, off the table and touched by the hand."""
    scene = env.unwrapped.scene
    state = scene.state()
    held = next(c for c in state.cubes if c.name == name)
    if not in_hand_in_air(held, state.table_top_z, scene.grasp):
        return so_far
    return max(held.hand_contacts, so_far or 0)


def _retry_aim(text: str) -> tuple[float, float | None, float | None]:
    values = tuple(float(x) for x in text.split(","))
    if len(values) not in (1, 2, 3):
        raise argparse.ArgumentTypeError(f"a retry aim is ROLL[,PITCH[,ELBOW]] (rad), got {text!r}")
    return values[0], *(values[1:] + (None, None))[:2]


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
    parser.add_argument("--retry-aim", type=_retry_aim, action="append", default=[],
                        help="ROLL[,PITCH[,ELBOW]] of a later attempt (rad); repeat for more (needs --retry)")
    parser.add_argument("--out", type=Path, help="where to write (default metrics/grasp_aim_scan[-retry[-aims]].json)")
    args = parser.parse_args()
    if args.retry_aim and not args.retry:
        parser.error("--retry-aim needs --retry")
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
                cycles = [grasp_cycle(params.demo, arm, DemonstrationAim(shoulder_roll=roll, show_pose=show),
                                      base.env.action_margin)]
                for retry_roll, retry_pitch, retry_elbow in args.retry_aim:
                    demo = params.demo.model_copy(update={
                        "grasp_pitch": params.demo.grasp_pitch if retry_pitch is None else retry_pitch,
                        "elbow_roll": params.demo.elbow_roll if retry_elbow is None else retry_elbow})
                    cycles.append(grasp_cycle(demo, arm, DemonstrationAim(shoulder_roll=retry_roll, show_pose=show),
                                              base.env.action_margin))
                start = time.perf_counter()
                gt = predicted = 0
                failures = []
                for k in range(args.episodes):
                    success, ended, offset, lifted_contacts = play(env, cycles, seed0 + k, args.retry,
                                                                   params.env.max_episode_steps, cube)
                    gt, predicted = gt + success, predicted + ended
                    if not success:  # lifted_contacts: in the air in the hand, fewer contacts than GT needs
                        failures.append({"k": k, "jitter": offset, "lifted_with_contacts": lifted_contacts})
                rows.append({"shoulder_roll": roll, "show_pose": list(show), "retry_aims": args.retry_aim,
                             "gt_successes": gt,
                             "predicted_successes": predicted, "episodes": args.episodes, "failures": failures,
                             "seconds": round(time.perf_counter() - start, 1)})
                in_air = sum(f["lifted_with_contacts"] is not None for f in failures)
                print(f"roll {roll:+.4f} show {show}: GT {gt}/{args.episodes}, predicted {predicted}/{args.episodes}; "
                      f"failed resets (dx, dy cm, yaw): {[f['jitter'] for f in failures]}; of them {in_air} lifted "
                      f"off the table in the hand with fewer than grasp.min_hand_contacts", flush=True)
    finally:
        env.close()
    suffix = ("-retry" if args.retry else "") + ("-aims" if args.retry_aim else "")
    write_json(args.out or ROOT / "metrics" / f"grasp_aim_scan{suffix}.json",
               {"validation_seed": seed0, "retry": args.retry, "rows": rows})


if __name__ == "__main__":
    main()

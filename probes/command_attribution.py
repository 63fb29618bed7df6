"""Which joint's offset costs a cloned actor its lifts? The first grasp attempt played open loop, joint by joint.

Before a lift every ``rewards15`` state is the same whatever the reset, so a policy's first attempt is one fixed
command sequence (``probes/policy_poses.py`` records it: the mean command at each step of the cycle, spread
≈ 1e-4). This plays, one attempt each (``OpenLoopPolicy``: the last command repeats, no retry), on the same
resets: the demonstrated cycle; the actor's mean commands; the actor's with the commands the cycle puts at the
action bounds (+-1) set to them; and the cycle with the actor's commands for one joint at a time (its offset
from the cycle on that joint alone). Writes
metrics/command_attribution/<poses file's name>.json with each row's GT and predicted success (``--only``
adds its rows to that file when it holds the same probe: setting, poses, seed and episodes; when it holds
another, it refuses before playing anything).

    python probes/command_attribution.py --setting demos \
        --poses metrics/policy_poses/demos-td3-rewards15-s1-test.json \
        [--episodes 200] [--validation] [--only actor_at_bounds ...]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np


from _shared import ROOT, first_seed, load_params
from pepperlift.rl.demonstrations import grasp_cycle  # noqa: E402
from pepperlift.rl.env import EnvSettings, make  # noqa: E402
from pepperlift.rl.evaluation import evaluate, summarize  # noqa: E402
from pepperlift.rl.probing import OpenLoopPolicy
from pepperlift.core.io import write_json  # noqa: E402
from pepperlift.core.joints import ARM_JOINTS  # noqa: E402
from pepperlift.rl.spec import grid_params  # noqa: E402
from pepperlift.rl.representations import wrap  # noqa: E402


def actor_commands(poses: dict, attempt: int) -> np.ndarray:
    """The actor's mean commands over the first ``attempt`` steps of its cycle, from a policy_poses record."""
    steps = poses["cycle_steps"][:attempt]
    if len(steps) < attempt or list(poses["joints"]) != list(ARM_JOINTS):
        raise ValueError(f"policy poses: need {attempt} cycle steps over joints {list(ARM_JOINTS)}, got "
                         f"{len(steps)} over {poses['joints']}")
    return np.array([step["mean"] for step in steps], dtype=np.float64)


def variants(cycle: np.ndarray, actor: np.ndarray) -> dict[str, np.ndarray]:
    """The demonstrated attempt, the actor's, the actor's with every command the cycle puts at a bound (+-1: a
    tanh actor only nears it) set to that bound, and the demonstrated one with the actor's commands on one joint."""
    at_bounds = np.abs(cycle) == 1.0
    rows = {"cycle": cycle, "actor": actor, "actor_at_bounds": np.where(at_bounds, cycle, actor)}
    for j, joint in enumerate(ARM_JOINTS):
        mixed = cycle.copy()
        mixed[:, j] = actor[:, j]
        rows[f"cycle_with_actor_{joint}"] = mixed
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--setting", required=True, help="the lever setting the actor trained with")
    parser.add_argument("--poses", type=Path, required=True, help="a probes/policy_poses.py record of the actor")
    parser.add_argument("--episodes", type=int, default=200)
    parser.add_argument("--validation", action="store_true",
                        help="on the validation resets (ablation.validation_seed + k) instead of the test ones")
    parser.add_argument("--only", nargs="+", help="play only these rows (names as in the output)")
    args = parser.parse_args()
    if args.episodes < 1:
        parser.error(f"--episodes must be at least 1, got {args.episodes}")
    if not args.poses.is_file():
        parser.error(f"--poses: no such file {args.poses}")
    params = load_params(then=lambda base: grid_params(base, args.setting))
    cycle = np.asarray(grasp_cycle(params.demo, params.arm, params.policy.demonstrations.aim,
                                   params.env.action_margin), dtype=np.float64)
    attempt = 3  # descend open, close, lift and show: the first attempt of grasp_angles
    try:
        actor = actor_commands(json.loads(args.poses.read_text()), attempt)
    except (ValueError, KeyError, json.JSONDecodeError) as error:
        parser.error(f"--poses {args.poses}: {error}")
    played = variants(cycle[:attempt], actor)
    unknown = sorted(set(args.only or ()) - set(played))
    if unknown:
        parser.error(f"--only: no rows {unknown}; the rows are {list(played)}")
    seed = first_seed(params, "validation" if args.validation else "test")
    out = ROOT / "metrics" / "command_attribution" / args.poses.name
    record = {"setting": args.setting, "poses": str(args.poses), "joints": list(ARM_JOINTS),
              ("validation_seed" if args.validation else "test_seed"): seed, "episodes": args.episodes}
    previous = json.loads(out.read_text()) if args.only and out.is_file() else {"rows": {}, **record}
    earlier = previous["rows"]
    if {key: previous.get(key) for key in record} != record:
        parser.error(f"--only: {out} holds another probe (setting, poses, seed or episodes differ); its rows would "
                     "be lost: run without --only, or with the same arguments")
    settings = EnvSettings.from_params(params, ROOT / "models" / "reward")
    env = wrap(make(settings), "rewards15", ROOT / "models" / "representations" / "rewards15")
    rows = {}
    try:
        for name, commands in played.items():
            if args.only and name not in args.only:
                continue
            start = time.perf_counter()
            policy = OpenLoopPolicy(commands.tolist(), pad=settings.env.reward_history_pad)
            summary = summarize(evaluate(policy, env, 1, seed, args.episodes))
            rows[name] = {"commands": np.round(commands, 6).tolist(),
                          "offset_from_cycle": np.round(commands - cycle[:attempt], 4).tolist(),
                          "gt_success_rate": summary["gt_success_rate"], "gt_success_ci95": summary["gt_success_ci95"],
                          "predicted_success_rate": summary["predicted_success_rate"],
                          "episodes": summary["episodes"], "seconds": round(time.perf_counter() - start, 1)}
            print(f"{name}: GT {summary['gt_success_rate']:.3f} {summary['gt_success_ci95']}, predicted "
                  f"{summary['predicted_success_rate']:.3f} over {summary['episodes']} episodes", flush=True)
    finally:
        env.close()
    write_json(out, {**record, "rows": {**earlier, **rows}})  # with --only, the earlier run's other rows stay


if __name__ == "__main__":
    main()

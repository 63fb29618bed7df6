"""The ceiling of a state without the cube's position: the scripted grasp played open loop.

The ``rewards15`` state tells a policy nothing about where the jittered cube lies, so the best it
can do without using the rewards is one fixed command sequence. This plays the demo's grasp as
such a sequence (``OpenLoopPolicy``) on the test episodes (seeds ``evaluation.seed + k``) in the
``reach`` and ``delta`` action modes and records the ground-truth success with its Wilson interval
and the predicted success (the sequence ends by showing the held cube to the camera).

    python benchmarks/open_loop_ceiling.py [--episodes 100]   # writes metrics/open_loop_ceiling.json
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "stages"))

from common import load_params  # noqa: E402
from pepperlift.env import EnvSettings, make  # noqa: E402
from pepperlift.evaluation import OpenLoopPolicy, evaluate, summarize  # noqa: E402
from pepperlift.io import write_json  # noqa: E402
from pepperlift.representations import wrap  # noqa: E402


#: The lift goes to a pose that turns the held cube into the camera's view (RShoulderPitch, RElbowRoll,
#: RShoulderRoll): straight up from the grasp the hand hides the cube, and a reward model that sees
#: no cube cannot pay for it (the capture keeps only success frames where the held cube is visible).
SHOW_POSE = (0.1, 0.8, -0.3)


def sequences(demo) -> dict[str, list[list[float]]]:
    """Per action mode: the demo's grasp, then the show pose, as commands (reach: joint angles; delta:
    velocities)."""
    pitch, elbow, roll = SHOW_POSE
    grasp = [[demo.grasp_pitch, demo.elbow_roll, demo.open_hand, demo.shoulder_roll],
             [demo.grasp_pitch, demo.elbow_roll, demo.closed_hand, demo.shoulder_roll],
             [pitch, elbow, demo.closed_hand, roll]]  # lift and show in one reach
    delta = ([[1, 0, 0, 0]] * 2 + [[0, 0, -1, 0]] * 2 + [[-1, 0, 0, 0]] * 4 + [[0, 1, 0, -1]] * 3
             + [[0, 1, 0, 0]] * 5 + [[0, 0, 0, 0]])
    return {"reach": grasp, "delta": delta}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--episodes", type=int, default=100)
    args = parser.parse_args()
    params = load_params()
    results = {"episodes": args.episodes, "seed": params.evaluation.seed, "modes": {}}
    for mode, commands in sequences(params.demo).items():
        base = EnvSettings.from_params(params, ROOT / "models" / "reward")
        settings = EnvSettings(base.scene, base.camera, base.arm.model_copy(update={"action_mode": mode}),
                               base.grasp, base.env, base.reward_model, base.reward_runtime)
        env = wrap(make(settings), "rewards15", ROOT / "models" / "representations" / "rewards15")
        arm = env.unwrapped.scene.arm
        policy = OpenLoopPolicy([arm.angles_to_command(c) for c in commands] if mode == "reach" else commands)
        start = time.perf_counter()
        try:
            summary = summarize(evaluate(policy, env, 1, params.evaluation.seed, args.episodes))
        finally:
            env.close()
        results["modes"][mode] = {**summary, "commands": commands, "seconds": round(time.perf_counter() - start, 1)}
        print(f"{mode}: GT success {summary['gt_success_rate']:.3f} {summary['gt_success_ci95']}, predicted "
              f"{summary['predicted_success_rate']:.3f}, disagreement {summary['disagreement_rate']:.3f} "
              f"over {summary['episodes']} episodes", flush=True)
    write_json(ROOT / "metrics" / "open_loop_ceiling.json", results)


if __name__ == "__main__":
    main()

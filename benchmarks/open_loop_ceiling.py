"""The ceiling of a state without the cube's position: the scripted grasp played open loop.

The ``rewards15`` state tells a policy nothing about where the jittered cube lies, so the best it
can do without using the rewards is one fixed command sequence. This plays the demo's grasp as
such a sequence (``OpenLoopPolicy``) on the test episodes (seeds ``evaluation.seed + k``) in the
``reach`` and ``delta`` action modes, and the reach grasp as a retry cycle (``reach_retry``: what the
demonstrations of ``policy.demonstrations`` play, without their noise), and records the ground-truth
success with its Wilson interval and the predicted success (the grasp ends by showing the held cube).

    python benchmarks/open_loop_ceiling.py [--episodes 100]   # writes metrics/open_loop_ceiling.json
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
from pepperlift.demonstrations import grasp_cycle  # noqa: E402
from pepperlift.env import EnvSettings, make  # noqa: E402
from pepperlift.evaluation import OpenLoopPolicy, evaluate, summarize  # noqa: E402
from pepperlift.io import write_json  # noqa: E402
from pepperlift.representations import wrap  # noqa: E402


class RetryCycle:
    """The demonstrator without noise: the grasp cycle, started again after a lift that did not end the
    episode (the step is counted from the history's padding at each reset)."""

    def __init__(self, commands, pad: float) -> None:
        self.commands, self.pad, self.step = [np.asarray(c, np.float32) for c in commands], np.float32(pad), 0

    def predict(self, observation, deterministic: bool = True):
        if np.sum(np.asarray(observation)[:-1] == self.pad) == len(observation) - 1:
            self.step = 0  # a fresh episode: all but the newest entry are padding
        command = self.commands[self.step % len(self.commands)]
        self.step += 1
        return command, None


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--episodes", type=int, default=100)
    args = parser.parse_args()
    params = load_params()
    results = {"episodes": args.episodes, "seed": params.evaluation.seed, "modes": {}}
    for name in ("reach", "delta", "reach_retry"):
        mode = name.removesuffix("_retry")
        base = EnvSettings.from_params(params, ROOT / "models" / "reward")
        arm = base.arm.model_copy(update={"action_mode": mode})
        settings = EnvSettings(base.scene, base.camera, arm, base.grasp, base.env, base.reward_model,
                               base.reward_runtime)
        env = wrap(make(settings), "rewards15", ROOT / "models" / "representations" / "rewards15")
        commands = grasp_cycle(params.demo, arm)  # the demo's grasp, lifted to a pose that shows the cube
        pad = base.env.reward_history_pad
        policy = RetryCycle(commands, pad) if name.endswith("_retry") else OpenLoopPolicy(commands, pad=pad)
        start = time.perf_counter()
        try:
            summary = summarize(evaluate(policy, env, 1, params.evaluation.seed, args.episodes))
        finally:
            env.close()
        results["modes"][name] = {**summary, "commands": commands, "seconds": round(time.perf_counter() - start, 1)}
        print(f"{name}: GT success {summary['gt_success_rate']:.3f} {summary['gt_success_ci95']}, predicted "
              f"{summary['predicted_success_rate']:.3f}, disagreement {summary['disagreement_rate']:.3f} "
              f"over {summary['episodes']} episodes", flush=True)
    write_json(ROOT / "metrics" / "open_loop_ceiling.json", results)


if __name__ == "__main__":
    main()

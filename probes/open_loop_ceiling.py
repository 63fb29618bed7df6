"""The ceiling of a state without the cube's position: the scripted grasp played open loop.

The ``rewards15`` state tells a policy nothing about where the jittered cube lies, so the best it
can do without using the rewards is one fixed command sequence. This plays the demo's grasp as
such a sequence (``OpenLoopPolicy``) on the test episodes (seeds ``evaluation.seed + k``) in the
``reach`` and ``delta`` action modes, and the reach grasp as a retry cycle (``reach_retry``: what the
demonstrations of ``policy.demonstrations`` play, without their noise), and records the ground-truth
success with its Wilson interval, the predicted success (the grasp ends by showing the held cube) and the
seeds of the episodes that ground truth failed (``gt_failures``).

    python probes/open_loop_ceiling.py [--episodes 100]   # writes metrics/open_loop_ceiling.json
    python probes/open_loop_ceiling.py --setting demos_aimed [--validation]
        # the grasp as that lever setting aims it (policy.demonstrations.aim), on the test or the validation
        # resets; writes metrics/open_loop_ceiling-<setting>[-validation].json
"""

from __future__ import annotations

import argparse
import time

import numpy as np


from _shared import ROOT, load_params
from pepperlift.rl.demonstrations import grasp_cycle  # noqa: E402
from pepperlift.rl.env import EnvSettings, make  # noqa: E402
from pepperlift.rl.evaluation import evaluate, summarize  # noqa: E402
from pepperlift.rl.probing import OpenLoopPolicy
from pepperlift.core.io import write_json  # noqa: E402
from pepperlift.rl.spec import grid_params  # noqa: E402
from pepperlift.rl.representations import wrap  # noqa: E402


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
    parser.add_argument("--setting", help="play the grasp as this lever setting (ablation.settings) aims it")
    parser.add_argument("--validation", action="store_true",
                        help="on the validation resets (ablation.validation_seed + k) instead of the test ones")
    args = parser.parse_args()
    params = load_params(then=(lambda base: grid_params(base, args.setting)) if args.setting else None)
    aim = params.policy.demonstrations.aim
    seed = params.ablation.validation_seed if args.validation else params.evaluation.seed
    results = {"episodes": args.episodes, "seed": seed, "setting": args.setting,
               "aim": aim.model_dump(mode="json", exclude_none=True), "modes": {}}
    aimed = bool(results["aim"])
    for name in ("reach", "reach_retry") if aimed else ("reach", "delta", "reach_retry"):
        mode = name.removesuffix("_retry")
        base = EnvSettings.from_params(params, ROOT / "models" / "reward")
        arm = base.arm.model_copy(update={"action_mode": mode})
        settings = EnvSettings(base.scene, base.camera, arm, base.grasp, base.env, base.reward_model,
                               base.reward_runtime)
        env = wrap(make(settings), "rewards15", ROOT / "models" / "representations" / "rewards15")
        # the demo's grasp, lifted to a pose that shows the cube
        commands = grasp_cycle(params.demo, arm, aim, base.env.action_margin)
        pad = base.env.reward_history_pad
        policy = RetryCycle(commands, pad) if name.endswith("_retry") else OpenLoopPolicy(commands, pad=pad)
        start = time.perf_counter()
        try:
            episodes = evaluate(policy, env, 1, seed, args.episodes)
        finally:
            env.close()
        summary = summarize(episodes)
        results["modes"][name] = {**summary, "gt_failures": [e.seed for e in episodes if not e.gt_success],
                                  "commands": commands, "seconds": round(time.perf_counter() - start, 1)}
        print(f"{name}: GT success {summary['gt_success_rate']:.3f} {summary['gt_success_ci95']}, predicted "
              f"{summary['predicted_success_rate']:.3f}, disagreement {summary['disagreement_rate']:.3f} "
              f"over {summary['episodes']} episodes", flush=True)
    suffix = (f"-{args.setting}" if args.setting else "") + ("-validation" if args.validation else "")
    write_json(ROOT / "metrics" / f"open_loop_ceiling{suffix}.json", results)


if __name__ == "__main__":
    main()

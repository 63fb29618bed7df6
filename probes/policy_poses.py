"""What a rewards15 policy commands, step by step, beside the demonstrations' grasp cycle.

Before a lift, every reward in the ``rewards15`` state is about 1e-5 whatever the reset, so a policy plays
nearly the same commands on every reset: its first actions are an open-loop grasp, and how far they sit
from the demonstrated cycle (descend open, close, lift and show) says where the cloned grasp drifted. Plays
deterministic episodes from ``--split`` seeds and records each step's reward and GT flag and the first
two cycles' commands (normalised, as the env gets them); writes
metrics/policy_poses/[policies-]<cell>-<split>.json with, per step of the cycle, the mean command and its
difference from the cycle's.

    python probes/policy_poses.py --setting demos_aimed_clipped_sigma03 \
        --cell demos_aimed_clipped_sigma03-ddpg-rewards15-s0 [--models policies] [--split validation]
"""

from __future__ import annotations

import argparse

import numpy as np


from _shared import ROOT, add_cell_arguments, cell_folder, first_seed, load_params, output_name, parse_cell_arguments
from pepperlift.rl.demonstrations import grasp_cycle  # noqa: E402
from pepperlift.rl.env import EnvSettings  # noqa: E402
from pepperlift.rl.evaluation import run_episode  # noqa: E402
from pepperlift.core.io import write_json  # noqa: E402
from pepperlift.core.joints import ARM_JOINTS  # noqa: E402
from pepperlift.rl.spec import grid_params  # noqa: E402
from pepperlift.rl.storage import load_policy
from pepperlift.rl.training import build_env


class Recorder:
    """A policy in SB3's ``predict`` shape that keeps every command the wrapped policy returns."""

    def __init__(self, model) -> None:
        self.model = model
        self.commands: list[list[float]] = []

    def predict(self, observation, deterministic: bool = True):
        action, state = self.model.predict(observation, deterministic=deterministic)
        self.commands.append([round(float(x), 4) for x in np.asarray(action).ravel()])
        return action, state


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_cell_arguments(parser, episodes=30)
    args = parse_cell_arguments(parser)
    params = load_params(then=lambda base: grid_params(base, args.setting))
    demonstrations = params.policy.demonstrations
    cycle = grasp_cycle(params.demo, params.arm, demonstrations.aim, params.env.action_margin)
    seed = first_seed(params, args.split)
    recorder = Recorder(load_policy(cell_folder(args))[0])
    env = build_env(EnvSettings.from_params(params, ROOT / "models" / "reward", reward_threads=1), "rewards15",
                    ROOT / "models" / "representations" / "rewards15")
    episodes = []
    try:
        for k in range(args.episodes):
            recorder.commands = []
            episode = run_episode(recorder, env, seed + k)
            episodes.append({"seed": seed + k, "ended_on_success": episode.ended_on_success,
                             "gt_success": episode.gt_success, "rewards": [round(p, 4) for p in episode.predicted],
                             "gt": [int(g) for g in episode.gt], "commands": recorder.commands[:2 * len(cycle)]})
    finally:
        env.close()
    steps = []
    for step, demonstrated in enumerate(cycle):
        played = np.array([e["commands"][step] for e in episodes if len(e["commands"]) > step])
        mean = played.mean(axis=0)
        steps.append({"step": step + 1, "cycle": demonstrated, "mean": np.round(mean, 4).tolist(),
                      "mean_minus_cycle": np.round(mean - np.asarray(demonstrated), 4).tolist(),
                      "spread": np.round(played.std(axis=0), 4).tolist(), "episodes": len(played)})
    write_json(ROOT / "metrics" / "policy_poses" / f"{output_name(args)}.json",
               {"cell": args.cell, "setting": args.setting, "models": f"models/{args.models}", "joints": list(ARM_JOINTS),
                f"{args.split}_seed": seed, "cycle_steps": steps,
                "ended_on_success": sum(e["ended_on_success"] for e in episodes),
                "gt_success": sum(e["gt_success"] for e in episodes), "episodes": episodes})
    print(f"{args.cell} on {len(episodes)} {args.split} episodes: predicted {sum(e['ended_on_success'] for e in episodes)}, "
          f"GT {sum(e['gt_success'] for e in episodes)}; joints {', '.join(ARM_JOINTS)}")
    for row in steps:
        print(f"  step {row['step']}: cycle {row['cycle']}, policy {row['mean']} (spread {row['spread']})")


if __name__ == "__main__":
    main()

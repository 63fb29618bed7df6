"""Why a trained policy's test episodes disagree: replay the ones where the reward model and the ground
truth differ, and say for each what the cube was doing.

Reads reports/eval/<cell>.csv (the evaluate_policy stage's episodes), replays every episode whose predicted
success (the reward model ended it) differs from its GT success, with the same seed and deterministic actions,
and records the cube's state at every step: lifted off the table, touching it, and how many hand links touch
it. Each disagreement gets one of these kinds:

- ``lift_with_too_few_contacts``: predicted, not GT, and at some step the cube was off the table, lifted and
  touched by the hand, but with fewer contacts or links than ``grasp.min_hand_contacts`` /
  ``min_hand_links`` ask (a real lift that the GT predicate rejects);
- ``false_positive_no_lift``: predicted, not GT, and the cube was never lifted in the hand (the reward model's error);
- ``unrewarded_lift``: GT, not predicted: a lift that the reward model never scored at its threshold.

Writes metrics/disagreements/<cell>.json. Off the training path: nothing in the pipeline reads it.

    python probes/disagreements.py --cell ddpg-rewards15-s0 [--cell td3-rewards15-s1 ...]
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import numpy as np


from _shared import ROOT, in_hand_in_air, load_params
from pepperlift.rl.env import EnvSettings  # noqa: E402
from pepperlift.core.io import write_json  # noqa: E402
from pepperlift.rl.spec import grid_params  # noqa: E402
from pepperlift.rl.probing import traced_episode
from pepperlift.rl.storage import load_policy
from pepperlift.rl.training import build_env
from pepperlift.sim.task import cube_held, cube_lifted  # noqa: E402


def read_episodes(csv_path: Path) -> list[dict]:
    """The rows of an evaluation CSV, one per test episode."""
    with open(csv_path, newline="") as handle:
        return list(csv.DictReader(handle))


def cube_at_step(env) -> dict:
    """The highest cube: lifted, held (the GT predicate's contact test), touching the table, its hand
    contacts and links, and how far its bottom is above the table (m)."""
    scene = env.unwrapped.scene
    state = scene.state()
    cube = max(state.cubes, key=lambda c: c.bottom_z)
    return {"cube": cube.name, "lifted": bool(cube_lifted(cube, state.table_top_z, scene.grasp)),
            "held": bool(cube_held(cube, scene.grasp)), "touches_table": bool(cube.touches_table),
            "in_hand_in_air": in_hand_in_air(cube, state.table_top_z, scene.grasp),
            "hand_contacts": int(cube.hand_contacts), "hand_links": int(cube.hand_links),
            "bottom_above_table": round(float(cube.bottom_z - state.table_top_z), 4)}


def replay(model, env, seed: int) -> list[dict]:
    """One deterministic episode from ``seed`` (the evaluation's loop): per step the reward, the two flags and
    the cube's state."""
    steps = []
    traced_episode(model, env, seed, lambda env, info: steps.append({
        "reward": round(float(info["predicted_success"]), 6), "gt": bool(info["is_success"]),
        "ended_on_success": bool(info["ended_on_success"]), **cube_at_step(env)}))
    return steps


def kind(steps: list[dict]) -> str:
    """What a disagreement was (the module docstring's kinds)."""
    if any(step["gt"] for step in steps):
        return "unrewarded_lift"
    if any(step["in_hand_in_air"] and not step["held"] for step in steps):
        return "lift_with_too_few_contacts"
    return "false_positive_no_lift"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--cell", action="append", required=True, help="a folder name under models/policies/")
    args = parser.parse_args()
    params = load_params(then=lambda base: grid_params(base, base.policy.setting))
    for cell in args.cell:
        csv_path, policy = ROOT / "reports" / "eval" / f"{cell}.csv", ROOT / "models" / "policies" / cell
        if not csv_path.is_file() or not policy.is_dir():
            raise SystemExit(f"error: {cell!r} has no {csv_path.relative_to(ROOT)} or {policy.relative_to(ROOT)}; "
                             "run `dvc repro` (or `dvc pull`) first")
        model, manifest = load_policy(policy)
        representation = manifest["representation"]
        env = build_env(EnvSettings.from_params(params, ROOT / "models" / "reward", reward_threads=1), representation,
                        ROOT / "models" / "representations" / representation)
        recorded = read_episodes(csv_path)
        rows = [row for row in recorded if row["predicted_success"] != row["gt_success"]]
        try:
            episodes = []
            for row in rows:
                steps = replay(model, env, int(row["seed"]))
                replayed = (int(steps[-1]["ended_on_success"]), int(any(s["gt"] for s in steps)))
                if replayed != (int(row["predicted_success"]), int(row["gt_success"])):
                    raise SystemExit(f"error: {cell} seed {row['seed']} replayed as (predicted, GT) {replayed}, "
                                     f"the evaluation recorded {row['predicted_success']}, {row['gt_success']}: "
                                     "not the same policy, reward model or machine")
                episodes.append({"seed": int(row["seed"]), "kind": kind(steps),
                                 "max_hand_contacts_in_air": max([s["hand_contacts"] for s in steps
                                                                  if s["in_hand_in_air"]], default=0),
                                 "max_reward": max(s["reward"] for s in steps), "steps": steps})
        finally:
            env.close()
        kinds = {name: sum(e["kind"] == name for e in episodes) for name in
                 ("lift_with_too_few_contacts", "false_positive_no_lift", "unrewarded_lift")}
        total = len(recorded)
        write_json(ROOT / "metrics" / "disagreements" / f"{cell}.json",
                   {"cell": cell, "test_episodes": total, "disagreements": len(episodes), "kinds": kinds,
                    "min_hand_contacts": params.grasp.min_hand_contacts, "min_hand_links": params.grasp.min_hand_links,
                    "mean_max_reward": round(float(np.mean([e["max_reward"] for e in episodes])), 6) if episodes else None,
                    "episodes": episodes})
        print(f"{cell}: {len(episodes)} of {total} test episodes disagree: {kinds}", flush=True)


if __name__ == "__main__":
    main()

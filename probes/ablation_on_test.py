"""An ablation cell's policy on the **test** episodes (seeds ``evaluation.seed + k``), after the study chose
its setting on validation episodes. A probe for the issue's figures until the main pipeline is re-run with
that setting; writes metrics/ablation_probes/<cell>-test.json.

``--models policies --split validation`` scores a main-pipeline policy (models/policies/<cell>) on the
study's validation episodes instead (seeds ``ablation.validation_seed + k``), so that a new setting can be
compared with the one the main pipeline trained on the same machine and reward model; writes
metrics/ablation_probes/policies-<cell>-validation.json.

``--actor target`` plays the policy's target actor (DDPG/TD3 keep a Polyak average of the actor, tau 0.005,
for the critic's targets) instead of the actor itself: an evaluation-only probe of whether averaging out the
last updates' jitter holds the cloned grasp closer; the file stem then ends in ``-target-actor``.

    python probes/ablation_on_test.py --setting demos_nominal --cell demos_nominal-ddpg-rewards15-s0 [--episodes 100]
    python probes/ablation_on_test.py --setting demos_aimed_clipped --models policies \
        --split validation --cell ddpg-rewards15-s0 --episodes 30
"""

from __future__ import annotations

import argparse


from _shared import (ROOT, add_cell_arguments, cell_folder, first_seed, load_params, output_name, parse_cell_arguments,
                     play_cell, probe_record)
from pepperlift.core.io import write_json  # noqa: E402
from pepperlift.rl.spec import grid_params  # noqa: E402
from pepperlift.rl.storage import load_policy


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_cell_arguments(parser, episodes=100)
    parser.add_argument("--actor", choices=("online", "target"), default="online",
                        help="the actor to play: the policy's own (default) or its Polyak-averaged target")
    args = parse_cell_arguments(parser)
    params = load_params(then=lambda base: grid_params(base, args.setting))
    seed = first_seed(params, args.split)
    model, _ = load_policy(cell_folder(args))
    if args.actor == "target":
        if getattr(model.policy, "actor_target", None) is None:
            parser.error(f"--actor target: {args.cell} is a {type(model).__name__} policy, which keeps no target actor")
        model.policy.actor.load_state_dict(model.policy.actor_target.state_dict())
    summary = play_cell(params, model, args.episodes, seed)
    stem = output_name(args) + ("-target-actor" if args.actor == "target" else "")
    write_json(ROOT / "metrics" / "ablation_probes" / f"{stem}.json",
               {**probe_record(args, seed), "actor": args.actor, **summary})
    print(f"{args.cell} on {args.split}: GT success {summary['gt_success_rate']:.3f} {summary['gt_success_ci95']}, "
          f"predicted {summary['predicted_success_rate']:.3f}, disagreement {summary['disagreement_rate']:.3f} "
          f"over {summary['episodes']} episodes")


if __name__ == "__main__":
    main()

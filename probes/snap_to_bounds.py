"""An actor whose commands near the action bounds are set to the bounds: what a tanh actor loses by only
nearing the +-1 commands its demonstrations hold (a full hand, the elbow at its joint limit, the show pitch at
its range's edge).

Plays a cell's deterministic actor with every command component of magnitude >= ``--threshold`` replaced by
its sign (+-1), on the test episodes (or ``--split validation``), and writes
metrics/ablation_probes/<cell>-<split>-snap<threshold>.json with the same figures as
``probes/ablation_on_test.py``. An evaluation-only probe: the actor trained without the snap.

    python probes/snap_to_bounds.py --setting demos \
        --cell demos-td3-rewards15-s1 [--threshold 0.97] [--episodes 500]
"""

from __future__ import annotations

import argparse

import numpy as np


from _shared import (ROOT, add_cell_arguments, cell_folder, first_seed, load_params, output_name, parse_cell_arguments,
                     play_cell, probe_record)
from pepperlift.core.io import write_json  # noqa: E402
from pepperlift.rl.spec import grid_params  # noqa: E402
from pepperlift.rl.storage import load_policy


class SnapToBounds:
    """``model`` in SB3's ``predict`` shape, with each command component of magnitude >= ``threshold`` set to +-1."""

    def __init__(self, model, threshold: float) -> None:
        self.model, self.threshold = model, threshold
        self.snapped = self.components = 0

    def predict(self, observation, deterministic: bool = True):
        action, state = self.model.predict(observation, deterministic=deterministic)
        action = np.asarray(action)
        near = np.abs(action) >= self.threshold
        self.snapped += int(near.sum())
        self.components += action.size
        return np.where(near, np.sign(action), action).astype(action.dtype), state


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    add_cell_arguments(parser, episodes=500)
    parser.add_argument("--threshold", type=float, default=0.97, help="snap components with |command| >= this")
    args = parse_cell_arguments(parser)
    if not 0.0 < args.threshold <= 1.0:
        parser.error(f"--threshold must lie in (0, 1], got {args.threshold}")
    params = load_params(then=lambda base: grid_params(base, args.setting))
    seed = first_seed(params, args.split)
    policy = SnapToBounds(load_policy(cell_folder(args))[0], args.threshold)
    summary = play_cell(params, policy, args.episodes, seed)
    snapped = round(policy.snapped / max(policy.components, 1), 4)
    write_json(ROOT / "metrics" / "ablation_probes" / f"{output_name(args)}-snap{args.threshold:g}.json",
               {**probe_record(args, seed), "threshold": args.threshold, "snapped_components": snapped, **summary})
    print(f"{args.cell} on {args.split}, commands >= {args.threshold:g} snapped ({snapped:.1%} of components): GT "
          f"success {summary['gt_success_rate']:.3f} {summary['gt_success_ci95']}, predicted "
          f"{summary['predicted_success_rate']:.3f}, disagreement {summary['disagreement_rate']:.3f} over "
          f"{summary['episodes']} episodes")


if __name__ == "__main__":
    main()

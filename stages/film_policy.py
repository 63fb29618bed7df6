"""Stage film_policy (a DVC matrix cell): film one trained policy's first GT-successful and first failed test episode.

Reads reports/eval/<cell>.csv (which test episodes held the ground truth) and replays those episodes
(same reset seed, deterministic actions: the evaluation's episodes, frame for frame). Writes
reports/filmstrips/<cell>/: success.png and failure.png (each frame captioned with its step and predicted
reward, GT where the ground truth held; a file only where the evaluation has such an episode) and
episodes.json (seed, length, rewards of each filmed episode). The report links the best cell's strips.
"""

from __future__ import annotations

import csv

from common import ROOT, exit_cleanly_on_sigterm, fail, load_cell
from pepperlift.core.artifacts import ArtifactError
from pepperlift.rl.env import EnvSettings
from pepperlift.rl.evaluation import run_episode
from pepperlift.core.io import staged_folder, write_json, write_png
from pepperlift.rl.spec import grid_cell, grid_params
from pepperlift.rl.storage import load_trained_cell
from pepperlift.reporting.report import film_seeds, filmstrip


def main() -> None:
    params, spec = load_cell(__doc__, grid_params, grid_cell)
    exit_cleanly_on_sigterm()
    evaluation = ROOT / "reports" / "eval" / f"{spec.name}.csv"
    try:
        with open(evaluation, newline="") as handle:
            seeds = film_seeds(list(csv.DictReader(handle)))
    except (OSError, KeyError, ValueError) as error:
        fail(f"{evaluation.relative_to(ROOT)}: cannot read the test episodes ({error!r}); run evaluate_policy first")
    settings = EnvSettings.from_params(params, ROOT / "models" / "reward", reward_threads=1)
    try:
        model, _, env = load_trained_cell(spec, settings, ROOT / "models" / "policies",
                                          ROOT / "models" / "representations")
    except ArtifactError as error:
        fail(error)
    filmed: dict = {"cell": spec.name}
    with staged_folder(ROOT / "reports" / "filmstrips" / spec.name) as staging:
        try:
            for outcome, seed in seeds.items():
                episode = run_episode(model, env, seed, keep_frames=True)
                if episode.gt_success != (outcome == "success"):
                    fail(f"{spec.name}: the replay of test episode seed {seed} gave GT success {episode.gt_success}, "
                         f"{evaluation.relative_to(ROOT)} says {outcome}: the evaluation is not reproducible")
                write_png(staging / f"{outcome}.png", filmstrip(episode.frames, episode.rewards, episode.gt,
                                                                params.evaluation.filmstrip_columns, seed))
                filmed[outcome] = {"episode_seed": seed, "length": episode.length, "gt_success": episode.gt_success,
                                   "rewards": [round(r, 6) for r in episode.rewards]}
        finally:
            env.close()
        write_json(staging / "episodes.json", filmed)
    print(f"{spec.name}: filmed " + ", ".join(f"{o} (seed {filmed[o]['episode_seed']}, {filmed[o]['length']} steps)"
                                              for o in ("success", "failure") if o in filmed))


if __name__ == "__main__":
    main()

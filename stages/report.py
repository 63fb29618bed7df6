"""Stage report: the paper's Table 1 beside ours, plots and episode filmstrips.

Reads metrics/eval/<cell>.json of every grid cell and writes metrics/results.json,
metrics/headline/<algo>-<representation>.json (what `dvc metrics show` prints), reports/results.md,
reports/results/*.png|csv and reports/filmstrips/<representation>.png.
"""

from __future__ import annotations

import argparse
import csv
import json

from common import ROOT, exit_cleanly_on_sigterm, fail, load_params
from pepperlift.artifacts import ArtifactError
from pepperlift.env import EnvSettings
from pepperlift.evaluation import run_episode
from pepperlift.host import cpu
from pepperlift.io import atomic_write_bytes, staged_folder, write_json, write_png
from pepperlift.policy import PAPER_TIMESTEPS, TrainSpec, build_env, grid_params, load_policy
from pepperlift.report import (aggregate, best_run, curves_plot, filmstrip, headline, results_markdown,
                               reward_model_summary, success_csv, success_plot)

OUT = ROOT / "reports" / "results"


def _read_csv(path) -> list[dict]:
    with open(path, newline="") as handle:
        return list(csv.DictReader(handle))


def _curves(specs, csv_of, x: str) -> dict:
    """representation -> "<algo> s<seed>" -> [(x, episode reward)] from each cell's CSV (``csv_of(spec)``)."""
    curves: dict = {}
    for spec in specs:
        curves.setdefault(spec.representation, {})[f"{spec.algorithm} s{spec.seed}"] = [
            (int(row[x]), float(row["reward"])) for row in _read_csv(csv_of(spec))]
    return curves


def _film(params, evaluations: list[dict], settings) -> dict:
    """Filmstrips of the best policy of each filmed representation: its first GT success and failure."""
    filmed = {}
    for rep in params.evaluation.filmstrip_representations:
        best = best_run([e for e in evaluations if e["representation"] == rep])
        rows = _read_csv(ROOT / "reports" / "eval" / f"{best['cell']}.csv")
        try:
            model, _ = load_policy(ROOT / "models" / "policies" / best["cell"])
        except ArtifactError as error:
            fail(error)
        env = build_env(settings, rep, ROOT / "models" / "representations" / rep)
        filmed[rep] = {"cell": best["cell"]}
        try:
            for outcome, flag in (("success", "1"), ("failure", "0")):
                seed = next((int(r["seed"]) for r in rows if r["gt_success"] == flag), None)
                if seed is None:  # no test episode with this outcome
                    continue
                episode = run_episode(model, env, seed, keep_frames=True)
                write_png(ROOT / "reports" / "filmstrips" / f"{rep}-{outcome}.png",
                          filmstrip(episode.frames, episode.rewards, episode.gt, params.evaluation.filmstrip_columns,
                                    f"{best['cell']} seed {seed}"))
                filmed[rep][outcome] = {"episode_seed": seed, "length": episode.length,
                                        "gt_success": episode.gt_success,
                                        "rewards": [round(r, 6) for r in episode.rewards]}
        finally:
            env.close()
    return filmed


def main() -> None:
    argparse.ArgumentParser(description=__doc__).parse_args()  # only --help: the stage reads params.yaml
    params = load_params(then=grid_params)  # what the grid trained with
    exit_cleanly_on_sigterm()
    cfg = params.policy
    specs = [TrainSpec.from_params(params, a, r, s) for a, r, s in cfg.cells()]
    try:
        evaluations = [json.loads((ROOT / "metrics" / "eval" / f"{s.name}.json").read_text()) for s in specs]
    except (OSError, ValueError) as error:
        fail(f"cannot read an evaluation: {error}")
    cells = aggregate(evaluations, cfg.algorithms, cfg.representations)

    curves_plot(_curves(specs, lambda spec: ROOT / "models" / "policies" / spec.name / "episodes.csv", "timesteps"),
                cfg.representations, OUT / "training_curves.png", "Training: episode reward", "timesteps")
    curves_plot(_curves(specs, lambda spec: ROOT / "reports" / "eval" / f"{spec.name}.csv", "episode"),
                cfg.representations, OUT / "test_curves.png", "Testing (deterministic actions): episode reward",
                "test episode")
    success_plot(cells, cfg.algorithms, cfg.representations, OUT / "success_by_representation.png")
    atomic_write_bytes(OUT / "success_by_representation.csv", success_csv(cells))

    filmed = _film(params, evaluations, EnvSettings.from_params(params, ROOT / "models" / "reward", reward_threads=1))
    reward_model = reward_model_summary(json.loads((ROOT / "models" / "reward" / "manifest.json").read_text()))
    write_json(ROOT / "metrics" / "results.json", {
        "profile": params.profile, "setting": cfg.setting, "cells": cells, "filmstrips": filmed, "reward_model": reward_model,
        "evaluation_timesteps": params.evaluation.timesteps, "paper_timesteps": PAPER_TIMESTEPS,
        "cells_off_paper_protocol": sum(not c["paper_protocol"] for c in cells.values()), "host": cpu(),
    })
    with staged_folder(ROOT / "metrics" / "headline") as staging:
        for name, cell in cells.items():
            write_json(staging / f"{name}.json", headline(cell))
    text = results_markdown(params, cells, filmed, reward_model, PAPER_TIMESTEPS)
    atomic_write_bytes(ROOT / "reports" / "results.md", text.encode())
    print(text)


if __name__ == "__main__":
    main()

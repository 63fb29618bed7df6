"""Stage report: the paper's Table 1 beside ours, plots, and where each representation's filmstrips are.

Reads only small committed files and the reward model's manifest: metrics/eval/<cell>.json, metrics/scripted.json,
metrics/eval/paper_protocol/<cell>.json of the paper-protocol controls and reports/eval/<cell>.csv of every grid cell, each cell's training log (reports/policies/<cell>/plots), and
models/reward/manifest.json. No policy is loaded, so a cell evaluated and committed never has to be
trained again for the report. Writes metrics/results.json, metrics/headline/<algo>-<representation>.json
(what `dvc metrics show` prints), reports/results.md and reports/results/*.png|csv. The filmstrips
themselves are the film_policy stages' (reports/filmstrips/<cell>/).
"""

from __future__ import annotations

import argparse
import csv
import json

from common import ROOT, all_or_nothing, exit_cleanly_on_sigterm, fail, load_params
from pepperlift.core.io import atomic_write_bytes, staged_folder, write_json
from pepperlift.rl.spec import PAPER_TIMESTEPS, TrainSpec, grid_params
from pepperlift.reporting.report import (aggregate, best_run, curves_plot, film_seeds, headline, results_markdown,
                                         reward_model_summary, success_csv, success_plot, training_curve)

OUT = ROOT / "reports" / "results"


def _by_representation(curves: list[tuple]) -> dict:
    """representation -> "<algo> s<seed>" -> points, from (TrainSpec, points) pairs."""
    grouped: dict = {}
    for spec, points in curves:
        grouped.setdefault(spec.representation, {})[f"{spec.algorithm} s{spec.seed}"] = points
    return grouped


def _read_csv(path) -> list[dict]:
    with open(path, newline="") as handle:
        return list(csv.DictReader(handle))


def _filmed(params, evaluations: list[dict], episodes: dict[str, list[dict]]) -> dict:
    """Per filmed representation: its best cell, that cell's filmstrip folder and the episode seeds it films
    (``episodes``: cell -> its test-episode rows)."""
    filmed = {}
    for rep in params.evaluation.filmstrip_representations:
        cell = best_run([e for e in evaluations if e["representation"] == rep])["cell"]
        filmed[rep] = {"cell": cell, "folder": f"reports/filmstrips/{cell}", **film_seeds(episodes[cell])}
    return filmed


def main() -> None:
    argparse.ArgumentParser(description=__doc__).parse_args()  # only --help: the stage reads params.yaml
    params = load_params(then=grid_params)  # what the grid trained with
    exit_cleanly_on_sigterm()
    cfg = params.policy
    specs = [TrainSpec.from_params(params, a, r, s) for a, r, s in cfg.cells()]
    try:
        evaluations = [json.loads((ROOT / "metrics" / "eval" / f"{s.name}.json").read_text()) for s in specs]
        scripted = json.loads((ROOT / "metrics" / "scripted.json").read_text())
        paper_protocol = [json.loads((ROOT / "metrics" / "eval" / "paper_protocol" / f"{a}-{r}-s{s}.json").read_text())
                          for a in cfg.algorithms for r in cfg.paper_protocol.representations
                          for s in cfg.paper_protocol.seeds]
    except (OSError, ValueError) as error:
        fail(f"cannot read an evaluation: {error}")
    cells = aggregate(evaluations, cfg.algorithms, cfg.representations, scripted, paper_protocol)

    try:
        training = [(spec, training_curve(ROOT / "reports" / "policies" / spec.name / "plots" / "metrics"))
                    for spec in specs]
        episodes = {spec.name: _read_csv(ROOT / "reports" / "eval" / f"{spec.name}.csv") for spec in specs}
        testing = [(spec, [(int(row["episode"]), float(row["reward"])) for row in episodes[spec.name]])
                   for spec in specs]
    except (OSError, KeyError, ValueError) as error:
        fail(f"cannot read a training log or test episodes: {error}")
    outputs = [ROOT / "reports" / "results.md", ROOT / "metrics" / "results.json",
               *(OUT / name for name in ("success_by_representation.csv", "training_curves.png", "test_curves.png",
                                         "success_by_representation.png"))]
    with all_or_nothing([ROOT / "metrics" / "headline"], outputs):
        curves_plot(_by_representation(training), cfg.representations, OUT / "training_curves.png",
                    "Training: episode reward", "timesteps")
        curves_plot(_by_representation(testing), cfg.representations, OUT / "test_curves.png",
                    "Testing (deterministic actions): episode reward", "test episode")
        success_plot(cells, cfg.algorithms, cfg.representations, OUT / "success_by_representation.png")
        atomic_write_bytes(OUT / "success_by_representation.csv", success_csv(cells))

        filmed = _filmed(params, evaluations, episodes)
        reward_model = reward_model_summary(json.loads((ROOT / "models" / "reward" / "manifest.json").read_text()))
        write_json(ROOT / "metrics" / "results.json", {
            "profile": params.profile, "setting": cfg.setting, "cells": cells, "filmstrips": filmed, "reward_model": reward_model,
            "evaluation_timesteps": params.evaluation.timesteps, "paper_timesteps": PAPER_TIMESTEPS,
            "cells_off_paper_protocol": sum(not c["paper_protocol"] for c in cells.values()),
        })
        with staged_folder(ROOT / "metrics" / "headline") as staging:
            for name, cell in cells.items():
                write_json(staging / f"{name}.json", headline(cell))
        text = results_markdown(params, cells, filmed, reward_model, PAPER_TIMESTEPS, scripted)
        atomic_write_bytes(ROOT / "reports" / "results.md", text.encode())
    print(text)


if __name__ == "__main__":
    main()

"""Stage report: the paper's Table 1 beside ours, plots and episode filmstrips.

Reads metrics/eval/<cell>.json of every grid cell and writes metrics/results.json,
reports/results.md, reports/results/*.png|csv and reports/filmstrips/<representation>.png.
"""

from __future__ import annotations

import csv
import json
import platform
import sys

from common import ROOT, exit_cleanly_on_sigterm, load_params
from pepperlift.artifacts import ArtifactError
from pepperlift.config import ConfigError, with_policy_setting
from pepperlift.env import EnvSettings
from pepperlift.evaluation import run_episode
from pepperlift.io import atomic_write_bytes, write_json, write_png
from pepperlift.policy import PAPER_TIMESTEPS, TrainSpec, build_env, load_policy
from pepperlift.report import aggregate, best_run, curves_plot, filmstrip, success_plot, table_markdown

OUT = ROOT / "reports" / "results"


def _read_csv(path) -> list[dict]:
    with open(path, newline="") as handle:
        return list(csv.DictReader(handle))


def _extra_seeds(cfg) -> str:
    extra = cfg.extra_seeds
    if not extra.representations:
        return ""
    return f" ({', '.join(extra.representations)}: also {list(extra.seeds)})"


def main() -> None:
    try:
        params = with_policy_setting(load_params())  # what the grid trained with
    except ConfigError as error:
        print(f"error: {error}", file=sys.stderr)
        raise SystemExit(2) from None
    exit_cleanly_on_sigterm()
    cfg = params.policy
    specs = [TrainSpec.from_params(params, a, r, s) for a, r, s in cfg.cells()]
    try:
        evaluations = [json.loads((ROOT / "metrics" / "eval" / f"{s.name}.json").read_text()) for s in specs]
    except (OSError, ValueError) as error:
        print(f"error: cannot read an evaluation: {error}", file=sys.stderr)
        raise SystemExit(2) from None
    cells = aggregate(evaluations, cfg.algorithms, cfg.representations)

    train_curves: dict = {}
    test_curves: dict = {}
    for spec in specs:
        label = f"{spec.algorithm} s{spec.seed}"
        rows = _read_csv(ROOT / "models" / "policies" / spec.name / "episodes.csv")
        train_curves.setdefault(spec.representation, {})[label] = [(int(r["timesteps"]), float(r["reward"]))
                                                                    for r in rows]
        rows = _read_csv(ROOT / "reports" / "eval" / f"{spec.name}.csv")
        test_curves.setdefault(spec.representation, {})[label] = [(int(r["episode"]), float(r["reward"]))
                                                                   for r in rows]
    curves_plot(train_curves, cfg.representations, OUT / "training_curves.png", "Training: episode reward",
                "timesteps")
    curves_plot(test_curves, cfg.representations, OUT / "test_curves.png",
                "Testing (deterministic actions): episode reward", "test episode")
    success_plot(cells, cfg.algorithms, cfg.representations, OUT / "success_by_representation.png")
    rows = ["representation,algorithm,avg_task_success_pct,gt_success_pct"] + [
        f"{c['representation']},{c['algorithm']},{c['avg_task_success_pct']['mean']},"
        f"{round(100 * c['gt_success_rate']['mean'], 4)}" for c in cells.values()]
    atomic_write_bytes(OUT / "success_by_representation.csv", ("\n".join(rows) + "\n").encode())

    settings = EnvSettings.from_params(params, ROOT / "models" / "reward", reward_threads=1)
    filmed = {}
    for rep in params.evaluation.filmstrip_representations:
        best = best_run([e for e in evaluations if e["representation"] == rep])
        rows = _read_csv(ROOT / "reports" / "eval" / f"{best['cell']}.csv")
        try:
            model, _ = load_policy(ROOT / "models" / "policies" / best["cell"])
        except ArtifactError as error:
            print(f"error: {error}", file=sys.stderr)
            raise SystemExit(2) from None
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

    reduced = [c for c in cells.values() if not c["paper_protocol"]]
    chosen = json.loads((ROOT / "models" / "reward" / "manifest.json").read_text())["chosen"]
    reward_model = {"config": chosen["config"], "round": chosen.get("round", 1),
                    "mined_frames": chosen.get("mined_frames", 0)}
    write_json(ROOT / "metrics" / "results.json", {
        "profile": params.profile, "setting": cfg.setting, "cells": cells, "filmstrips": filmed, "reward_model": reward_model,
        "evaluation_timesteps": params.evaluation.timesteps, "paper_timesteps": PAPER_TIMESTEPS,
        "cells_off_paper_protocol": len(reduced),
    })
    lines = [
        f"# Results: profile `{params.profile}`",
        "",
        "Generated by `dvc repro` (stage `report`); do not edit. Ours: best run over seeds "
        f"{list(cfg.seeds)}{_extra_seeds(cfg)} (the paper reports its best of five), then mean ± std over seeds. "
        f"Lever setting `{cfg.setting}` (`ablation.settings`, `policy.setting`)"
        f"{'' if cfg.setting == 'sb3_defaults' else ', a deviation from the paper: see † below'}. "
        f"Paper: Table 1 of the paper. Test: {params.evaluation.timesteps} timesteps per policy "
        f"(paper: {PAPER_TIMESTEPS}), deterministic actions, episode k seeded {params.evaluation.seed} + k.",
        "",
        "Avg. reward = mean episode sum of the reward model's success probabilities. Avg. task success (%) = 100 x "
        "mean predicted success probability at each episode's last step (our reading of the paper's metric). "
        "GT success rate = fraction of test episodes in which the simulator's ground truth (cube held and lifted) "
        "held, with the best run's 95 % Wilson interval in brackets. "
        f"Test episodes per policy: at least {dict(params.evaluation.min_episodes)}.",
        "",
        table_markdown(cells, cfg.algorithms, cfg.representations),
    ]
    if reward_model["round"] > 1:
        lines += [f"Reward model: {reward_model['config']}, second round with {reward_model['mined_frames']} mined "
                  "hard frames (stage `mine_examples`; a deviation from the paper, which trains its classifier "
                  "once).", ""]
    if reduced:
        lines += ["† Not the paper's protocol:", ""]
        lines += [f"- {c['algorithm']} x {c['representation']}: {'; '.join(c['deviations'])}" for c in reduced]
        lines.append("")
    lines += ["Embeddings: EfficientNet-Lite0 (ImageNet, 1280-d) unless `representations.embedding.backbone` is "
              "resnet50; the paper used Keras ResNet50 (2048-d), whose weights cannot be downloaded here.", "",
              "Plots: `reports/results/training_curves.png`, `reports/results/test_curves.png`, "
              "`reports/results/success_by_representation.png`. Filmstrips (best policy: its first GT-successful "
              "and first failed test episode, each frame captioned with its reward, GT = ground truth held): "
              + ", ".join(f"`reports/filmstrips/{rep}-{outcome}.png` ({info['cell']})" for rep, info in filmed.items()
                          for outcome in ("success", "failure") if outcome in info) + ".",
              "", f"Machine: {platform.machine()}, Python {platform.python_version()}.", ""]
    atomic_write_bytes(ROOT / "reports" / "results.md", "\n".join(lines).encode())
    print("\n".join(lines))


if __name__ == "__main__":
    main()

"""The cube-spread study's report: GT success per spread and state, with the controls beside each cell.

Each cell (spread x algorithm x representation x seed, stage ``spread_cell``) was tested on the spread's test
episodes; a row pools its seeds' episodes (:func:`pepperlift.reporting.report.pooled`). The controls are those
of Table 1, on the very same episodes: the actor right after its demonstrations (``bc_only``) and the scripted
demonstrator (stage ``spread_scripted``) open loop (``scripted_open_loop``: the nominal cube's grasp, the best a
state without the cube's position can copy) and aimed at the true cube (``scripted_tracked``, and
``scripted_tracked_noisy`` with the demonstrations' noise: what the demonstrations played).
"""

from __future__ import annotations

import numpy as np

from pepperlift.reporting.controls import fmt, pooled, pooled_control, pooled_text
from pepperlift.reporting.report import PAPER_LABELS, save_png

SCRIPTED = {"scripted_open_loop": "open_loop", "scripted_tracked": "tracked", "scripted_tracked_noisy": "tracked_noisy"}


def _figures(summary: dict) -> dict:
    return {key: summary[key] for key in ("gt_success_rate", "gt_success_ci95", "episodes")}


def aggregate(records: list[dict], scripted: dict[str, dict]) -> dict:
    """``{"<spread>": {"<algo>-<representation>": row}}`` from the cells' records (metrics/spread/*.json) and the
    scripted controls by spread label (metrics/spread_scripted/<spread>.json). A row: GT success pooled over its
    seeds with the 95 % Wilson interval, episodes and seed count, the predicted success over the same episodes,
    the budget, ``controls`` and, where every seed played them, ``validation`` (the validation episodes pooled:
    what a setting is chosen on)."""
    out: dict[str, dict] = {}
    for key in sorted({(str(r["spread"]), r["algorithm"], r["representation"]) for r in records},
                      key=lambda k: (float(k[0]), k[1], k[2])):
        spread, algorithm, representation = key
        runs = sorted((r for r in records if (str(r["spread"]), r["algorithm"], r["representation"]) == key),
                      key=lambda r: r["seed"])
        episodes = sum(r["episodes"] for r in runs)
        predicted = sum(round(r["predicted_success_rate"] * r["episodes"]) for r in runs) / episodes
        controls = {}
        if all("bc_only" in r for r in runs):
            controls["bc_only"] = pooled_control([r["bc_only"] for r in runs])
        for name, variant in SCRIPTED.items():
            figures = (scripted.get(spread) or {}).get(variant)
            if figures:
                controls[name] = _figures(figures)
        validation = ({"validation": {**pooled([r["validation"] for r in runs]), "seed": runs[0]["validation"]["seed"]}}
                      if all("validation" in r for r in runs) else {})
        out.setdefault(spread, {})[f"{algorithm}-{representation}"] = {
            **pooled(runs), **validation, "seed_list": [r["seed"] for r in runs],
            "predicted_success_rate": round(predicted, 6),
            "train_timesteps": sorted({r["train_timesteps"] for r in runs}),
            "track_cube": sorted({bool(r["track_cube"]) for r in runs}), "controls": controls}
    return out


def _cell_text(figures: dict | None) -> str:
    if not figures:
        return "–"
    text = pooled_text(figures)
    if "paired" in figures:  # a control on the trained actors' own episodes: what they did beside it
        paired = figures["paired"]
        text += f"; RL +{paired['policy_only']} / −{paired['control_only']}, p = {paired['mcnemar_p']:.3g}"
    return text


def markdown(study: dict, settings: dict, missing: list[str]) -> str:
    """reports/spread.md: one table per spread (a row per state: GT success of the trained policies, of their
    clones before RL, the scripted demonstrator beside them), then what was not run. ``settings``: the study's
    params as the report states them (spreads, timesteps, setting, track_cube, episodes)."""
    lines = ["# A cube that moves: GT success against the cube's sideways spread", "",
             f"Lever setting `{settings['setting']}`, {settings['timesteps']} training steps per cell, "
             f"{settings['episodes']} test episodes per seed (seeds `evaluation.seed + k`, the same for every cell and "
             f"control of a spread); the demonstrator aims at the true cube: {settings['track_cube']}. Each cube lies "
             "up to the spread sideways of its place (`scene.cube_jitter_y`), within `scene.cube_jitter_xy` ahead. "
             "GT success (ground truth: a cube held and lifted) pooled over the seeds, [95 % Wilson interval] of "
             "episodes. `cloned` is the same actor right after its demonstrations, before any RL step; RL +n / −m: the "
             "test episodes only the trained actor / only its clone lifted, with McNemar's exact p. `validation`: "
             "the trained actors on the validation episodes (`ablation.validation_seed + k`), what a setting is chosen "
             "on when runs of the study are compared (`dvc exp show`); the test columns are for reporting only.", ""]
    for spread in sorted(study, key=float):
        rows = study[spread]
        any_row = next(iter(rows.values()))
        lines += [f"## Spread ±{float(spread) * 100:g} cm", "",
                  f"Scripted, open loop: {_cell_text(any_row['controls'].get('scripted_open_loop'))}; aimed at the "
                  f"cube: {_cell_text(any_row['controls'].get('scripted_tracked'))}; aimed, with the demonstrations' "
                  f"noise: {_cell_text(any_row['controls'].get('scripted_tracked_noisy'))}.", "",
                  "| State | Algorithm | Seeds | GT success (trained) | Cloned only | Predicted success | Validation GT |",
                  "|---|---|---|---|---|---|---|"]
        for name in sorted(rows):
            row = rows[name]
            algorithm, representation = name.split("-", 1)
            lines.append(f"| {PAPER_LABELS.get(representation, representation)} | {algorithm.upper()} | "
                         f"{row['seeds']} | {_cell_text(row)} | {_cell_text(row['controls'].get('bc_only'))} | "
                         f"{fmt(row['predicted_success_rate'])} | {_cell_text(row.get('validation'))} |")
        lines.append("")
    if missing:
        lines += ["## Not run yet", "", "These cells have no record (`dvc repro spread/dvc.yaml` trains them): "
                  + ", ".join(f"`{name}`" for name in missing) + ".", ""]
    return "\n".join(lines)


def plot(study: dict, path) -> None:
    """GT success (%) against the spread (cm), one line per state and algorithm (95 % Wilson intervals as bars),
    the scripted demonstrator open loop and aimed at the cube as dashed grey lines."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    spreads = sorted(study, key=float)
    figure, axis = plt.subplots(figsize=(7.5, 4.8))
    names = sorted({name for rows in study.values() for name in rows})
    for index, name in enumerate(names):
        points = [(float(s) * 100, study[s][name]) for s in spreads if name in study[s]]
        x = np.array([p[0] for p in points]) + 0.04 * (index - len(names) / 2)  # apart, so the bars do not hide
        y = np.array([100 * p[1]["gt_success_rate"] for p in points])
        low = y - np.array([100 * p[1]["gt_success_ci95"][0] for p in points])
        high = np.array([100 * p[1]["gt_success_ci95"][1] for p in points]) - y
        algorithm, representation = name.split("-", 1)
        axis.errorbar(x, y, yerr=[low, high], marker="o", capsize=3,
                      label=f"{PAPER_LABELS.get(representation, representation)} ({algorithm.upper()})")
    for key, style, label in (("scripted_tracked", "--", "scripted, aimed at the cube"),
                              ("scripted_open_loop", ":", "scripted, open loop")):
        points = [(float(s) * 100, next((r["controls"][key] for r in study[s].values() if key in r["controls"]),
                                        None)) for s in spreads]
        points = [(x, f) for x, f in points if f]
        if points:
            axis.plot([x for x, _ in points], [100 * f["gt_success_rate"] for _, f in points], style, marker="D",
                      color="grey", label=label)
    axis.set_xlabel("sideways spread of the cube, ± cm (scene.cube_jitter_y)")
    axis.set_ylabel("GT success on the test episodes (%)")
    axis.set_ylim(-3, 103)
    axis.legend(fontsize=8, loc="lower left")
    axis.grid(alpha=0.3)
    figure.tight_layout()
    save_png(figure, path)

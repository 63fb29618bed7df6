"""The lever study: aggregate per-cell validation results and choose the winning setting.

Each cell (setting x algorithm x seed) was trained on ``ablation.representation`` and scored on
validation episodes only; the winner is chosen on those, never on the test episodes. A cell whose kept
actor was scored again on more validation episodes (``revalidation``) counts with those figures, once every
cell the revalidation covers has been.
"""

from __future__ import annotations

import json

import numpy as np

from pepperlift.reporting.report import seed_runs

#: Per-cell figures that get mean / std / best over seeds.
FIGURES = ("gt_success_rate", "predicted_success_rate", "disagreement_rate", "avg_reward")


def _stats(values: list[float]) -> dict:
    return {"mean": round(float(np.mean(values)), 6), "std": round(float(np.std(values)), 6),
            "best": round(float(np.max(values)), 6)}


def dep_hash(lock: dict, stage: str, path: str) -> str | None:
    """The md5 that a parsed dvc.lock records for dependency ``path`` of ``stage`` (None: not recorded)."""
    for dep in lock.get("stages", {}).get(stage, {}).get("deps", []):
        if dep.get("path") == path:
            return dep.get("md5")
    return None


def out_hash(lock: dict, path: str) -> str | None:
    """The md5 that a parsed dvc.lock records for output ``path`` of whichever stage writes it (None: none does)."""
    for stage in lock.get("stages", {}).values():
        for out in stage.get("outs", []):
            if out.get("path") == path:
                return out.get("md5")
    return None


def parse_revalidation(raw: object, run: list[str], validation_episodes: int,
                       source: str = "ablation/revalidation.yaml") -> tuple[int, list[str]]:
    """``{"revalidation": {"episodes": N, "settings": [...]}}`` checked: N an integer above the cells' own
    ``validation_episodes``, the settings distinct names in ``run``. ValueError naming the key otherwise."""
    section = raw.get("revalidation") if isinstance(raw, dict) else None
    if not isinstance(section, dict) or set(section) != {"episodes", "settings"}:
        raise ValueError(f"{source}: needs exactly `revalidation: {{episodes: N, settings: [...]}}`, got {raw!r}")
    episodes, settings = section["episodes"], section["settings"]
    if type(episodes) is not int or not validation_episodes < episodes <= 100_000:
        raise ValueError(f"{source}: revalidation.episodes must be an integer above ablation.validation_episodes "
                         f"({validation_episodes}) and at most 100000, got {episodes!r}")
    if not isinstance(settings, list) or not settings or not all(isinstance(s, str) for s in settings):
        raise ValueError(f"{source}: revalidation.settings must be a non-empty list of setting names, got {settings!r}")
    unknown = [s for s in settings if s not in run]
    if unknown or len(set(settings)) != len(settings):
        raise ValueError(f"{source}: revalidation.settings {settings} must be distinct names from ablation.run "
                         f"{list(run)}" + (f" ({unknown} are not)" if unknown else " (one is repeated)"))
    return episodes, list(settings)


def revalidated(cells: list[dict], revalidations: dict[str, dict], lock: dict, representation: str,
                expected: list[str] | None = None) -> tuple[list[dict], list[str], list[str]]:
    """``cells`` with each one's validation figures replaced by its revalidation's (``revalidations``: cell
    name -> the stage's record), where ``lock`` (ablation/dvc.lock) shows that the revalidation scored the
    actor the cell holds now. Also the names of revalidations left out (out of date: another actor; or
    disagreeing with the cell's own episodes, which are their first ones) and of those still to run.

    ``expected``: every cell the revalidation covers. Until each of them has a usable record, no cell's figures
    are replaced (a choice must not set N episodes of some cells against 30 of others); the usable records are
    then only reported (see :func:`revalidation_done`). None: replace wherever a record is usable."""
    merged, stale = [], []
    for cell in cells:
        name = f"{cell['setting']}-{cell['algorithm']}-{representation}-s{cell['seed']}"
        record = revalidations.get(name)
        if record is None:
            merged.append(cell)
            continue
        actor = f"models/ablation/{name}"
        scored = dep_hash(lock, f"ablation_revalidate@{cell['setting']}-{cell['algorithm']}-{cell['seed']}", actor)
        if scored is None or scored != out_hash(lock, actor) or not record.get("matches_cell_validation"):
            stale.append(name)
            merged.append(cell)
            continue
        merged.append({**cell, "validation": record["validation"], "cell_validation": cell["validation"]})
    usable = {f"{c['setting']}-{c['algorithm']}-{representation}-s{c['seed']}" for c in merged if "cell_validation" in c}
    pending = [name for name in expected or [] if name not in usable]
    return (cells if pending else merged), stale, pending


def revalidation_done(revalidations: dict[str, dict], left_out: list[str], pending: list[str]) -> dict[str, dict]:
    """The usable revalidations of an incomplete run (``pending`` not empty), cell name -> GT successes and
    episodes, for the report to show beside the cells' own figures; empty once the run is complete."""
    if not pending:
        return {}
    return {name: {"gt_successes": round(r["validation"]["gt_success_rate"] * r["validation"]["episodes"]),
                   "episodes": r["validation"]["episodes"]}
            for name, r in sorted(revalidations.items()) if name not in left_out and name not in pending}


def aggregate(cells: list[dict], settings: list[str], algorithms: list[str],
              reward_models: dict[tuple[str, str, int], str | None] | None = None,
              current: str | None = None) -> dict:
    """Rows (setting, algorithm) in ``settings`` order: validation figures over seeds, first GT success.
    A (setting, algorithm) with no cell yet has no row. ``reward_models`` maps (setting, algorithm, seed) to the
    hash of the reward model the cell trained with (its dvc.lock dep); a row is ``current`` when every one of its
    cells used ``current``, the reward model there is now (no ``reward_models``: every row is current)."""
    rows = {}
    for setting in settings:
        for algorithm in algorithms:
            if not any(c["setting"] == setting and c["algorithm"] == algorithm for c in cells):
                continue
            runs = seed_runs(cells, "setting", setting, algorithm)
            firsts = [c["first_gt_success_step"] for c in runs]
            rows[f"{setting}-{algorithm}"] = {
                "setting": setting, "algorithm": algorithm, "seeds": [c["seed"] for c in runs],
                "overrides": runs[0]["overrides"], "deviations": runs[0]["deviations"],
                "validation_episodes": [c["validation"]["episodes"] for c in runs],
                # the cells' own validation GT success, where a revalidation replaced it (None: not replaced)
                "cell_validation_gt_success_rate": [(c.get("cell_validation") or {}).get("gt_success_rate")
                                                    for c in runs],
                **{figure: _stats([c["validation"][figure] for c in runs]) for figure in FIGURES},
                "train_gt_success_rate": _stats([c["train"]["gt_success_rate"] for c in runs]),
                "first_gt_success_step": firsts,
                # policy.selection: the training step of the actor each seed kept (None: its last actor).
                "kept_step": [(c.get("selection") or {}).get("chosen_step") for c in runs],
            }
            if reward_models is not None:
                hashes = [reward_models.get((setting, algorithm, c["seed"])) for c in runs]
                rows[f"{setting}-{algorithm}"].update(
                    reward_models=hashes, current_reward_model=all(h is not None and h == current for h in hashes))
    return rows


def _current(row: dict) -> bool:
    return row.get("current_reward_model", True)


def winner(rows: dict, settings: list[str], cells: int | None = None) -> str:
    """The setting with the highest mean validation GT success over its algorithms
    (ties: lower mean disagreement, then the earlier setting in ``settings``); settings without rows are skipped,
    and so are settings with a row trained on another reward model than today's, unless no setting has none.
    ``cells`` given (algorithms x seeds), a setting with fewer trained cells is skipped while one has them all:
    a partly run setting cannot win on the algorithm or seeds it has."""
    settings = [s for s in settings if any(row["setting"] == s for row in rows.values())]
    if not settings:
        raise ValueError("no ablation row to choose from")
    eligible = [s for s in settings if all(_current(row) for row in rows.values() if row["setting"] == s)]
    settings = eligible or settings
    if cells is not None:
        complete = [s for s in settings if sum(len(r["seeds"]) for r in rows.values() if r["setting"] == s) >= cells]
        settings = complete or settings
    def score(setting: str) -> tuple:  # means at the rows' 6 decimals: equal success is a tie, not float noise
        mine = [row for row in rows.values() if row["setting"] == setting]
        return (round(float(np.mean([r["gt_success_rate"]["mean"] for r in mine])), 6),
                -round(float(np.mean([r["disagreement_rate"]["mean"] for r in mine])), 6), -settings.index(setting))

    return max(settings, key=score)


def _pct(stats: dict) -> str:
    return f"{100 * stats['mean']:.1f} ± {100 * stats['std']:.1f} (best {100 * stats['best']:.1f})"


def markdown(rows: dict, chosen: str, representation: str, timesteps: int, validation_seed: int,
             missing: list[str] = (), trained: str | None = None, left_out: list[str] = (),
             pending: list[str] = (), done: dict[str, dict] | None = None) -> str:
    """The report; ``trained`` is the setting the main pipeline trains (``policy.setting``), named beside
    the chosen one; ``left_out``, ``pending``: revalidations not used and not run yet (see :func:`revalidated`);
    ``done``: those of an incomplete revalidation that could be used (:func:`revalidation_done`)."""
    lines = [
        "# Ablation: what makes the reward-state policy lift the cube",
        "",
        f"Generated by `dvc repro ablation/dvc.yaml`; do not edit. State `{representation}`, {timesteps} training "
        f"steps per cell. Figures are on validation episodes (seeds {validation_seed} + k), never the test seeds; "
        "mean ± std over seeds, and the best seed. GT = the simulator's ground truth (cube held and lifted); "
        "predicted = episodes the reward model ended; disagreement = episodes where the two differ.",
        "",
        "| setting | algorithm | GT success % | predicted success % | disagreement % | validation episodes (per seed) "
        "| first GT success (step, per seed) | actor kept (step, per seed) | overrides |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for row in rows.values():
        firsts = ", ".join("–" if f is None else str(f) for f in row["first_gt_success_step"])
        kept = ", ".join("last" if k is None else str(k) for k in row.get("kept_step", [None] * len(row["seeds"])))
        lines.append(f"| {row['setting']}{'' if _current(row) else ' †'}"
                     f"{' **(chosen)**' if row['setting'] == chosen else ''} | "
                     f"{row['algorithm'].upper()} | {_pct(row['gt_success_rate'])} | "
                     f"{_pct(row['predicted_success_rate'])} | {_pct(row['disagreement_rate'])} | "
                     f"{', '.join(str(n) for n in row.get('validation_episodes', []))} | {firsts} | {kept} | "
                     f"`{row['overrides'] or 'SB3 defaults, paper protocol'}` |")
    lines += [""]
    stale = [row for row in rows.values() if not _current(row)]
    if stale:
        models = sorted({h[:8] if h else "unrecorded" for row in stale for h in row.get("reward_models", [None])})
        lines += [f"† Trained with another reward model than today's (dvc.lock records {', '.join(models)}): a "
                  "classifier trained elsewhere (another CPU gives other weights) scores other poses, so these rows "
                  "are history, not comparable with the others, and cannot be chosen while a setting trained with "
                  "today's reward model has a row. `dvc repro ablation/dvc.yaml` re-runs them.", ""]
    revalidated_rows = [row for row in rows.values()
                        if any(v is not None for v in row.get("cell_validation_gt_success_rate", []))]
    if revalidated_rows:
        lines += ["Rows with more validation episodes than the others: their cells' kept actors were scored again "
                  "without retraining (`ablation/revalidation.yaml`, stage `ablation_revalidate`), on episodes whose "
                  "first ones are the cells' own; the cells' own GT success %: " + "; ".join(
                      f"{row['setting']} {row['algorithm'].upper()} " + ", ".join(
                          "–" if v is None else f"{100 * v:.1f}" for v in row["cell_validation_gt_success_rate"])
                      for row in revalidated_rows) + ".", ""]
    if left_out:
        lines += [f"Revalidations left out ({len(left_out)}: they scored another actor than the cell holds now, or their "
                  "first episodes differ from the cell's own; `dvc repro ablation/dvc.yaml` re-runs them): "
                  + ", ".join(left_out) + ".", ""]
    if pending:
        lines += [f"Revalidation incomplete ({len(pending)} cells still to score: " + ", ".join(pending) + "): until "
                  "every cell it covers is scored, the rows and the choice use the cells' own validation episodes."
                  + (" Scored so far (GT lifts of episodes): " + "; ".join(
                      f"{name} {d['gt_successes']} of {d['episodes']}" for name, d in (done or {}).items()) + "."
                     if done else ""), ""]
    lines += [f"Chosen on validation GT success (mean over algorithms and seeds): **{chosen}**.", ""]
    if trained is not None:
        lines += [f"The main pipeline trains `policy.setting` **{trained}**" + (
            "." if trained == chosen else f", not the chosen setting: its figures are for {trained} until the "
            f"profile names {chosen} and `dvc repro` re-runs the grid."), ""]
    if missing:
        lines += [f"Not run yet ({len(missing)} cells, left out of the rows above): " + ", ".join(missing) + ".", ""]
    return "\n".join(lines)


def _flat(overrides: dict, prefix: str = "") -> list[str]:
    """``{"arm": {"action_mode": "reach"}}`` -> ``["arm.action_mode reach"]`` (nested keys dotted, in order)."""
    items = []
    for key, value in overrides.items():
        if isinstance(value, dict) and value:
            items += _flat(value, f"{prefix}{key}.")
        else:
            items.append(f"{prefix}{key} {json.dumps(value, separators=(', ', ': '))}")
    return items


def _relative(setting: str, flat: dict[str, list[str]]) -> str:
    """What ``setting`` sets, said from the setting it extends: of the others whose keys it all sets too (fewer keys
    first, then a sibling with the same keys), the one with the most values in common (its *base*), then what
    differs: ``base + key value; ...``."""
    mine = flat[setting]
    keys = {item.split(" ", 1)[0] for item in mine}
    def key_set(other: str) -> set[str]:
        return {item.split(" ", 1)[0] for item in flat[other]}

    bases = [other for other, items in flat.items() if other != setting and items
             and key_set(other) <= keys and set(items) != set(mine)]
    bases = [other for other in bases if key_set(other) < keys] or bases  # a setting it extends, before a sibling
    if not bases:
        return "; ".join(item for item in mine if ".per_representation." not in item)
    base = max(bases, key=lambda other: len(set(flat[other]) & set(mine)))
    added = [item for item in mine if item not in flat[base] and ".per_representation." not in item]
    return f"`{base}` + " + "; ".join(added)


SUMMARY_START = "<!-- summary: generated from metrics/ablation.json (pepperlift.reporting.ablation.summary) -->"
SUMMARY_END = "<!-- summary end -->"


def summary(ablation: dict) -> str:
    """The one-screen summary of a study (``metrics/ablation.json`` as the report stage writes it): per setting,
    the validation GT success of each algorithm (mean over seeds, best seed) and what the setting sets. The first
    screen of docs/ablation.md is this block; tests/test_docs.py keeps the two equal."""
    rows, chosen = ablation["rows"], ablation["chosen"]
    settings = list(dict.fromkeys(row["setting"] for row in rows.values()))
    flat = {row["setting"]: _flat(row["overrides"]) for row in rows.values()}
    lines = [SUMMARY_START, "", "| setting | DDPG validation GT % (mean, best) | TD3 validation GT % (mean, best) | "
             "seeds × episodes | what it sets (over the base profile) |", "|---|---|---|---|---|"]
    for setting in settings:
        cells, episodes = [], ""
        for algorithm in ("ddpg", "td3"):
            row = rows.get(f"{setting}-{algorithm}")
            if row is None:
                cells.append("–")
                continue
            gt = row["gt_success_rate"]
            cells.append(f"{100 * gt['mean']:.1f}, {100 * gt['best']:.1f}" + ("" if _current(row) else " †"))
            episodes = f"{len(row['seeds'])} × {max(row.get('validation_episodes') or [0])}"
        sets = _relative(setting, flat)
        name = f"**{setting}** (chosen)" if setting == chosen else setting
        lines.append(f"| {name} | {cells[0]} | {cells[1]} | {episodes} | {sets or 'nothing: SB3 defaults, the paper protocol'} |")
    lines += ["", "† trained with an earlier reward model (not comparable with the other rows; `reports/ablation.md`).",
              "", SUMMARY_END]
    return "\n".join(lines)

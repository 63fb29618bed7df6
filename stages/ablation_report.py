"""Stage ablation_report (ablation/dvc.yaml): metrics/ablation.json and reports/ablation.md from every cell."""

from __future__ import annotations

import json
import sys

import yaml

from common import ROOT, all_or_nothing, exit_cleanly_on_sigterm, load_params
from pepperlift.reporting.ablation import aggregate, dep_hash, markdown, out_hash, parse_revalidation, revalidated, revalidation_done, winner
from pepperlift.core.io import atomic_write_bytes, write_json


def main() -> None:
    params = load_params()
    exit_cleanly_on_sigterm()
    cfg = params.ablation
    names = [f"{s}-{a}-{cfg.representation}-s{seed}" for s in cfg.run for a in cfg.algorithms for seed in cfg.seeds]
    paths = {name: ROOT / "metrics" / "ablation" / f"{name}.json" for name in names}
    missing = [name for name, path in paths.items() if not path.exists()]
    try:
        cells = [json.loads(path.read_text()) for name, path in paths.items() if name not in missing]
    except (OSError, ValueError) as error:
        print(f"error: cannot read an ablation cell: {error}", file=sys.stderr)
        raise SystemExit(2) from None
    if not cells:
        print(f"error: no ablation cell has run yet (metrics/ablation/ has none of {names})", file=sys.stderr)
        raise SystemExit(2)
    # Which reward model trained each cell: DVC's own record (each cell's models/reward dep in ablation/dvc.lock)
    # against today's (the output in dvc.lock). Not stage deps: a cell's lock entry changes only when the cell
    # re-runs, and then its metrics file (a dep) changes too; the same holds for models/reward.
    try:
        cell_lock = yaml.safe_load((ROOT / "ablation" / "dvc.lock").read_text()) or {}
        main_lock = yaml.safe_load((ROOT / "dvc.lock").read_text()) or {}
    except (OSError, yaml.YAMLError) as error:
        print(f"error: cannot read a dvc.lock: {error}", file=sys.stderr)
        raise SystemExit(2) from None
    # Revalidations (ablation/revalidation.yaml): more validation episodes for some settings' kept actors.
    try:
        episodes, settings = parse_revalidation(yaml.safe_load((ROOT / "ablation" / "revalidation.yaml").read_text()),
                                                list(cfg.run), cfg.validation_episodes)
        revalidated_names = [f"{s}-{a}-{cfg.representation}-s{seed}" for s in settings for a in cfg.algorithms
                             for seed in cfg.seeds]
        paths = {name: ROOT / "metrics" / "ablation_revalidation" / f"{name}.json" for name in revalidated_names}
        records = {name: json.loads(path.read_text()) for name, path in paths.items() if path.exists()}
    except (OSError, ValueError, yaml.YAMLError) as error:
        print(f"error: cannot read the revalidation: {error}", file=sys.stderr)
        raise SystemExit(2) from None
    cells, left_out, pending = revalidated(cells, records, cell_lock, cfg.representation, revalidated_names)
    done = revalidation_done(records, left_out, pending)
    reward_models = {(s, a, seed): dep_hash(cell_lock, f"ablation_cell@{s}-{a}-{seed}", "models/reward")
                     for s in cfg.run for a in cfg.algorithms for seed in cfg.seeds}
    current = out_hash(main_lock, "models/reward")
    rows = aggregate(cells, list(cfg.run), list(cfg.algorithms), reward_models, current)
    chosen = winner(rows, list(cfg.run), cells=len(cfg.algorithms) * len(cfg.seeds))
    manifest = ROOT / "models" / "reward" / "manifest.json"
    try:
        reward_model = json.loads(manifest.read_text())["chosen"]
    except (OSError, ValueError, KeyError) as error:
        print(f"error: cannot read the reward model's manifest {manifest.relative_to(ROOT)} ({error!r}); "
              "`dvc repro export_reward` makes it", file=sys.stderr)
        raise SystemExit(2) from None
    reward_model["md5"] = current
    study, report = ROOT / "metrics" / "ablation.json", ROOT / "reports" / "ablation.md"
    with all_or_nothing([], [study, report]):
        write_json(study, {"representation": cfg.representation, "timesteps": cfg.timesteps,
                                                       "validation_seed": cfg.validation_seed, "chosen": chosen,
                                                       "trained": params.policy.setting, "reward_model": reward_model,
                                                       "revalidation": {"episodes": episodes, "settings": settings,
                                                                        "left_out": left_out, "pending": pending,
                                                                        "done": done},
                                                       "rows": rows, "missing": missing})
        text = markdown(rows, chosen, cfg.representation, cfg.timesteps, cfg.validation_seed, missing,
                        trained=params.policy.setting, left_out=left_out, pending=pending, done=done)
        text += (f"Today's reward model: {reward_model['config']}, round {reward_model.get('round', 1)} "
                 f"({reward_model.get('mined_frames', 0)} mined hard frames), md5 {(current or 'unrecorded')[:8]}.\n")
        atomic_write_bytes(report, text.encode())
    print(text)


if __name__ == "__main__":
    main()

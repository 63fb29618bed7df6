"""Stage ablation_report (ablation/dvc.yaml): metrics/ablation.json and reports/ablation.md from every cell."""

from __future__ import annotations

import json
import sys

from common import ROOT, load_params
from pepperlift.ablation import aggregate, markdown, winner
from pepperlift.io import atomic_write_bytes, write_json


def main() -> None:
    params = load_params()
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
    rows = aggregate(cells, list(cfg.run), list(cfg.algorithms))
    chosen = winner(rows, list(cfg.run))
    reward_model = json.loads((ROOT / "models" / "reward" / "manifest.json").read_text())["chosen"]
    write_json(ROOT / "metrics" / "ablation.json", {"representation": cfg.representation, "timesteps": cfg.timesteps,
                                                   "validation_seed": cfg.validation_seed, "chosen": chosen,
                                                   "trained": params.policy.setting, "reward_model": reward_model,
                                                   "rows": rows, "missing": missing})
    text = markdown(rows, chosen, cfg.representation, cfg.timesteps, cfg.validation_seed, missing,
                    trained=params.policy.setting)
    text += (f"Reward model of every cell: {reward_model['config']}, round {reward_model.get('round', 1)} "
             f"({reward_model.get('mined_frames', 0)} mined hard frames).\n")
    atomic_write_bytes(ROOT / "reports" / "ablation.md", text.encode())
    print(text)


if __name__ == "__main__":
    main()

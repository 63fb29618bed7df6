"""An ablation cell's policy on the **test** episodes (seeds ``evaluation.seed + k``), after the study chose
its setting on validation episodes. A probe for the issue's figures until the main pipeline is re-run with
that setting; writes metrics/ablation_probes/<cell>-test.json.

    python benchmarks/ablation_on_test.py --setting reach_pad_demos --cell reach_pad_demos-ddpg-rewards15-s0 [--episodes 100]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "stages"))

from common import load_params  # noqa: E402
from pepperlift.env import EnvSettings  # noqa: E402
from pepperlift.evaluation import evaluate, summarize  # noqa: E402
from pepperlift.io import write_json  # noqa: E402
from pepperlift.policy import build_env, grid_params, load_policy  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--setting", required=True)
    parser.add_argument("--cell", required=True, help="a folder name under models/ablation/")
    parser.add_argument("--episodes", type=int, default=100)
    args = parser.parse_args()
    params = load_params(then=lambda base: grid_params(base, args.setting))
    if not (ROOT / "models" / "ablation" / args.cell).is_dir():
        cells = sorted(path.name for path in (ROOT / "models" / "ablation").glob("*") if path.is_dir())
        raise SystemExit(f"error: no ablation cell {args.cell!r} under models/ablation/ (there: {cells}); "
                         "run `dvc repro ablation/dvc.yaml` or `dvc pull` first")
    model, _ = load_policy(ROOT / "models" / "ablation" / args.cell)
    env = build_env(EnvSettings.from_params(params, ROOT / "models" / "reward"), params.ablation.representation,
                    ROOT / "models" / "representations" / params.ablation.representation)
    try:
        summary = summarize(evaluate(model, env, 1, params.evaluation.seed, args.episodes))
    finally:
        env.close()
    write_json(ROOT / "metrics" / "ablation_probes" / f"{args.cell}-test.json",
               {"cell": args.cell, "setting": args.setting, "test_seed": params.evaluation.seed, **summary})
    print(f"{args.cell} on test: GT success {summary['gt_success_rate']:.3f} {summary['gt_success_ci95']}, "
          f"predicted {summary['predicted_success_rate']:.3f}, disagreement {summary['disagreement_rate']:.3f} "
          f"over {summary['episodes']} episodes")


if __name__ == "__main__":
    main()

"""Stage train_policy (a DVC matrix cell): train one algorithm x representation x seed policy.

Writes models/policies/<cell>/ (policy.zip + sha256 manifest + episodes.csv),
metrics/policies/<cell>.json (budget, protocol deviations, speed, training success) and
reports/policies/<cell>/ (dvclive training curves).
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
from pathlib import Path

from common import ROOT, exit_cleanly_on_sigterm, load_params
from pepperlift.artifacts import ArtifactError
from pepperlift.config import ConfigError, Params, with_policy_setting
from pepperlift.env import EnvSettings
from pepperlift.io import write_json
from pepperlift.policy import TrainSpec, save_policy, train_policy


def load_grid_params() -> Params:
    """params.yaml with ``ablation.settings[policy.setting]`` merged in (exit 2 naming a bad key)."""
    try:
        return with_policy_setting(load_params())
    except ConfigError as error:
        print(f"error: {error}", file=sys.stderr)
        raise SystemExit(2) from None


def parse_cell(params) -> TrainSpec:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--algo", required=True)
    parser.add_argument("--representation", required=True)
    parser.add_argument("--seed", type=int, required=True)
    args = parser.parse_args()
    cfg = params.policy
    for value, allowed, key in ((args.algo, cfg.algorithms, "algorithms"),
                                (args.representation, cfg.representations, "representations")):
        if value not in allowed:
            print(f"error: {value!r} is not in policy.{key} {list(allowed)}", file=sys.stderr)
            raise SystemExit(2)
    seeds = [seed for algo, rep, seed in cfg.cells() if (algo, rep) == (args.algo, args.representation)]
    if args.seed not in seeds:
        print(f"error: seed {args.seed} is not one of {args.representation}'s seeds {seeds} (policy.seeds, "
              "policy.extra_seeds)", file=sys.stderr)
        raise SystemExit(2)
    return TrainSpec.from_params(params, args.algo, args.representation, args.seed)


def main() -> None:
    params = load_grid_params()
    spec = parse_cell(params)
    exit_cleanly_on_sigterm()
    settings = EnvSettings.from_params(params, ROOT / "models" / "reward", reward_threads=1)
    resource = ROOT / "models" / "representations" / spec.representation
    model_dir = ROOT / "models" / "policies" / spec.name
    live_dir = ROOT / "reports" / "policies" / spec.name
    live_dir.parent.mkdir(parents=True, exist_ok=True)
    for leftover in live_dir.parent.glob(f".{spec.name}.*"):  # a killed (SIGKILL) run's staging folder
        shutil.rmtree(leftover, ignore_errors=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{spec.name}.", dir=live_dir.parent))
    from dvclive import Live

    metrics = ROOT / "metrics" / "policies" / f"{spec.name}.json"
    try:
        with Live(dir=str(staging), save_dvc_exp=False, dvcyaml=None, report=None) as live:
            model, log, summary = train_policy(spec, settings, resource, live,
                                               progress=lambda steps, episodes: print(
                                                   f"{spec.name}: {steps} steps, {episodes} episodes", flush=True))
        save_policy(model, model_dir, spec, {"episodes.csv": log.csv()})
        if live_dir.exists():
            shutil.rmtree(live_dir)
        staging.rename(live_dir)
        write_json(metrics, summary)
    except BaseException as error:
        # Nothing partial stays at the final paths: all three outputs or none.
        shutil.rmtree(staging, ignore_errors=True)
        for path in (model_dir, live_dir):
            shutil.rmtree(path, ignore_errors=True)
        if metrics.is_file():
            metrics.unlink()
        if isinstance(error, ArtifactError):
            print(f"error: {error}", file=sys.stderr)
            raise SystemExit(2) from None
        raise
    print(f"{spec.name}: {summary['timesteps']} steps in {summary['train_seconds']} s, "
          f"{summary['episodes']} episodes, GT success {summary['gt_success_rate']:.3f}")


if __name__ == "__main__":
    main()

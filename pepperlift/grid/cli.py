"""``python -m pepperlift.grid run``: the command line of the scale-out (docs/scaleout.md)."""

from __future__ import annotations

import argparse
import sys
from dataclasses import asdict
from pathlib import Path

import yaml

from pepperlift.core.io import write_json
from pepperlift.grid.dvc import GridError, Stage
from pepperlift.grid.resources import policy_resources
from pepperlift.grid.scheduler import GridInterrupted, run


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m pepperlift.grid", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    go = sub.add_parser("run", help="reproduce the pipeline with its stale stages as Ray tasks")
    go.add_argument("--address", default=None, help="auto, HOST:PORT or ray://HOST:PORT (default: a local cluster)")
    go.add_argument("--remote", default=None, help="a DVC remote of this repository (default: a local folder)")
    go.add_argument("--dvcfile", default="dvc.yaml", help="the pipeline file (default dvc.yaml)")
    go.add_argument("--workspaces", default=None, help="where workspaces go on each node (default: "
                                                       "$PEPPERLIFT_GRID_WORKSPACES there, else its temp dir)")
    go.add_argument("--record", type=Path, default=None, help="write per-stage timings and nodes to this JSON file")
    args = parser.parse_args(argv)
    root = Path.cwd()
    try:
        from pepperlift.config.base import ConfigError
        from pepperlift.config.params import parse_params

        try:
            params = parse_params(yaml.safe_load((root / "params.yaml").read_text()))
        except (ConfigError, OSError, yaml.YAMLError):
            params = None
            print("grid: no pepperlift params.yaml here: one CPU per stage", file=sys.stderr)
        import ray

        shape: dict = {}

        def resources(stage: Stage) -> dict:  # the cluster's shape is known once Ray is up
            if params is None:
                return {"num_cpus": 1}
            if "options" not in shape:
                shape["options"] = policy_resources(params, [n["Resources"] for n in ray.nodes() if n["Alive"]])
            return shape["options"](stage)

        try:
            outcome = run(root, args.address, args.remote, args.dvcfile, resources, args.workspaces)
        except GridInterrupted as stop:
            outcome = stop.outcome
    except GridError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    interrupted = "interrupted" in outcome.state.values()
    if interrupted:
        print("grid: stopped by Ctrl-C; what ran is recorded, `grid run` again runs the rest", file=sys.stderr)
    counts = {state: sum(s == state for s in outcome.state.values()) for state in sorted(set(outcome.state.values()))}
    print("grid: " + ", ".join(f"{n} {state}" for state, n in counts.items()))
    for name, error in outcome.errors.items():
        tail = "\n".join("    " + line for line in error.strip().splitlines()[-20:])
        print(f"grid: failed: {name}:\n{tail}", file=sys.stderr)
    if args.record is not None:
        write_json(args.record, asdict(outcome))
    return 130 if interrupted else 0 if outcome.ok else 1

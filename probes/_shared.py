"""What the probes share (``from _shared import ...``: a script's own folder is first on its import path).

Importing it pins the numerical kernels first, as every stage does (:mod:`pepperlift.core.numerics`). Then: the
params as the stages read them (:func:`load_params`), one trained cell's arguments, folder, episode seeds and the
name of what a probe writes, and what a cube is doing at one step (read from the simulator by a probe, never by the
pipeline). Off the training path: nothing in the pipeline imports it.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path

from pepperlift.core import numerics

numerics.pin()  # before TensorFlow, torch or MKL load (they read these variables once)

from pepperlift.config.base import ConfigError  # noqa: E402
from pepperlift.config.params import Params, read_params  # noqa: E402
from pepperlift.sim.task import cube_lifted  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


def load_params(then: Callable[[Params], Params] | None = None) -> Params:
    """The repository's params.yaml, validated, then ``then(params)``; exit 2 naming the bad key."""
    try:
        return read_params(ROOT / "params.yaml", then)
    except ConfigError as error:
        print(f"error: {error}", file=sys.stderr)
        raise SystemExit(2) from None


def add_cell_arguments(parser: argparse.ArgumentParser, episodes: int) -> None:
    """``--setting``, ``--cell``, ``--episodes`` (default ``episodes``), ``--models`` and ``--split``."""
    parser.add_argument("--setting", required=True, help="the ablation setting the cell was trained with")
    parser.add_argument("--cell", required=True, help="a folder name under models/<models>/")
    parser.add_argument("--episodes", type=int, default=episodes)
    parser.add_argument("--models", choices=("ablation", "policies"), default="ablation",
                        help="models/ablation (a study cell, default) or models/policies (the main pipeline's)")
    parser.add_argument("--split", choices=("test", "validation"), default="test")


def parse_cell_arguments(parser: argparse.ArgumentParser) -> argparse.Namespace:
    """The parsed arguments, refusing ``--episodes`` < 1 and a cell with no folder before anything runs."""
    args = parser.parse_args()
    if args.episodes < 1:
        parser.error(f"--episodes must be at least 1, got {args.episodes}")
    folder = ROOT / "models" / args.models
    if not (folder / args.cell).is_dir():
        cells = sorted(path.name for path in folder.glob("*") if path.is_dir())
        parser.exit(2, f"error: no cell {args.cell!r} under models/{args.models}/ (there: {cells}); run "
                       f"`dvc repro{' ablation/dvc.yaml' if args.models == 'ablation' else ''}` or `dvc pull` first\n")
    return args


def cell_folder(args: argparse.Namespace) -> Path:
    """models/<models>/<cell>."""
    return ROOT / "models" / args.models / args.cell


def first_seed(params, split: str) -> int:
    """The first episode seed of ``split``: the evaluation's for test, the ablation study's for validation."""
    return params.evaluation.seed if split == "test" else params.ablation.validation_seed


def output_name(args: argparse.Namespace) -> str:
    """[policies-]<cell>-<split>: the file stem a benchmark writes for this cell."""
    return f"{'policies-' if args.models == 'policies' else ''}{args.cell}-{args.split}"


def play_cell(params, policy, episodes: int, seed: int) -> dict:
    """``summarize`` of ``policy``'s deterministic episodes (seeds ``seed + k``, at least ``episodes``) in the
    env of the study's representation (``ablation.representation``)."""
    from pepperlift.rl.env import EnvSettings
    from pepperlift.rl.evaluation import summarize
    from pepperlift.rl.training import play

    representation = params.ablation.representation
    return summarize(play(policy, EnvSettings.from_params(params, ROOT / "models" / "reward"), representation,
                          ROOT / "models" / "representations" / representation, 1, seed, episodes))


def probe_record(args: argparse.Namespace, seed: int) -> dict:
    """The fields every probe record of a cell starts with: cell, setting, models folder and first seed."""
    return {"cell": args.cell, "setting": args.setting, "models": f"models/{args.models}", f"{args.split}_seed": seed}


def in_hand_in_air(cube, table_top_z: float, grasp) -> bool:
    """``cube`` is lifted, off the table and touched by the hand at this step, held by the GT predicate's
    contact count or not."""
    return bool(cube_lifted(cube, table_top_z, grasp)) and not cube.touches_table and cube.hand_contacts > 0

"""Saving and safe loading of trained policies.

Policies are saved as SB3 zips, which contain cloudpickled objects: :func:`load_policy` loads one only after its
sha256 matches the manifest written next to it by :func:`save_policy`. Never load policy files from untrusted
sources. The zips are canonical (:func:`policy_zip`): a rerun that trains the same weights writes the same bytes.
"""

from __future__ import annotations

import json
import re
import tempfile
from pathlib import Path

from pepperlift.core.artifacts import read_manifest, verified_file, write_manifest
from pepperlift.core.io import canonical_zip, staged_folder
from pepperlift.rl.spec import ALGORITHMS, PolicyError, TrainSpec, algorithm_class
from pepperlift.rl.training import build_env

POLICY_FILE = "policy.zip"
#: Beside it in a cell trained from demonstrations: the same model right after the demonstrations' pre-training,
#: before any RL step (the behaviour-cloning-only control, scored on the same test episodes).
CLONED_FILE = "cloned.zip"


_ADDRESS = re.compile(r" at 0x[0-9a-f]+")


def _canonical_sb3_entry(name: str, data: bytes) -> bytes:
    """One entry of an SB3 zip without what changes from save to save: ``data``'s ``start_time`` (the training's
    start, which ``learn`` sets again) and the memory addresses in the readable descriptions SB3 writes beside
    each pickled object (the loader reads only ``:serialized:``); ``system_info.txt`` without its OS line (the
    kernel build: the same policy trained on another machine is the same file)."""
    if name == "data":
        saved = json.loads(data)
        if "start_time" in saved:
            saved["start_time"] = 0
        for value in saved.values():
            if isinstance(value, dict) and ":serialized:" in value:
                value.update({key: _ADDRESS.sub(" at 0x0", text) for key, text in value.items()
                              if key != ":serialized:" and isinstance(text, str)})
        return json.dumps(saved, indent=4).encode()  # as SB3 writes it
    if name == "system_info.txt":
        return b"".join(line for line in data.splitlines(keepends=True) if not line.startswith(b"- OS:"))
    return data


def policy_zip(model) -> bytes:
    """The SB3 zip of ``model`` as it is now, canonical: it depends on the policy only (no save time or memory
    addresses: :func:`_canonical_sb3_entry`), so a rerun that trains the same weights writes the same bytes."""
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / POLICY_FILE
        model.save(path)
        return canonical_zip(path, _canonical_sb3_entry).read_bytes()


def save_policy(model, out_dir: Path, spec: TrainSpec, extra_files: dict[str, bytes] | None = None,
                cloned: bytes | None = None) -> Path:
    """Write ``policy.zip`` (:func:`policy_zip`), ``cloned.zip`` when ``cloned`` is given (the model after its
    demonstrations, :data:`CLONED_FILE`), the extra files and a sha256 manifest into ``out_dir``, atomically."""
    files = {POLICY_FILE: policy_zip(model), **({CLONED_FILE: cloned} if cloned is not None else {}),
             **(extra_files or {})}
    with staged_folder(out_dir) as staging:
        for name, data in files.items():
            (staging / name).write_bytes(data)
        write_manifest(staging, list(files), algorithm=spec.algorithm,
                       representation=spec.representation, seed=spec.seed, timesteps=spec.timesteps)
    return Path(out_dir)


def load_policy(folder: Path, env=None, file: str = POLICY_FILE):
    """Load a policy saved by :func:`save_policy` (``file``: :data:`POLICY_FILE`, or :data:`CLONED_FILE` for the
    model after its demonstrations), after checking its sha256 (SB3 zips hold pickles)."""
    folder = Path(folder)
    manifest = read_manifest(folder, PolicyError)
    algorithm = manifest.get("algorithm")
    if algorithm not in ALGORITHMS:
        raise PolicyError(f"{folder}: manifest names unknown algorithm {algorithm!r}")
    path = verified_file(folder, file, PolicyError)
    try:
        return algorithm_class(algorithm).load(path, env=env, device="cpu"), manifest
    except Exception as error:  # SB3/zipfile/torch raise many kinds
        raise PolicyError(f"{path}: cannot be loaded as an SB3 {ALGORITHMS[algorithm]} policy ({error})") from None


def load_trained_cell(spec: TrainSpec, settings, policies: Path, representations: Path):
    """The trained policy of grid cell ``spec`` from ``policies/<cell>`` (manifest checked against the cell), its
    manifest, and a fresh env of its representation (from ``representations/<name>``), with torch limited to the
    cell's threads. PolicyError if the policy is missing, tampered with or another cell's."""
    import torch

    torch.set_num_threads(spec.torch_threads)
    model, manifest = load_policy(Path(policies) / spec.name)
    if (manifest["representation"], manifest["seed"]) != (spec.representation, spec.seed):
        raise PolicyError(f"{Path(policies) / spec.name}: manifest says {manifest['representation']} seed "
                          f"{manifest['seed']}, not the cell's {spec.representation} seed {spec.seed}")
    return model, manifest, build_env(settings, spec.representation, Path(representations) / spec.representation)

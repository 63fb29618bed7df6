"""The CI reproducibility checks: the smoke pipeline through DVC in a temporary copy of the repository.

One smoke `dvc repro` is shared by every check (the module's ``repo`` fixture). Each check starts from
that reproduced state and puts it back when it is done (params restored, outputs checked out or
restored from DVC's run cache, asserted up to date), so the checks can run in any order or alone:
full repro, no-op repro, metrics, outputs, targeted re-runs after param changes, bad input, faults,
and a rebuild from scratch (which works on its own copy). Each check's time is printed by pytest's
``--durations`` (the README test command passes it).
"""

from __future__ import annotations

import csv
import hashlib
import json
import math
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
import yaml

from conftest import ROOT, default_signals, smoke_copy

BIN = Path(sys.executable).parent
ENV = {**os.environ, "PATH": f"{BIN}{os.pathsep}{os.environ['PATH']}", "PYTHONUNBUFFERED": "1"}
CELL = "ddpg-rewards15-s0"
CELL_ARGS = ["--algo", "ddpg", "--representation", "rewards15", "--seed", "0"]


def run(repo: Path, *args: str, timeout: int = 3600, check: bool = True) -> subprocess.CompletedProcess:
    result = subprocess.run(list(args), cwd=repo, env=ENV, stdin=subprocess.DEVNULL, capture_output=True,
                            text=True, timeout=timeout)
    if check and result.returncode != 0:
        raise AssertionError(f"{' '.join(args)} failed ({result.returncode}):\n{result.stdout[-3000:]}\n"
                             f"{result.stderr[-3000:]}")
    return result


def dvc(repo: Path, *args: str, **kwargs) -> subprocess.CompletedProcess:
    return run(repo, str(BIN / "dvc"), *args, **kwargs)


def ran(result: subprocess.CompletedProcess) -> set[str]:
    """Stages that `dvc repro` actually ran (not skipped, not restored from the run cache)."""
    return set(re.findall(r"^Running stage '([^']+)'", result.stdout, re.MULTILINE))


def ran_or_restored(result: subprocess.CompletedProcess) -> set[str]:
    """Stages that ran, or whose locked outputs DVC checked out of its cache instead of running them."""
    return ran(result) | set(re.findall(r"^Stage '([^']+)' is cached - skipping run", result.stdout, re.MULTILINE))


def stage_names(repo: Path) -> set[str]:
    return set(dvc(repo, "stage", "list", "--name-only").stdout.split())


def tree_hashes(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def files(root: Path) -> dict[str, str]:
    """sha256 of every file the pipeline writes (data, models, metrics, reports)."""
    return {f"{name}/{path}": digest for name in ("data", "models", "metrics", "reports")
            for path, digest in tree_hashes(root / name).items()}


def snapshot(repo: Path) -> dict[str, str]:
    """``files`` and the lock: everything a failed stage must leave as it was."""
    return files(repo) | {"dvc.lock": hashlib.sha256((repo / "dvc.lock").read_bytes()).hexdigest()}


def run_cache_entries(repo: Path) -> int:
    runs = repo / ".dvc" / "cache" / "runs"
    return sum(1 for p in runs.rglob("*") if p.is_file()) if runs.exists() else 0


def edit_params(repo: Path, path: str, value) -> None:
    data = yaml.safe_load((repo / "params.yaml").read_text())
    *parents, leaf = path.split(".")
    node = data
    for part in parents:
        node = node[part]
    if value is KeyError:
        del node[leaf]
    else:
        node[leaf] = value
    (repo / "params.yaml").write_text(yaml.safe_dump(data, sort_keys=False))


def up_to_date(root: Path) -> bool:
    return "up to date" in dvc(root, "status", "dvc.yaml").stdout


KEPT = ("params.yaml", "dvc.lock", "metrics", "reports")  # what a check may change besides DVC's cached outputs


@contextmanager
def restored(root: Path):
    """Whatever the block changes (params, the lock, outputs), the reproduced state is put back afterwards
    without running anything: the files DVC does not cache are copied back, the cached ones checked out
    of DVC's cache by the original lock; then the pipeline is asserted up to date."""
    backup = root.parent / f"backup-{time.monotonic_ns()}"
    backup.mkdir()
    for name in KEPT:
        (shutil.copytree if (root / name).is_dir() else shutil.copy2)(root / name, backup / name)
    try:
        yield
    finally:
        for name in KEPT:
            if (root / name).is_dir():
                shutil.rmtree(root / name)
            (shutil.copytree if (backup / name).is_dir() else shutil.copy2)(backup / name, root / name)
        shutil.rmtree(backup)
        dvc(root, "checkout", "--force", "dvc.yaml")
    assert up_to_date(root)


@contextmanager
def edited(root: Path, changes: dict):
    """params.yaml with ``changes`` (dotted path -> value) inside the block; afterwards all is as before."""
    with restored(root):
        for path, value in changes.items():
            edit_params(root, path, value)
        yield


@pytest.fixture(scope="module")
def repo(tmp_path_factory):
    """A fresh copy of the repository (tracked and unignored files), on the smoke profile, reproduced."""
    root = smoke_copy(tmp_path_factory.mktemp("pipeline") / "repo")
    start = time.perf_counter()
    first = dvc(root, "repro")
    print(f"\nfull smoke `dvc repro`: {time.perf_counter() - start:.0f} s", file=sys.stderr)
    return {"root": root, "first": first}


def test_repro_runs_every_stage_and_leaves_a_clean_status(repo):
    root = repo["root"]
    assert ran(repo["first"]) == stage_names(root)
    assert "up to date" in dvc(root, "status", "dvc.yaml").stdout


def test_second_repro_runs_no_stage(repo):
    assert ran(dvc(repo["root"], "repro")) == set()


def test_metrics_show_is_a_small_headline_table_with_finite_values(repo):
    """Plain `dvc metrics show`: one row per (algorithm, representation) plus the reward model, <= 15 columns."""
    root = repo["root"]
    params = yaml.safe_load((root / "params.yaml").read_text())
    cells = [f"{a}-{r}" for a in params["policy"]["algorithms"] for r in params["policy"]["representations"]]
    shown = json.loads(dvc(root, "metrics", "show", "--json").stdout)
    entries = {name: entry for workspace in shown.values() for name, entry in workspace["data"].items()}
    assert set(entries) == {f"metrics/headline/{c}.json" for c in cells} | {"metrics/headline_reward_model.json"}
    columns = set()
    for name, entry in entries.items():
        assert "error" not in entry, (name, entry)
        for key, value in entry["data"].items():
            assert value is None or (isinstance(value, (int, float)) and math.isfinite(value)), (name, key, value)
            columns.add(key)
    assert len(columns) + 1 <= 15, sorted(columns)  # + the Path column
    table = dvc(root, "metrics", "show").stdout.splitlines()
    assert len(table) == len(entries) + 1 and len(table[0].split()) == len(columns) + 1


def test_results_have_the_full_schema_and_the_report_every_cell(repo):
    from pepperlift.host import cpu
    from pepperlift.report import FIGURES, PAPER_LABELS

    root = repo["root"]
    params = yaml.safe_load((root / "params.yaml").read_text())
    results = json.loads((root / "metrics" / "results.json").read_text())
    report = (root / "reports" / "results.md").read_text()
    for rep in params["policy"]["representations"]:
        assert f"| {PAPER_LABELS[rep]} |" in report
        for algo in params["policy"]["algorithms"]:
            cell = results["cells"][f"{algo}-{rep}"]
            for figure in FIGURES:
                assert set(cell[figure]) == {"mean", "std", "min", "max"} and figure in cell["best"]
            assert cell["paper"] is not None and cell["paper_protocol"] is False and cell["deviations"]
    for algo in params["policy"]["algorithms"]:
        assert f"{algo.upper()} avg. task success %" in report
    assert "†" in report  # smoke cells are all off the paper protocol, and marked
    assert results["host"] == cpu()  # where the figures were computed (TensorFlow differs by CPU)
    for name in ("training_curves.png", "test_curves.png", "success_by_representation.png"):
        assert (root / "reports" / "results" / name).stat().st_size > 1000
    film_stages = {s for s in stage_names(root) if s.startswith("film_policy")}
    assert film_stages == {f"film_policy@{a}-{r}-{s}" for a in params["policy"]["algorithms"]
                           for r in params["evaluation"]["filmstrip_representations"] for s in params["policy"]["seeds"]}
    lock = yaml.safe_load((root / "dvc.lock").read_text())["stages"]
    for stage in film_stages:
        folder = root / lock[stage]["outs"][0]["path"]
        filmed = json.loads((folder / "episodes.json").read_text())
        with open(root / "reports" / "eval" / f"{filmed['cell']}.csv", newline="") as handle:
            rows = list(csv.DictReader(handle))
        outcomes = {o for o in ("success", "failure") if o in filmed}
        assert outcomes, filmed  # every test episode is one or the other
        for outcome in ("success", "failure"):
            assert (folder / f"{outcome}.png").is_file() == (outcome in outcomes)
            if outcome in outcomes:  # the replay is the evaluation's episode: same outcome, same length
                row = next(r for r in rows if int(r["seed"]) == filmed[outcome]["episode_seed"])
                assert filmed[outcome]["gt_success"] == (outcome == "success") == (row["gt_success"] == "1")
                assert filmed[outcome]["length"] == int(row["length"])
    for rep in params["evaluation"]["filmstrip_representations"]:  # the report names the best cell's strips
        named = results["filmstrips"][rep]
        assert named["folder"] == f"reports/filmstrips/{named['cell']}" and named["cell"] in report
        for outcome in ("success", "failure"):
            assert (outcome in named) == (root / named["folder"] / f"{outcome}.png").is_file()


def test_every_trained_policy_loads_and_acts(repo):
    from pepperlift.env import EnvSettings
    from pepperlift.config import parse_params
    from pepperlift.policy import build_env, load_policy

    root = repo["root"]
    params = parse_params(yaml.safe_load((root / "params.yaml").read_text()))
    settings = EnvSettings.from_params(params, root / "models" / "reward")
    for folder in sorted((root / "models" / "policies").iterdir()):
        model, manifest = load_policy(folder)
        env = build_env(settings, manifest["representation"], root / "models" / "representations" /
                        manifest["representation"])
        try:
            observation, _ = env.reset(seed=0)
            action, _ = model.predict(observation, deterministic=True)
            assert env.action_space.contains(np.asarray(action, np.float32)), folder.name
            env.step(action)
        finally:
            env.close()


def test_an_evaluation_param_reruns_only_those_evaluations_and_the_report(repo):
    """A representation's own test-episode count re-runs its evaluation cells and the report, nothing else."""
    root = repo["root"]
    with edited(root, {"evaluation.min_episodes.pca50": 2}):
        reran = ran(dvc(root, "repro"))
    expected = {s for s in stage_names(root) if s.startswith("evaluate_policy@") and "-pca50-" in s} | {"report"}
    assert reran == expected and len(expected) == 3


def test_a_pca_param_reruns_only_the_pca_cells(repo):
    root = repo["root"]
    with edited(root, {"representations.pca.width": 80, "representations.pca.height": 60}):
        reran = ran(dvc(root, "repro"))
    names = stage_names(root)
    expected = ({s for s in names if s.startswith("prepare_representation@")}
                | {s for s in names if s.startswith(("train_policy@", "evaluate_policy@")) and "-pca50-" in s}
                | {"report"})
    assert reran == expected  # the other representations' folders came out identical: no retraining


def test_a_reward_export_param_reruns_only_the_export(repo):
    root = repo["root"]
    with edited(root, {"reward.latency_repeats": 7}):
        assert ran(dvc(root, "repro")) == {"export_reward"}  # the re-export is byte-identical
        assert up_to_date(root)


BAD_PARAMS = [
    ("policy.n_envs", "2", "policy.n_envs", ["stages/train_policy.py", *CELL_ARGS]),                   # wrong type
    ("evaluation.timesteps", 0, "evaluation.timesteps", ["stages/evaluate_policy.py", *CELL_ARGS]),    # zero
    ("capture.sessions", -3, "capture.sessions", ["stages/capture.py"]),                                # negative
    ("policy.algorithms", ["ddpg", "ppo"], "policy.algorithms", ["stages/report.py"]),                  # unknown
    ("policy.demonstrations.per_representation", {"pixels_1x1": {"episodes": 2}},                    # unknown
     "policy.demonstrations: per_representation: unknown representation", ["stages/train_policy.py", *CELL_ARGS]),
    ("ablation.representation", "pca51", "ablation.representation: unknown representation",          # unknown
     ["stages/ablation_cell.py", "--setting", "sb3_defaults", "--algo", "ddpg", "--seed", "0"]),
    ("policy.hyperparameters", {"learning_rate": "1e-3"}, "policy.hyperparameters",                    # YAML 1.1
     ["stages/train_policy.py", *CELL_ARGS]),
    ("evaluation.timestep", 30, "evaluation.timestep", ["stages/evaluate_policy.py", *CELL_ARGS]),     # typo key
    ("env", KeyError, "env", ["stages/train_policy.py", *CELL_ARGS]),                                  # missing
]


@pytest.mark.parametrize("path, value, key, command", BAD_PARAMS, ids=[case[0] for case in BAD_PARAMS])
def test_bad_params_fail_naming_the_key_before_any_side_effect(repo, path, value, key, command):
    root = repo["root"]
    original = (root / "params.yaml").read_text()
    before = snapshot(root)
    try:
        edit_params(root, path, value)
        result = run(root, sys.executable, *command, check=False, timeout=300)
    finally:
        (root / "params.yaml").write_text(original)
    assert result.returncode == 2, result.stderr[-2000:]
    assert f"params.yaml: {key}" in result.stderr
    assert snapshot(root) == before


def test_bad_params_through_dvc_change_no_lock_and_no_run_cache(repo):
    root = repo["root"]
    original, lock = (root / "params.yaml").read_text(), (root / "dvc.lock").read_bytes()
    runs, before = run_cache_entries(root), files(root)
    with edited(root, {"policy.n_envs": "two"}):
        result = dvc(root, "repro", check=False)
        # Checked before anything is restored: DVC itself cleared the failing stages' outputs (they are in
        # its cache), but the stage wrote nothing new and changed no file, the lock or the run cache.
        after = files(root)
        assert result.returncode != 0 and "params.yaml: policy.n_envs" in result.stdout + result.stderr
        assert (root / "dvc.lock").read_bytes() == lock and run_cache_entries(root) == runs
        assert set(after) <= set(before) and all(before[name] == digest for name, digest in after.items())
    assert (root / "params.yaml").read_text() == original


def _cell_outputs(root: Path) -> list[Path]:
    return [root / "models" / "policies" / CELL, root / "reports" / "policies" / CELL,
            root / "metrics" / "policies" / f"{CELL}.json"]


def _env_workers(pid: int) -> list[str]:
    """PIDs of the stage's spawned environment processes."""
    result = subprocess.run(["pgrep", "-P", str(pid), "-f", "spawn_main"], capture_output=True, text=True)
    return result.stdout.split()


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_interrupted_training_leaves_nothing_and_reruns(repo, signum):
    root = repo["root"]
    episodes = (root / "models" / "policies" / CELL / "episodes.csv").read_text()
    process = subprocess.Popen([sys.executable, "stages/train_policy.py", *CELL_ARGS], cwd=root, env=ENV,
                               stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                               start_new_session=True, preexec_fn=default_signals)
    deadline = time.time() + 180
    while len(_env_workers(process.pid)) < 2 and time.time() < deadline:
        time.sleep(0.2)
    time.sleep(2)  # the subprocess envs are up: training is under way
    assert process.poll() is None, "training ended before it could be interrupted"
    os.killpg(process.pid, signum) if signum == signal.SIGINT else os.kill(process.pid, signum)
    output = process.communicate(timeout=120)[0].decode()
    assert process.returncode != 0, output[-2000:]
    assert not any(path.exists() for path in _cell_outputs(root)), output[-2000:]
    assert not list((root / "reports" / "policies").glob(".*")) and not list((root / "models" / "policies").glob(".*"))
    time.sleep(1)
    assert _env_workers(process.pid) == []
    # The locked outputs are still in DVC's cache, so `dvc repro` checks them out instead of retraining.
    assert f"train_policy@{CELL[:-3]}-0" in ran_or_restored(dvc(root, "repro"))
    assert all(path.exists() for path in _cell_outputs(root))
    assert "up to date" in dvc(root, "status", "dvc.yaml").stdout
    if signum == signal.SIGINT:  # really retrain once: same seed, same machine -> the same episodes (2 envs)
        # (policy.zip's own zip timestamps differ, so the retrained state is put back, not re-evaluated)
        with restored(root):
            leftover = root / "reports" / "policies" / f".{CELL}.killed"  # what a SIGKILLed run leaves behind
            leftover.mkdir()
            (leftover / "metrics.json").write_text("{}")
            assert ran(dvc(root, "repro", "--force", "--single-item", f"train_policy@{CELL[:-3]}-0"))
            assert (root / "models" / "policies" / CELL / "episodes.csv").read_text() == episodes
            assert not leftover.exists()


def test_failure_after_partial_outputs_leaves_nothing(repo):
    root = repo["root"]
    metrics = root / "metrics" / "policies" / f"{CELL}.json"
    metrics.unlink()
    metrics.mkdir()  # the last write of the stage (its metrics) will fail
    try:
        result = run(root, sys.executable, "stages/train_policy.py", *CELL_ARGS, check=False, timeout=600)
        assert result.returncode != 0
        assert not (root / "models" / "policies" / CELL).exists() and not (root / "reports" / "policies" / CELL).exists()
    finally:
        metrics.rmdir()
    assert f"train_policy@{CELL[:-3]}-0" in ran_or_restored(dvc(root, "repro"))
    assert "up to date" in dvc(root, "status", "dvc.yaml").stdout


def _damage(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def test_truncated_policy_zip_is_a_clear_error_without_metrics(repo):
    root = repo["root"]
    _damage(root / "models" / "policies" / CELL / "policy.zip")
    (root / "metrics" / "eval" / f"{CELL}.json").unlink()
    result = run(root, sys.executable, "stages/evaluate_policy.py", *CELL_ARGS, check=False, timeout=300)
    assert result.returncode == 2 and "policy.zip: sha256" in result.stderr and "does not match" in result.stderr
    assert not (root / "metrics" / "eval" / f"{CELL}.json").exists()
    dvc(root, "checkout", "--force", "dvc.yaml")
    assert ran_or_restored(dvc(root, "repro")) == {f"evaluate_policy@{CELL[:-3]}-0"}
    assert (root / "metrics" / "eval" / f"{CELL}.json").is_file() and up_to_date(root)


@pytest.mark.parametrize("damage", ["truncate", "random"])
def test_damaged_reward_model_is_a_clear_error_without_outputs(repo, damage):
    root = repo["root"]
    path = root / "models" / "reward" / "reward.onnx"
    with restored(root):  # (that `dvc repro` then re-runs a cell with no outputs: the interrupt checks)
        if damage == "truncate":
            _damage(path)
        else:
            path.write_bytes(np.random.default_rng(0).bytes(path.stat().st_size))
        result = run(root, sys.executable, "stages/train_policy.py", *CELL_ARGS, check=False, timeout=300)
        assert result.returncode == 2 and "reward.onnx: sha256" in result.stderr, result.stderr[-2000:]
        assert not any(path.exists() for path in _cell_outputs(root))


def test_truncated_image_is_a_clear_error_listing_the_file(repo):
    root = repo["root"]
    params = yaml.safe_load((root / "params.yaml").read_text())
    image = sorted((root / "data" / "capture" / "session_00" / "success").glob("*.png"))[0]
    with restored(root):
        _damage(image)
        before = files(root)
        epochs, batch = params["classifier"]["epochs"][0], params["classifier"]["batch_sizes"][0]
        result = run(root, sys.executable, "stages/train_classifier.py", "--epochs", str(epochs), "--batch-size",
                     str(batch), check=False, timeout=300)
        assert result.returncode == 2 and image.name in result.stderr and "Traceback" not in result.stderr
        assert files(root) == before  # no model, curve, metrics or staging folder written, none removed


def test_rebuild_from_scratch_restores_identical_images(repo, tmp_path):
    """A copy without data, lock or DVC cache captures the very same images (the shared copy is left as it is)."""
    root = repo["root"]
    images = tree_hashes(root / "data" / "capture")
    scratch = tmp_path / "scratch"
    shutil.copytree(root, scratch, symlinks=True, ignore=lambda folder, names: [
        n for n in names if (Path(folder) == root and n in ("data", "models", "dvc.lock"))
        or (Path(folder) == root / ".dvc" and n in ("cache", "tmp"))])
    result = dvc(scratch, "repro", "capture")
    assert "capture" in ran(result)
    assert tree_hashes(scratch / "data" / "capture") == images

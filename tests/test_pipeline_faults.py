"""The smoke pipeline under faults, through DVC in a temporary copy of the repository: a training
interrupted (SIGINT, SIGTERM) or failing after partial outputs leaves nothing and re-runs; a damaged policy,
reward model or image is a clear error that writes nothing. Each check on a copy of its own of the session's
reproduced smoke pipeline (``own_repo``; see tests/test_pipeline.py).
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest
import yaml

from conftest import ROOT, default_signals
from pepperlift.grid.dvc import status
from pipeline_helpers import (CELL, CELL_ARGS, ENV, dvc, files, ran, ran_or_restored, run,
                              up_to_date)


def _cell_outputs(root: Path) -> list[Path]:
    return [root / "models" / "policies" / CELL, root / "reports" / "policies" / CELL,
            root / "metrics" / "policies" / f"{CELL}.json", root / "metrics" / "timing" / "policies" / f"{CELL}.json"]


def _cell_output_names(root: Path) -> list[str]:
    return [str(path.relative_to(root)) for path in _cell_outputs(root)]


def _within(path: str, folders) -> bool:
    return any(path == folder or path.startswith(folder + "/") for folder in folders)


def _without_cell(root: Path, hashes: dict[str, str]) -> dict[str, str]:
    """``files`` less the trained cell's outputs: what a failed training must leave, byte for byte."""
    outs = _cell_output_names(root)
    return {name: digest for name, digest in hashes.items() if not _within(name, outs)}


def _would_rerun_the_cell(root: Path) -> bool:
    """`dvc status`: the cell's training is stale on its outputs alone (deleted), and every other stale stage
    only on inputs that are those outputs or hold them (its evaluation, its film, the report)."""
    stale = status(root, "dvc.yaml")
    outs = _cell_output_names(root)
    own = stale.pop(STAGE, [{}])
    if len(own) != 1 or set(own[0]) != {"changed outs"} or set(own[0]["changed outs"].values()) != {"deleted"}:
        return False
    return all(_within(out, outs) for out in own[0]["changed outs"]) and all(
        len(changes) == 1 and set(changes[0]) == {"changed deps"}
        and all(any(_within(out, [dep]) for out in outs) for dep in changes[0]["changed deps"])
        for changes in stale.values())


def _env_workers(pid: int) -> list[str]:
    """PIDs of the stage's spawned environment processes."""
    result = subprocess.run(["pgrep", "-P", str(pid), "-f", "spawn_main"], capture_output=True, text=True)
    return result.stdout.split()


def _alive(pids: list[str]) -> list[str]:
    """Those of ``pids`` that are still running (zombies count as gone)."""
    import psutil

    def running(pid: str) -> bool:
        try:
            return psutil.Process(int(pid)).status() != psutil.STATUS_ZOMBIE
        except psutil.NoSuchProcess:
            return False

    return [pid for pid in pids if running(pid)]


STAGE = f"train_policy@{CELL[:-3]}-0"


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_interrupted_training_leaves_nothing_and_reruns(own_repo, signum):
    """Either signal leaves the same files (all but the cell's outputs, byte for byte), so the re-run from
    there is checked once, after SIGINT; after SIGTERM DVC is asked that it would re-run the cell."""
    root = own_repo
    episodes = (root / "models" / "policies" / CELL / "episodes.csv").read_text()
    before = files(root)
    process = subprocess.Popen([sys.executable, "stages/train_policy.py", *CELL_ARGS], cwd=root, env=ENV,
                               stdin=subprocess.DEVNULL, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                               start_new_session=True, preexec_fn=default_signals)
    # Training is under way once the envs are up and dvclive has logged a first finished episode in the
    # cell's staging folder (its curves go there until the stage ends).
    deadline = time.time() + 180
    while time.time() < deadline and not (len(_env_workers(process.pid)) >= 2 and any(
            (root / "reports" / "policies").glob(f".{CELL}.*/plots/metrics/**/*.tsv"))):
        time.sleep(0.2)
    assert process.poll() is None, "training ended before it could be interrupted"
    workers = _env_workers(process.pid)
    assert len(workers) >= 2, "the envs did not start"
    os.killpg(process.pid, signum) if signum == signal.SIGINT else os.kill(process.pid, signum)
    output = process.communicate(timeout=120)[0].decode()
    assert process.returncode != 0, output[-2000:]
    assert not any(path.exists() for path in _cell_outputs(root)), output[-2000:]
    assert not list((root / "reports" / "policies").glob(".*")) and not list((root / "models" / "policies").glob(".*"))
    assert files(root) == _without_cell(root, before), output[-2000:]
    # The env processes exit with the stage (their pipe closes). Asked by pid: once the stage is gone, its
    # orphans would no longer be its children.
    deadline = time.time() + 30
    while _alive(workers) and time.time() < deadline:
        time.sleep(0.2)
    assert _alive(workers) == []
    if signum != signal.SIGINT:
        assert _would_rerun_the_cell(root)
        return
    leftover = root / "reports" / "policies" / f".{CELL}.killed"  # what a SIGKILLed run leaves behind
    leftover.mkdir()
    (leftover / "metrics.json").write_text("{}")
    # Its metrics are not cached (`cache: false`), so DVC keeps no run-cache entry to restore: it retrains,
    # and the same seed on the same machine gives the same episodes (2 envs).
    assert ran(dvc(root, "repro", "--single-item", STAGE)) == {STAGE}
    assert all(path.exists() for path in _cell_outputs(root))
    assert (root / "models" / "policies" / CELL / "episodes.csv").read_text() == episodes
    assert not leftover.exists()


def test_failure_after_partial_outputs_leaves_nothing(own_repo):
    """The stage's last write fails: no output of the cell is left, nothing else changed, and DVC would re-run
    it (a re-run from that state is the interrupt check's)."""
    root = own_repo
    metrics = root / "metrics" / "policies" / f"{CELL}.json"
    before = files(root)
    metrics.unlink()
    metrics.mkdir()  # the last write of the stage (its metrics) will fail
    try:
        result = run(root, sys.executable, "stages/train_policy.py", *CELL_ARGS, check=False, timeout=600)
        assert result.returncode != 0
        assert not (root / "models" / "policies" / CELL).exists()
        assert not (root / "reports" / "policies" / CELL).exists()
    finally:
        metrics.rmdir()
    assert files(root) == _without_cell(root, before)
    assert _would_rerun_the_cell(root)


def _damage(path: Path) -> None:
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])


def test_truncated_policy_zip_is_a_clear_error_without_metrics(own_repo):
    root = own_repo
    _damage(root / "models" / "policies" / CELL / "policy.zip")
    (root / "metrics" / "eval" / f"{CELL}.json").unlink()
    result = run(root, sys.executable, "stages/evaluate_policy.py", *CELL_ARGS, check=False, timeout=300)
    assert result.returncode == 2 and "policy.zip: sha256" in result.stderr and "does not match" in result.stderr
    assert not (root / "metrics" / "eval" / f"{CELL}.json").exists()
    dvc(root, "checkout", "--force", "dvc.yaml")
    assert ran_or_restored(dvc(root, "repro")) == {f"evaluate_policy@{CELL[:-3]}-0"}
    assert (root / "metrics" / "eval" / f"{CELL}.json").is_file() and up_to_date(root)


@pytest.mark.parametrize("damage", ["truncate", "random"])
def test_damaged_reward_model_is_a_clear_error_without_outputs(own_repo, damage):
    root = own_repo
    path = root / "models" / "reward" / "reward.onnx"
    if damage == "truncate":
        _damage(path)
    else:
        path.write_bytes(np.random.default_rng(0).bytes(path.stat().st_size))
    result = run(root, sys.executable, "stages/train_policy.py", *CELL_ARGS, check=False, timeout=300)
    assert result.returncode == 2 and "reward.onnx: sha256" in result.stderr, result.stderr[-2000:]
    assert not any(path.exists() for path in _cell_outputs(root))


@pytest.mark.parametrize("damage", ["truncate", "weights"])
def test_a_damaged_round2_classifier_is_a_clear_error_before_the_export(own_repo, damage):
    """export_reward on a truncated archive, or on one whose weights file is damaged inside a valid zip: exit 2
    naming the file, and no reward model, metrics or report written."""
    root = own_repo
    path = root / "models" / "classifier_round2" / "model.keras"
    if damage == "truncate":
        _damage(path)
    else:
        with zipfile.ZipFile(path) as archive:
            entries = {name: archive.read(name) for name in archive.namelist()}
        entries["model.weights.h5"] = entries["model.weights.h5"][:4096]
        with zipfile.ZipFile(path, "w") as archive:
            for name, data in entries.items():
                archive.writestr(name, data)
    before = files(root)
    result = run(root, sys.executable, "stages/export_reward.py", check=False, timeout=300)
    assert result.returncode == 2 and "classifier_round2/model.keras" in result.stderr, result.stderr[-2000:]
    assert "Traceback" not in result.stderr
    assert files(root) == before


def test_truncated_image_is_a_clear_error_listing_the_file(own_repo):
    root = own_repo
    params = yaml.safe_load((root / "params.yaml").read_text())
    image = sorted((root / "data" / "capture" / "session_00" / "success").glob("*.png"))[0]
    _damage(image)
    before = files(root)
    epochs, batch = params["classifier"]["epochs"][0], params["classifier"]["batch_sizes"][0]
    result = run(root, sys.executable, "stages/train_classifier.py", "--epochs", str(epochs), "--batch-size",
                 str(batch), check=False, timeout=300)
    assert result.returncode == 2 and image.name in result.stderr and "Traceback" not in result.stderr
    assert files(root) == before  # no model, curve, metrics or staging folder written, none removed


# Every stage but the policy training (its own checks above), by the prefix of its name in the smoke pipeline,
# with the output it writes last: "timing" for its file under metrics/timing/, None where its one output is a
# folder that appears whole (a staging folder renamed).
LAST_WRITE = {
    "grasp_demo": "timing",
    "capture": "timing",
    "train_classifier@": "timing",
    "mine_examples": "timing",
    "retrain_classifier": "timing",
    "export_reward": "reports/reward/configs.csv",
    "reward_curve": "reports/reward/scripted_episode.png",
    "prepare_representation@": None,
    "evaluate_policy@": "timing",
    "film_policy@": None,
    "evaluate_scripted": "timing",
    "report": "reports/results.md",
}


def _stage(root: Path, prefix: str) -> tuple[str, list[str], list[str]]:
    """The first smoke stage whose name starts with ``prefix``: its name, its command (the venv's Python) and
    its outputs as dvc.yaml declares them (plots and metrics too)."""
    from dvc.repo import Repo

    with Repo(str(root)) as repo:  # (a stage's `addressing` is relative to the working directory: its name is not)
        stage = next(s for s in repo.index.stages if Path(s.path) == root / "dvc.yaml" and (
            s.name == prefix or prefix.endswith("@") and s.name.startswith(prefix)))
        command, outs = stage.cmd.split(), [str(out.def_path) for out in stage.outs]
    assert command[0] == "python"
    return stage.name, [sys.executable, *command[1:]], outs


def _leftovers(root: Path, outs: list[str]) -> list[Path]:
    """Staging folders and temporary files the stage's writes would leave beside its outputs."""
    return [path for out in outs for path in (root / out).parent.glob(f".{Path(out).name}.*")]


def _remove(root: Path, outs: list[str]) -> None:
    """What DVC does before it runs a stage: its outputs deleted."""
    for out in outs:
        path = root / out
        shutil.rmtree(path) if path.is_dir() else path.unlink(missing_ok=True)


@pytest.mark.parametrize("prefix", [p for p, last in LAST_WRITE.items() if last])
def test_a_stage_failing_at_its_last_write_leaves_none_of_its_outputs(own_repo, prefix):
    """The stage runs as DVC runs it (its outputs deleted first) with its last output's path taken by a folder:
    it writes its other outputs, fails at that one, and removes them all; nothing else changes."""
    root = own_repo
    name, command, outs = _stage(root, prefix)
    last = next(out for out in outs if out.startswith("metrics/timing/")) if LAST_WRITE[prefix] == "timing" \
        else LAST_WRITE[prefix]
    assert last in outs, f"{last} is not an output of {name}"
    expected = {path: digest for path, digest in files(root).items() if not _within(path, outs)}
    _remove(root, outs)
    (root / last).mkdir(parents=True)
    result = run(root, *command, check=False, timeout=900)
    (root / last).rmdir()
    assert result.returncode != 0, f"{name} did not fail:\n{result.stdout[-2000:]}"
    assert "IsADirectoryError" in result.stderr or "Is a directory" in result.stderr, result.stderr[-2000:]
    assert [out for out in outs if (root / out).exists()] == [], f"{name} left some of its outputs"
    assert _leftovers(root, outs) == []
    assert files(root) == expected


# The smoke stages that still have work to do once their SIGTERM handler is installed: not evaluate_scripted (the
# smoke setting has no scripted grasp: it writes its record at once) nor a representation without resources.
SIGTERM_STAGES = [p for p in LAST_WRITE if p not in ("evaluate_scripted", "prepare_representation@")] + [
    "prepare_representation@pca50"]


def test_a_sigterm_during_an_import_waits_for_the_import_then_exits_cleanly(tmp_path):
    """A SIGTERM that lands while a module is being imported (here one that, like a pybind11 extension, turns an
    exception during its initialisation into ``ImportError: initialization failed``) stops the stage only once the
    import is over: exit 143, no traceback, and the module's initialisation ran to its end."""
    (tmp_path / "extension.py").write_text(
        "import time\n"
        "try:\n"
        "    time.sleep(1.5)\n"
        "except BaseException as error:\n"
        "    raise ImportError('initialization failed') from error\n"
        "print('initialised', flush=True)\n")
    (tmp_path / "stage.py").write_text(
        "import os, signal, threading\n"
        "from common import exit_cleanly_on_sigterm\n"
        "exit_cleanly_on_sigterm()\n"
        "threading.Timer(0.3, os.kill, (os.getpid(), signal.SIGTERM)).start()\n"
        "import extension\n"
        "import time\n"
        "time.sleep(30)\n"
        "print('not stopped', flush=True)\n")
    env = {**ENV, "PYTHONPATH": os.pathsep.join([str(ROOT / "stages"), str(tmp_path)])}
    result = subprocess.run([sys.executable, str(tmp_path / "stage.py")], env=env, capture_output=True, text=True,
                            timeout=120, stdin=subprocess.DEVNULL)
    assert result.returncode == 128 + signal.SIGTERM and "Traceback" not in result.stderr, result.stderr[-2000:]
    assert result.stdout.splitlines() == ["initialised"]


def test_a_sigterm_whose_exit_a_library_swallowed_still_stops_the_stage_and_removes_its_outputs(tmp_path):
    """A SIGTERM whose SystemExit a library caught (Keras's ``load_model`` and ``save_model`` wrap their
    temporary-file steps in a bare ``except:``; CI's export_reward once ran to the end and exited 0 after one):
    the stage's :func:`all_or_nothing` block still ends in exit 143, without a traceback or its outputs."""
    out = tmp_path / "out.txt"
    (tmp_path / "stage.py").write_text(
        "import os, signal, sys, time\n"
        "from pathlib import Path\n"
        "from common import all_or_nothing, exit_cleanly_on_sigterm\n"
        "exit_cleanly_on_sigterm()\n"
        "out = Path(sys.argv[1])\n"
        "with all_or_nothing([], [out]):\n"
        "    out.write_text('half')\n"
        "    try:\n"
        "        os.kill(os.getpid(), signal.SIGTERM)\n"
        "        time.sleep(5)\n"
        "    except:\n"
        "        pass\n"
        "    out.write_text('whole')\n"
        "    print('wrote', flush=True)\n"
        "print('finished', flush=True)\n")
    env = {**ENV, "PYTHONPATH": os.pathsep.join([str(ROOT / "stages"), str(ROOT)])}
    result = subprocess.run([sys.executable, str(tmp_path / "stage.py"), str(out)], env=env, capture_output=True,
                            text=True, timeout=120, stdin=subprocess.DEVNULL)
    assert result.returncode == 128 + signal.SIGTERM and "Traceback" not in result.stderr, result.stderr[-2000:]
    assert result.stdout.splitlines() == ["wrote"] and not out.exists()


@pytest.mark.parametrize("prefix", SIGTERM_STAGES)
def test_sigterm_during_a_stage_leaves_none_of_its_outputs(own_repo, prefix):
    """SIGTERM as soon as the stage can take it (its handler installed, read from /proc): it stops on it (exit 143),
    leaves no output, staging folder or worker process, and changes nothing else."""
    import psutil

    root = own_repo
    name, command, outs = _stage(root, prefix)
    expected = {path: digest for path, digest in files(root).items() if not _within(path, outs)}
    _remove(root, outs)
    process = subprocess.Popen(command, cwd=root, env=ENV, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, start_new_session=True, preexec_fn=default_signals)

    def handles_sigterm() -> bool:
        try:
            line = next(l for l in Path(f"/proc/{process.pid}/status").read_text().splitlines()
                        if l.startswith("SigCgt:"))
        except (OSError, StopIteration):
            return False
        return bool(int(line.split()[1], 16) & (1 << (signal.SIGTERM - 1)))

    deadline = time.time() + 300
    while process.poll() is None and not handles_sigterm() and time.time() < deadline:
        time.sleep(0.05)
    assert process.poll() is None, f"{name} ended before it took SIGTERM: {process.communicate()[1][-2000:]}"
    children = [child.pid for child in psutil.Process(process.pid).children(recursive=True)]
    process.send_signal(signal.SIGTERM)
    stdout, stderr = process.communicate(timeout=180)
    # Exit 143 without a traceback, wherever the signal came: a SIGTERM during an import waits for the import to end
    # (stages/common.py; raised inside ONNX Runtime's pybind11 initialisation it came out as an ImportError).
    assert process.returncode == 128 + signal.SIGTERM and b"Traceback" not in stderr, \
        f"{name}: {process.returncode}\n{stderr[-2000:]}"
    assert [out for out in outs if (root / out).exists()] == [] and _leftovers(root, outs) == []
    assert files(root) == expected
    deadline = time.time() + 30
    while _alive([str(pid) for pid in children]) and time.time() < deadline:
        time.sleep(0.2)
    assert _alive([str(pid) for pid in children]) == []

"""Shared fixtures: validated params of each profile and one scene per test session."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import pytest

if os.environ.get("PYTEST_XDIST_WORKER"):
    # One core per worker (`make test` runs two on two cores): BLAS, OpenMP (torch) and TensorFlow
    # thread pools of this worker and of the stages it starts stay at one thread. Two workers with two
    # threads each spin against each other (a TD3 update took 10x longer). Set before any of them loads.
    from pepperlift.grid.dvc import THREAD_VARS  # stdlib and yaml only: nothing with a thread pool loads

    for _name in THREAD_VARS:
        os.environ.setdefault(_name, "1")

from pepperlift.core import numerics  # noqa: E402  (stdlib only)

numerics.pin()  # as every stage does (stages/common.py), before any test loads TensorFlow or torch

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "stages"))

from pepperlift.config.params import Params  # noqa: E402
from pepperlift.config.profiles import load_yaml, render_profile  # noqa: E402
from pepperlift.config.params import parse_params  # noqa: E402


FIRST, LAST = "tests/test_pipeline.py", "tests/test_pipeline_faults.py"


def pytest_collection_modifyitems(session, config, items) -> None:
    """The smoke pipeline checks first, their second half last. With two workers (`make test`, which keeps
    this order with ``--no-loadscope-reorder``), one starts the shared smoke `dvc repro` at once while the
    other runs the unit tests, then takes the second half on a copy of that run."""
    items.sort(key=lambda item: {FIRST: 0, LAST: 2}.get(item.nodeid.split("::")[0], 1))


def default_signals() -> None:
    """``preexec_fn`` for a stage the test interrupts: SIGINT back to its default. A shell that starts a
    command in the background (``cmd &`` without job control) leaves SIGINT ignored in it and its
    children, and Python then never raises KeyboardInterrupt."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_DFL)


def smoke_copy(root: Path) -> Path:
    """A fresh copy of the repository at ``root`` (its tracked and unignored files), switched to the smoke
    profile and committed: what a user's clone would be, with no outputs yet. The default profile's
    ``dvc.lock`` is left out: none of its entries is a smoke stage's, and DVC parses and rewrites the whole
    lock after every stage it runs (with the 416 kB default lock, 7 of a 9 s no-op stage)."""
    import shutil
    import subprocess

    from pepperlift.grid.workspace import worktree_files

    for name in worktree_files(ROOT):
        if name == "dvc.lock":
            continue
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(ROOT / name, root / name)
    for command in (["git", "init", "-q"], [sys.executable, "stages/use_profile.py", "smoke"], ["git", "add", "-A"],
                    ["git", "-c", "user.name=ci", "-c", "user.email=ci@localhost", "commit", "-q", "-m", "smoke copy"]):
        subprocess.run(command, cwd=root, check=True, capture_output=True, stdin=subprocess.DEVNULL)
    return root


@pytest.fixture(scope="module")
def repo(tmp_path_factory):
    """This module's own copy of the session's reproduced smoke pipeline (``pipeline_helpers.reproduced_smoke_copy``)."""
    from pipeline_helpers import reproduced_smoke_copy

    root, first = reproduced_smoke_copy(tmp_path_factory, tmp_path_factory.mktemp("pipeline") / "repo")
    return {"root": root, "first": first}


@pytest.fixture
def own_repo(tmp_path_factory, tmp_path):
    """A copy of the session's reproduced smoke pipeline for one check alone: it may edit params, damage files
    or re-run stages, and nothing needs putting back (the copy is deleted afterwards). Cheaper than restoring
    a shared copy: ≈ 1 s to copy, where checking the restored outputs out and asserting them up to date took
    two `dvc` passes over the pipeline (10-20 s beside the other worker)."""
    import shutil

    from pipeline_helpers import reproduced_smoke_copy

    root, _ = reproduced_smoke_copy(tmp_path_factory, tmp_path / "repo")
    yield root
    shutil.rmtree(root, ignore_errors=True)


def profile_params(name: str) -> Params:
    import yaml

    return parse_params(yaml.safe_load(render_profile(name, ROOT / "profiles")))


@pytest.fixture(scope="session")
def smoke_params() -> Params:
    return profile_params("smoke")


@pytest.fixture(scope="session")
def default_raw() -> dict:
    return load_yaml(ROOT / "profiles" / "default.yaml")


@pytest.fixture(scope="session")
def scene(smoke_params):
    from pepperlift.sim.scene import GrabLiftScene

    with GrabLiftScene(smoke_params.scene, smoke_params.camera, smoke_params.arm, smoke_params.grasp) as world:
        yield world


@pytest.fixture(scope="session")
def smoke_capture(smoke_params, tmp_path_factory):
    """All smoke-profile sessions captured once: tmp/capture/session_XX."""
    from pepperlift.capture.sessions import capture_session

    root = tmp_path_factory.mktemp("smoke") / "capture"
    root.mkdir()
    for session in range(smoke_params.capture.sessions):
        capture_session(smoke_params, session, root / f"session_{session:02d}")
    return root


SIZE = (160, 120)
SOURCE = (320, 240)


@pytest.fixture(scope="session")
def splits(smoke_capture):
    from pepperlift.core.dataset import load_split

    return {"train": load_split(smoke_capture, [0, 1], SOURCE, SIZE), "val": load_split(smoke_capture, [2], SOURCE, SIZE)}


@pytest.fixture(scope="session")
def trained(splits):
    from pepperlift.reward.classifier import train

    model, history, _ = train(splits["train"], splits["val"], SIZE, epochs=25, batch_size=4, learning_rate=1e-3,
                              seed=3)
    return model, history


@pytest.fixture(scope="session")
def exported(trained, tmp_path_factory):
    """A reward model trained on the smoke capture and exported like the export_reward stage does."""
    from pepperlift.reward.model import export_reward_model

    return export_reward_model(trained[0], tmp_path_factory.mktemp("models") / "reward", SIZE, {"config": "test"})


@pytest.fixture(scope="session")
def resources(smoke_capture, smoke_params, tmp_path_factory):
    """models/representations/<name> for every representation, prepared from the smoke capture."""
    from pepperlift.rl.representations import REPRESENTATIONS, PrepareInputs, prepare

    root = tmp_path_factory.mktemp("representations")
    inputs = PrepareInputs(smoke_capture, (0, 1), SOURCE, smoke_params.representations.pca,
                           smoke_params.representations.embedding, smoke_params.seed)
    for name in REPRESENTATIONS:
        prepare(name, inputs, root / name)
    return root


@pytest.fixture(scope="session")
def env_settings(smoke_params, exported):
    from pepperlift.rl.env import EnvSettings

    return EnvSettings.from_params(smoke_params, exported)

"""Capture: exact counts, labels equal to the ground truth, determinism, no partial output."""

from __future__ import annotations

import hashlib
import os
import shutil
import signal
import subprocess
import sys
import time

import pytest
from PIL import Image

from conftest import ROOT, default_signals
from pepperlift.capture import sessions as capture
from pepperlift.capture.sessions import SHEET_NAME, capture_session, session_offsets
from pepperlift.core.dataset import INDEX_NAME, read_index
from pepperlift.sim.task import WorldState, is_success


def digests(folder):
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def session0(smoke_capture):
    return smoke_capture / "session_00"


def test_counts_and_balance(session0, smoke_params):
    out = session0
    cfg = smoke_params.capture
    records = read_index(out)
    assert len(records) == cfg.success_per_session + cfg.failure_per_session
    assert sum(r["label"] for r in records) == cfg.success_per_session
    assert len(list((out / "success").glob("*.png"))) == cfg.success_per_session
    assert len(list((out / "failure").glob("*.png"))) == cfg.failure_per_session
    assert (out / SHEET_NAME).is_file() and (out / INDEX_NAME).is_file()


def test_every_label_is_the_ground_truth_of_its_stored_state(session0, smoke_params):
    out = session0
    for record in read_index(out):
        state = WorldState.from_dict(record["state"])
        assert int(is_success(state, smoke_params.grasp)) == record["label"], record["file"]
        assert record["file"].startswith("success/" if record["label"] else "failure/")
        image = Image.open(out / record["file"])
        assert image.size == (smoke_params.camera.width, smoke_params.camera.height) and image.mode == "RGB"
        assert record["session"] == 0 and record["seed"][:2] == [smoke_params.seed, 0]


def test_same_seed_gives_identical_bytes(session0, smoke_params, tmp_path):
    out = session0
    again = tmp_path / "session_00"
    summary = capture_session(smoke_params, 0, again)
    assert summary["success"] == smoke_params.capture.success_per_session
    assert digests(again) == digests(out)


def test_sessions_differ(session0, smoke_capture, smoke_params):
    out, other = session0, smoke_capture / "session_01"
    assert session_offsets(smoke_params, 0) != session_offsets(smoke_params, 1)
    assert set(digests(other).values()).isdisjoint(digests(out).values())


def test_failing_capture_leaves_nothing_at_the_output(smoke_params, tmp_path, monkeypatch):
    calls = {"n": 0}
    original = capture.SessionSampler._sample

    def failing(self, kind, episode):
        calls["n"] += 1
        if calls["n"] > 3:
            raise RuntimeError("simulated crash mid-session")
        return original(self, kind, episode)

    monkeypatch.setattr(capture.SessionSampler, "_sample", failing)
    with pytest.raises(RuntimeError, match="simulated crash"):
        capture_session(smoke_params, 0, tmp_path / "session_00")
    assert list(tmp_path.iterdir()) == []


def test_too_few_episodes_is_a_clear_error(smoke_params, tmp_path):
    params = smoke_params.model_copy(update={"capture": smoke_params.capture.model_copy(update={"max_episodes": 1})})
    params = params.model_copy(update={"capture": params.capture.model_copy(
        update={"success_per_session": 500})})
    with pytest.raises(capture.CaptureError, match="success .* short"):
        capture_session(params, 0, tmp_path / "session_00")
    assert list(tmp_path.iterdir()) == []


def _tree(root) -> dict[str, str]:
    """``digests`` but Python's byte-code caches (a run without PYTHONDONTWRITEBYTECODE writes them)."""
    return {name: digest for name, digest in digests(root).items() if "__pycache__" not in name.split("/")}


def _stage_copy(tmp_path):
    for name in ("stages", "pepperlift", "profiles"):
        shutil.copytree(ROOT / name, tmp_path / name, ignore=shutil.ignore_patterns("__pycache__"))
    (tmp_path / "reports").mkdir()
    subprocess.run([sys.executable, "stages/use_profile.py", "smoke"], cwd=tmp_path, check=True, capture_output=True)
    return tmp_path


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_interrupted_capture_stage_leaves_no_partial_output_and_reruns(tmp_path, signum):
    """Either signal leaves the copy as it was (and an empty data/), so the re-run from there is checked once."""
    repo = _stage_copy(tmp_path)
    before = _tree(repo)
    process = subprocess.Popen([sys.executable, "stages/capture.py"], cwd=repo, stdin=subprocess.DEVNULL,
                               preexec_fn=default_signals,
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    deadline = time.time() + 120
    while not list((repo / "data").glob(".capture.*/*")) and time.time() < deadline:
        time.sleep(0.2)  # wait until sessions are being written
    assert process.poll() is None, "the stage ended before it could be interrupted"
    os.kill(process.pid, signum)
    process.communicate(timeout=120)
    assert process.returncode != 0
    assert not (repo / "data" / "capture").exists()
    assert list((repo / "data").iterdir()) == []
    assert not (repo / "metrics").exists()
    assert _tree(repo) == before
    if signum != signal.SIGINT:
        return
    rerun = subprocess.run([sys.executable, "stages/capture.py"], cwd=repo, stdin=subprocess.DEVNULL,
                           capture_output=True, text=True, timeout=600)
    assert rerun.returncode == 0, rerun.stderr[-2000:]
    assert sorted(p.name for p in (repo / "data" / "capture").iterdir()) == ["session_00", "session_01", "session_02"]
    assert (repo / "metrics" / "capture.json").is_file()


def test_rollout_frames_move_the_arm_with_physics_and_carry_ground_truth_labels(smoke_params):
    import numpy as np

    sampler = capture.SessionSampler(smoke_params, 0)
    try:
        sampler.scene.reset(np.random.default_rng(5))
        start = {c.name: c.position for c in sampler.scene.state().cubes}
        samples = list(sampler.rollout_episode(7, np.random.default_rng(11)))
        moved = any(c.position != start[c.name] for s in samples for c in s.state.cubes)
    finally:
        sampler.close()
    assert len(samples) == smoke_params.capture.random_frames_per_episode
    assert all(s.kind == "rollout" and s.intended == 0 and s.episode == 7 for s in samples)
    assert all(s.label == int(is_success(s.state, smoke_params.grasp)) for s in samples)
    assert len({s.angles for s in samples}) == len(samples), "each random reach action moves the arm"
    assert moved, "time passes in a rollout: the sweeping hand disturbs a cube"

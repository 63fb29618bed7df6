"""Shared fixtures: validated params of each profile and one scene per test session."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "stages"))

from pepperlift.config import Params  # noqa: E402
from pepperlift.profiles import load_yaml, render_profile  # noqa: E402
from pepperlift.config import parse_params  # noqa: E402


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
    from pepperlift.scene import GrabLiftScene

    with GrabLiftScene(smoke_params.scene, smoke_params.camera, smoke_params.arm, smoke_params.grasp) as world:
        yield world


@pytest.fixture(scope="session")
def smoke_capture(smoke_params, tmp_path_factory):
    """All smoke-profile sessions captured once: tmp/capture/session_XX."""
    from pepperlift.capture import capture_session

    root = tmp_path_factory.mktemp("smoke") / "capture"
    root.mkdir()
    for session in range(smoke_params.capture.sessions):
        capture_session(smoke_params, session, root / f"session_{session:02d}")
    return root

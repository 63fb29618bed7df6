"""Shared stage plumbing: read params.yaml once, validate, and report errors without a traceback."""

from __future__ import annotations

import signal
import sys
from pathlib import Path

import yaml

from pepperlift.config import ConfigError, Params, parse_params

ROOT = Path(__file__).resolve().parent.parent


def load_params(path: Path = ROOT / "params.yaml") -> Params:
    """Parse and validate params.yaml; exit 2 with the offending keys named on failure."""
    try:
        raw = yaml.safe_load(path.read_text())
        return parse_params(raw, source=path.name)
    except (ConfigError, OSError, yaml.YAMLError) as error:
        print(f"error: {error}", file=sys.stderr)
        raise SystemExit(2) from None


def exit_cleanly_on_sigterm() -> None:
    """Turn SIGTERM into SystemExit so stages clean up their temporary outputs (as on Ctrl-C)."""

    def _handler(signum, frame):
        raise SystemExit(128 + signum)

    signal.signal(signal.SIGTERM, _handler)

"""Tools for probes and tests, not for the pipeline (no stage imports this module): a fixed command sequence
as a policy, and an episode whose every step a probe may inspect.

``probes/`` (one-off diagnostics, docs/benchmarks.md) and the tests use them; the pipeline's episodes are
:func:`pepperlift.rl.evaluation.run_episode`'s, which these wrap and never change.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np

from pepperlift.rl.evaluation import Episode, run_episode


class OpenLoopPolicy:
    """A fixed command sequence for the ``rewards15`` state, in SB3's ``predict`` shape: the step
    index is read off the history's padding (at step t < 15 the first 14 - t entries equal ``pad``,
    ``env.reward_history_pad``), and the last command repeats. The best a state without the cube's position can do is such a
    sequence; evaluating one measures that ceiling (and a scripted grasp checks the evaluation)."""

    def __init__(self, commands, pad: float = 0.0) -> None:
        self.commands = [np.asarray(c, dtype=np.float32) for c in commands]
        self.pad = np.float32(pad)
        if not self.commands:
            raise ValueError("OpenLoopPolicy needs at least one command")

    def predict(self, observation, deterministic: bool = True):
        observation = np.asarray(observation)
        step = observation.size - 1 - int(np.argmax(observation != self.pad))
        return self.commands[min(step, len(self.commands) - 1)], None


class _OnStep(gym.Wrapper):
    """Calls ``on_step(env, info)`` after every step of ``env`` (``env`` as given, not this wrapper)."""

    def __init__(self, env: gym.Env, on_step: Callable[[Any, dict], None]) -> None:
        super().__init__(env)
        self._given, self._on_step = env, on_step

    def step(self, action):
        result = self.env.step(action)
        self._on_step(self._given, result[4])
        return result


def traced_episode(model, env, seed: int, on_step: Callable[[Any, dict], None], keep_frames: bool = False) -> Episode:
    """:func:`~pepperlift.rl.evaluation.run_episode`, with ``on_step(env, info)`` after every step (e.g. to read the
    simulator's state for a diagnosis; a probe may, a policy never does)."""
    return run_episode(model, _OnStep(env, on_step), seed, keep_frames)

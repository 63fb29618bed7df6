"""``PepperGrabLift-v0``: the Gymnasium environment of the grab-and-lift task.

One step = one action: four normalised joint commands (RShoulderPitch, RElbowRoll, RHand,
RShoulderRoll) in [-1, 1] (widened by ``env.action_margin``), mapped to target angles within the configured ranges and approached
at constant speed (``arm.action_mode``: for ``action_duration``, or until reached). The reward
is the exported reward model's success probability on the mouth-camera frame rendered after the
action at ``env.reward_camera`` (160x120 by default, the classifier's input size), optionally
softened by ``env.reward_temperature``. The episode ends when the untempered probability reaches
``env.success_threshold`` (terminated, or truncated with ``env.success_bootstrap``) and is
truncated after ``env.max_episode_steps`` actions (the paper: 50). ``info`` always carries the
predicted success, whether the step ended the episode on it, and the simulator's ground truth,
so evaluation can tell them apart. No simulator state enters the reward or the observation.

The observation of the bare environment is the reward frame (uint8 HWC); the state
representations of :mod:`pepperlift.rl.representations` are wrappers around it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import gymnasium as gym
import numpy as np

from pepperlift.config.learning import EnvConfig
from pepperlift.config.params import Params
from pepperlift.config.scene import ArmConfig, CameraConfig, GraspConfig, SceneConfig
from pepperlift.reward.model import RewardModel, tempered_probability
from pepperlift.sim.scene import GrabLiftScene

ENV_ID = "PepperGrabLift-v0"
#: The paper's episode limit; profiles set it through ``env.max_episode_steps``.
PAPER_MAX_EPISODE_STEPS = 50


@dataclass(frozen=True)
class EnvSettings:
    """Everything the environment needs (picklable, so subprocess envs can be built from it)."""

    scene: SceneConfig
    camera: CameraConfig
    arm: ArmConfig
    grasp: GraspConfig
    env: EnvConfig
    reward_model: Path
    reward_runtime: str = "onnx"
    reward_threads: int = 1

    @classmethod
    def from_params(cls, params: Params, reward_model: Path, reward_threads: int = 1) -> EnvSettings:
        return cls(params.scene, params.camera, params.arm, params.grasp, params.env, Path(reward_model),
                   params.reward.runtime, reward_threads)


def env_deviations(arm: ArmConfig, env: EnvConfig, reward_history: bool = True) -> list[str]:
    """How the environment differs from the paper's protocol (empty = the paper's); ``reward_history`` False
    (a state without the reward history, ``Representation.reward_history``) leaves out the history's pad."""
    notes = []
    if env.reward_temperature != 1.0:
        notes.append(f"reward temperature {env.reward_temperature:g} (paper: the classifier's probability)")
    if env.success_bootstrap:
        notes.append("episodes ended by predicted success are bootstrapped (truncated), not terminal")
    if env.reward_history_pad != 0.0 and reward_history:
        notes.append(f"rewards15 history starts filled with {env.reward_history_pad:g} (the paper does not say; "
                     "ours was 0)")
    if env.action_margin > 0.0:
        notes.append(f"actions widened by a margin {env.action_margin:g}: the arm gets clip((1 + m) a, -1, 1), so "
                     f"|a| >= {1.0 / (1.0 + env.action_margin):.3f} is a range's bound")
    if arm.action_mode == "reach":
        notes.append(f"reach actions (joints reach the commanded pose, at most {arm.max_action_duration:g} s; "
                     f"a reading of the paper's constant-speed actions)")
    if arm.action_mode == "delta":
        notes.append(f"delta actions (each command is a joint velocity for {arm.action_duration:g} s; "
                     f"a reading of the paper's constant-speed actions)")
    return notes


def widen_action(action: np.ndarray, margin: float) -> np.ndarray:
    """The command the arm gets for ``action``: ``clip((1 + margin) action, -1, 1)``; ``action`` itself at 0.

    A tanh actor only nears +-1, so a command at a range's bound (a joint limit, the hand fully open) is
    copied short of it; with a margin, every action from ``1 / (1 + margin)`` on is that bound.
    """
    if margin == 0.0:
        return action
    return np.clip((1.0 + margin) * action, -1.0, 1.0).astype(action.dtype)


class PepperGrabLiftEnv(gym.Env):
    """Pepper's right arm, a table and two cubes; reward = predicted probability of a lifted cube."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, settings: EnvSettings, render_mode: str | None = None) -> None:
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.settings = settings
        self.render_mode = render_mode
        self.reward_model = RewardModel(settings.reward_model, settings.reward_runtime, settings.reward_threads)
        width, height = settings.env.reward_camera
        self.observation_space = gym.spaces.Box(0, 255, (height, width, 3), np.uint8)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (4,), np.float32)
        self.scene = GrabLiftScene(settings.scene, settings.camera, settings.arm, settings.grasp)
        self._frames: dict[tuple[int, int], np.ndarray] = {}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.scene.reset(self.np_random)
        return self._observe()

    def step(self, action):
        action = np.asarray(action, dtype=np.float32)
        if action.shape != (4,) or not np.all(np.isfinite(action)):
            raise ValueError(f"action must be 4 finite numbers in [-1, 1], got {action!r}")
        self.scene.act(widen_action(action, self.settings.env.action_margin))
        frame, info = self._observe()
        if info["ended_on_success"]:
            return frame, info["reward"], not self.settings.env.success_bootstrap, \
                self.settings.env.success_bootstrap, info
        return frame, info["reward"], False, False, info

    def camera_frame(self, width: int, height: int) -> np.ndarray:
        """The mouth camera at (width, height), rendered once per step and reused."""
        key = (width, height)
        if key not in self._frames:
            self._frames[key] = self.scene.render(width, height)
        return self._frames[key]

    def clear_frame_cache(self) -> None:
        """Forget the frames rendered since the last action (the next ``camera_frame`` renders afresh)."""
        self._frames = {}

    def cube_offset(self, name: str) -> tuple[float, float]:
        """The simulator's (dx, dy) of cube ``name`` from its nominal place (world frame, m), for a demonstrator
        that plays a teleoperator seeing the table (``policy.demonstrations.aim.track_cube``). Never part of an
        observation or a reward."""
        return self.scene.cube_offset(name)

    def render(self) -> np.ndarray | None:
        if self.render_mode == "rgb_array":
            return self.camera_frame(*self.settings.env.reward_camera).copy()
        return None

    def close(self) -> None:
        self.scene.close()

    def _observe(self) -> tuple[np.ndarray, dict]:
        self.clear_frame_cache()
        frame = self.camera_frame(*self.settings.env.reward_camera)
        logits = self.reward_model.frame_logits(frame[None])
        predicted = float(tempered_probability(logits)[0])
        temperature = self.settings.env.reward_temperature
        reward = predicted if temperature == 1.0 else float(tempered_probability(logits, temperature)[0])
        info = {"predicted_success": predicted, "reward": reward,
                "ended_on_success": predicted >= self.settings.env.success_threshold,
                "is_success": self.scene.is_success()}
        return frame, info


def register() -> None:
    """Register ``PepperGrabLift-v0`` (idempotent); the time limit comes through registration."""
    if ENV_ID not in gym.registry:
        gym.register(ENV_ID, entry_point=PepperGrabLiftEnv, max_episode_steps=PAPER_MAX_EPISODE_STEPS)


def make(settings: EnvSettings, render_mode: str | None = None) -> gym.Env:
    """``gym.make`` of the registered env with the configured episode limit."""
    register()
    return gym.make(ENV_ID, settings=settings, render_mode=render_mode,
                    max_episode_steps=settings.env.max_episode_steps)


register()

"""State representations: one observation wrapper each, and the registry that names them.

Every wrapper declares its own observation space and validates its arguments. Some need a
resource (a PCA fit, an image encoder) that the ``prepare_representation`` stage builds into
``models/representations/<name>/`` before training; the others get a folder holding only a
manifest, so every training cell depends on exactly its own representation's folder.

Adding a representation: write a wrapper (or reuse one with other arguments) and add one
:class:`Representation` entry to ``REPRESENTATIONS``; give it a budget in
``policy.timesteps`` and list it in ``policy.representations``.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import gymnasium as gym
import numpy as np

from pepperlift.config.learning import EmbeddingConfig, PCAConfig


class PixelObservation(gym.ObservationWrapper, gym.utils.RecordConstructorArgs):
    """The mouth-camera image rendered at (width, height), uint8 HWC."""

    def __init__(self, env: gym.Env, width: int, height: int) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, width=width, height=height)
        gym.ObservationWrapper.__init__(self, env)
        if not (isinstance(width, int) and isinstance(height, int) and width >= 36 and height >= 36):
            raise ValueError(f"PixelObservation: width and height must be integers >= 36 (SB3's CNN), "
                             f"got {width!r} x {height!r}")
        self.size = (width, height)
        self.observation_space = gym.spaces.Box(0, 255, (height, width, 3), np.uint8)

    def observation(self, observation: np.ndarray) -> np.ndarray:
        return self.env.unwrapped.camera_frame(*self.size)


class FeatureObservation(gym.ObservationWrapper, gym.utils.RecordConstructorArgs):
    """A float32 feature vector computed from the camera frame by ``features`` (PCA, encoder)."""

    def __init__(self, env: gym.Env, features: Callable[[np.ndarray], np.ndarray], dim: int,
                 size: tuple[int, int]) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, features=features, dim=dim, size=size)
        gym.ObservationWrapper.__init__(self, env)
        if dim < 1:
            raise ValueError(f"FeatureObservation: dim must be >= 1, got {dim}")
        self.features, self.size = features, size
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (dim,), np.float32)

    def observation(self, observation: np.ndarray) -> np.ndarray:
        return self.features(self.env.unwrapped.camera_frame(*self.size))


class RewardHistory(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """The last ``length`` predicted rewards, oldest first (the paper's proposed state).

    At reset the history is ``length - 1`` copies of ``pad`` followed by the reward of the
    initial frame (``info["reward"]``); each step appends the step's reward and drops the oldest.
    """

    def __init__(self, env: gym.Env, length: int = 15, pad: float = 0.0) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, length=length, pad=pad)
        gym.Wrapper.__init__(self, env)
        if not isinstance(length, int) or length < 1:
            raise ValueError(f"RewardHistory: length must be an integer >= 1, got {length!r}")
        if not 0.0 <= pad <= 1.0:
            raise ValueError(f"RewardHistory: pad must lie in [0, 1] (a probability), got {pad!r}")
        self.length, self.pad = length, float(pad)
        self.observation_space = gym.spaces.Box(0.0, 1.0, (length,), np.float32)
        self.history: deque[float] = deque(maxlen=length)

    def _observation(self) -> np.ndarray:
        return np.asarray(self.history, dtype=np.float32)

    def reset(self, **kwargs):
        _, info = self.env.reset(**kwargs)
        self.history.clear()
        self.history.extend([self.pad] * (self.length - 1) + [info["reward"]])
        return self._observation(), info

    def step(self, action):
        _, reward, terminated, truncated, info = self.env.step(action)
        self.history.append(float(reward))
        return self._observation(), reward, terminated, truncated, info


class FeaturesAndRewards(gym.ObservationWrapper, gym.utils.RecordConstructorArgs):
    """An image state and the reward state in one vector: ``features`` of the camera frame (float32, ``dim``),
    then the wrapped :class:`RewardHistory` (oldest first). The paper's future work, "combining image-based
    and reward-based representations", as a documented concatenation: SB3's ``MlpPolicy`` reads it as one Box,
    and the replay buffer, the cloning loss and checkpoint scoring work on it as on any vector state."""

    def __init__(self, env: gym.Env, features: Callable[[np.ndarray], np.ndarray], dim: int,
                 size: tuple[int, int]) -> None:
        gym.utils.RecordConstructorArgs.__init__(self, features=features, dim=dim, size=size)
        gym.ObservationWrapper.__init__(self, env)
        history = env.observation_space
        if not isinstance(env, RewardHistory) or not isinstance(history, gym.spaces.Box) or len(history.shape) != 1:
            raise ValueError(f"FeaturesAndRewards: wraps a RewardHistory, got {type(env).__name__}")
        if dim < 1:
            raise ValueError(f"FeaturesAndRewards: dim must be >= 1, got {dim}")
        self.features, self.size, self.dim = features, size, dim
        self.observation_space = gym.spaces.Box(np.concatenate([np.full(dim, -np.inf, np.float32), history.low]),
                                                np.concatenate([np.full(dim, np.inf, np.float32), history.high]),
                                                dtype=np.float32)

    def observation(self, observation: np.ndarray) -> np.ndarray:
        image = np.asarray(self.features(self.env.unwrapped.camera_frame(*self.size)), dtype=np.float32)
        return np.concatenate([image, np.asarray(observation, dtype=np.float32)])


@dataclass(frozen=True)
class PrepareInputs:
    """What a representation may build its resource from (training sessions only)."""

    capture_dir: Path
    train_sessions: tuple[int, ...]
    source_size: tuple[int, int]
    pca: PCAConfig
    embedding: EmbeddingConfig
    seed: int


def _wrap_pixels(env: gym.Env, resource: Path, width: int, height: int) -> gym.Env:
    return PixelObservation(env, width, height)


def _wrap_rewards(env: gym.Env, resource: Path, length: int) -> gym.Env:
    return RewardHistory(env, length, pad=env.unwrapped.settings.env.reward_history_pad)


def _wrap_pca(env: gym.Env, resource: Path) -> gym.Env:
    from pepperlift.features.pca import PCAProjection

    projection = PCAProjection(resource)
    return FeatureObservation(env, projection, projection.dim, projection.size)


def _wrap_pca_rewards(env: gym.Env, resource: Path, length: int) -> gym.Env:
    from pepperlift.features.pca import PCAProjection

    projection = PCAProjection(resource)
    return FeaturesAndRewards(_wrap_rewards(env, resource, length), projection, projection.dim, projection.size)


def _wrap_embeddings(env: gym.Env, resource: Path) -> gym.Env:
    from pepperlift.features.encoders import Encoder

    encoder = Encoder(resource, threads=1)
    return FeatureObservation(env, encoder, encoder.dim, encoder.size)


def _prepare_pca(staging: Path, inputs: PrepareInputs, components: int) -> dict:
    from pepperlift.core.dataset import load_split
    from pepperlift.features.pca import PCA_FILE, fit_pca, save_pca

    size = (inputs.pca.width, inputs.pca.height)
    split = load_split(inputs.capture_dir, inputs.train_sessions, inputs.source_size, size)
    images = split.images
    if len(images) > inputs.pca.max_images:
        keep = np.sort(np.random.default_rng(inputs.seed).choice(len(images), inputs.pca.max_images, replace=False))
        images = images[keep]
    fitted = min(components, len(images) - 1)
    if fitted < components:  # only tiny (smoke) datasets: recorded in the manifest and printed
        print(f"warning: {len(images)} training images allow only {fitted} of {components} PCA components")
    info = save_pca(fit_pca(images, fitted, inputs.seed), size, staging)
    return {"files": [PCA_FILE], "pca": {**info, "components_requested": components,
                                         "fitted_on_sessions": list(inputs.train_sessions),
                                         "images": int(len(images))}}


def _prepare_embeddings(staging: Path, inputs: PrepareInputs) -> dict:
    from pepperlift.features.encoders import ENCODER_FILE, export_efficientnet_lite0, export_resnet50

    cfg = inputs.embedding
    size = (cfg.width, cfg.height)
    if cfg.backbone == "efficientnet_lite0":
        info = export_efficientnet_lite0(staging / ENCODER_FILE, size)
    else:
        info = export_resnet50(staging / ENCODER_FILE, size, Path(cfg.resnet50_weights))
    return {"files": [ENCODER_FILE], "encoder": {**info, "width": size[0], "height": size[1]}}


@dataclass(frozen=True)
class Representation:
    """A named state representation: its wrapper, SB3 policy class, and optional resource builder."""

    name: str
    policy: str  # "CnnPolicy" for images, "MlpPolicy" for vectors
    wrap: Callable[[gym.Env, Path], gym.Env]
    prepare: Callable[[Path, PrepareInputs], dict] | None = None
    description: str = ""
    #: Whether the state holds the last predicted rewards (``env.reward_history_pad`` then reaches its cells).
    reward_history: bool = False

    @property
    def needs_gpu(self) -> bool:
        """A convolutional policy: its learner updates are what a GPU speeds up (`grid run` with ``policy.device:
        auto`` gives such a cell one where the cluster has GPUs)."""
        return self.policy == "CnnPolicy"


REPRESENTATIONS: dict[str, Representation] = {rep.name: rep for rep in (
    Representation("pixels_320x240", "CnnPolicy", partial(_wrap_pixels, width=320, height=240),
                   description="camera image 320x240 RGB"),
    Representation("pixels_160x120", "CnnPolicy", partial(_wrap_pixels, width=160, height=120),
                   description="camera image 160x120 RGB"),
    Representation("pixels_80x60", "CnnPolicy", partial(_wrap_pixels, width=80, height=60),
                   description="camera image 80x60 RGB"),
    Representation("embeddings", "MlpPolicy", _wrap_embeddings, _prepare_embeddings,
                   description="ImageNet-pretrained image embedding (EfficientNet-Lite0 1280-d by default)"),
    Representation("pca50", "MlpPolicy", _wrap_pca, partial(_prepare_pca, components=50),
                   description="PCA of camera images, 50 components (fitted on the training sessions)"),
    Representation("rewards15", "MlpPolicy", partial(_wrap_rewards, length=15),
                   description="the last 15 predicted rewards (the paper's proposal)", reward_history=True),
    Representation("pca50_rewards15", "MlpPolicy", partial(_wrap_pca_rewards, length=15),
                   partial(_prepare_pca, components=50),
                   description="PCA-50 of the camera image, then the last 15 predicted rewards (image + reward state; "
                               "the paper's future work)", reward_history=True),
)}


def get(name: str) -> Representation:
    try:
        return REPRESENTATIONS[name]
    except KeyError:
        raise ValueError(f"unknown representation {name!r}; choose one of {sorted(REPRESENTATIONS)}") from None


def prepare(name: str, inputs: PrepareInputs, out_dir: Path) -> dict:
    """Build ``out_dir`` (resource files + manifest) for one representation, atomically."""
    from pepperlift.core.artifacts import write_manifest
    from pepperlift.core.io import staged_folder

    representation = get(name)
    with staged_folder(out_dir) as staging:
        extra = representation.prepare(staging, inputs) if representation.prepare else {"files": []}
        files = extra.pop("files")
        manifest = write_manifest(staging, files, representation=name, policy=representation.policy,
                                  description=representation.description, **extra)
    return manifest


def wrap(env: gym.Env, name: str, resource: Path) -> gym.Env:
    """Wrap ``env`` with representation ``name``, checking ``resource`` was built for it."""
    from pepperlift.core.artifacts import ArtifactError, read_manifest

    built_for = read_manifest(resource).get("representation")
    if built_for != name:
        raise ArtifactError(f"{resource}: was prepared for representation {built_for!r}, not {name!r}")
    return get(name).wrap(env, Path(resource))

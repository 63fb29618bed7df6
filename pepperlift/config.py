"""Typed, validated configuration for every stage.

``params.yaml`` is parsed by the stage scripts and handed to :func:`parse_params`;
library code receives the resulting frozen models and never reads files itself.
Validation is strict: unknown keys, wrong types (including YAML 1.1 strings such
as ``1e-3``) and out-of-range values fail with a message naming the key.
"""

from __future__ import annotations

import copy
import json
import math
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from pepperlift.joints import ARM_JOINTS, ARM_LIMITS, POSE_JOINTS

PROFILES = ("smoke", "default", "paper")


class ConfigError(ValueError):
    """Params failed validation; the message names each offending key."""


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True)


class CubeConfig(_Strict):
    """One cube on the table: nominal (x, y) of its centre in the world frame and RGBA colour."""

    name: str = Field(min_length=1, pattern=r"^[a-z][a-z0-9_]*$")
    xy: tuple[float, float]
    rgba: tuple[float, float, float, float]

    @model_validator(mode="after")
    def _colour_range(self) -> CubeConfig:
        if not all(0.0 <= c <= 1.0 for c in self.rgba):
            raise ValueError(f"rgba: components must lie in [0, 1], got {list(self.rgba)}")
        return self


#: The scene's geometry that params are checked against (world frame: x ahead of Pepper, y to its left, z up,
#: metres; tests/test_scene.py measures each in the simulator). The table top's x and y extent
#: (assets/table.urdf), a cube's edge (assets/cube.urdf), Pepper's right shoulder joint at the home pose and the
#: distance from it to the farthest finger link with the arm straight (0.452 m at home), rounded up.
TABLE_TOP_SIZE = (0.6, 0.8)
CUBE_EDGE = 0.04
RIGHT_SHOULDER_XY = (-0.057, -0.150)
ARM_REACH = 0.46


class SceneConfig(_Strict):
    """Physics and object layout of the grab-and-lift scene (positions in the world frame, metres)."""

    physics_hz: int = Field(ge=60, le=1000)
    solver_iterations: int = Field(ge=1, le=500)
    table_xy: tuple[float, float]
    cubes: tuple[CubeConfig, ...] = Field(min_length=1, max_length=4)
    cube_jitter_xy: float = Field(ge=0.0, le=0.05, description="uniform +- jitter of each cube's x and y (m)")
    cube_jitter_yaw: float = Field(ge=0.0, le=math.pi, description="uniform +- jitter of each cube's yaw (rad)")
    head_pitch: float = Field(ge=-0.70, le=0.63)
    head_yaw: float = Field(ge=-2.08, le=2.08)
    settle_steps: int = Field(ge=0, le=5000)
    arm_only_collisions: bool = Field(description="disable collisions of Pepper's links other than the right arm")
    fixed_unused_joints: bool = Field(
        description="fix Pepper's joints the task never moves (legs, head, left arm, wheels, right elbow and wrist yaw) "
                    "at their held angles in a derived URDF: about 2x faster physics")

    @model_validator(mode="after")
    def _unique_cubes(self) -> SceneConfig:
        names = [cube.name for cube in self.cubes]
        if len(set(names)) != len(names):
            raise ValueError(f"cubes: names must be unique, got {names}")
        return self

    @model_validator(mode="after")
    def _cubes_on_the_table_apart(self) -> SceneConfig:
        """Every placement the jitter allows keeps each cube (at any yaw) on the table top and off the others."""
        radius = CUBE_EDGE / math.sqrt(2)  # the footprint's half-diagonal: its reach at any yaw
        for index, cube in enumerate(self.cubes):
            for axis, (centre, half) in enumerate(zip(self.table_xy, (size / 2 for size in TABLE_TOP_SIZE))):
                if abs(cube.xy[axis] - centre) + self.cube_jitter_xy + radius > half + 1e-9:
                    raise ValueError(
                        f"cubes.{index}.xy: {cube.name} at {list(cube.xy)} with cube_jitter_xy {self.cube_jitter_xy} "
                        f"can leave the table top ({TABLE_TOP_SIZE[0]} x {TABLE_TOP_SIZE[1]} m centred at "
                        f"table_xy {list(self.table_xy)}) along {'xy'[axis]}")
        for i, first in enumerate(self.cubes):
            for j, second in enumerate(self.cubes[i + 1:], start=i + 1):
                apart = math.dist(first.xy, second.xy)
                if apart < 2 * (radius + math.sqrt(2) * self.cube_jitter_xy):
                    raise ValueError(f"cubes.{j}.xy: {second.name} is {apart:.3f} m from {first.name}: with "
                                     f"cube_jitter_xy {self.cube_jitter_xy} the two can overlap")
        return self


class CameraConfig(_Strict):
    """Pepper's bottom (mouth) camera as the dataset sees it."""

    width: int = Field(ge=16, le=1280)
    height: int = Field(ge=12, le=960)


_JOINT = Literal[ARM_JOINTS]
_POSE_JOINT = Literal[POSE_JOINTS]


class ArmConfig(_Strict):
    """How normalised [-1, 1] commands move the four right-arm joints.

    Command -1 maps to ``ranges[joint][0]`` and +1 to ``ranges[joint][1]``; each
    range must lie within the joint's limits (RHand: hand opening, 0.02 closed).
    """

    ranges: dict[_JOINT, tuple[float, float]]
    home: dict[_JOINT, float]

    joint_speed: float = Field(gt=0.0, le=10.0, description="constant speed of the three arm joints (rad/s)")
    hand_speed: float = Field(gt=0.0, le=13.0, description="constant speed of RHand's finger joints (rad/s)")
    action_duration: float = Field(gt=0.0, le=2.0, description="simulated seconds one incremental action lasts (s)")
    action_mode: Literal["incremental", "reach", "delta"] = Field(
        description="incremental: each action drives the joints towards its target for action_duration; "
                    "reach: the joints reach the target at constant speed, for at most max_action_duration; "
                    "delta: each command rotates its joint at command x speed for action_duration "
                    "(targets move by at most 0.1 rad, RHand 0.6, per action by default)")
    max_action_duration: float = Field(gt=0.0, le=5.0, description="longest simulated time of a reach action (s)")
    elbow_yaw: float = Field(ge=-2.08, le=2.08, description="fixed RElbowYaw (rad)")
    wrist_yaw: float = Field(ge=-1.82, le=1.82, description="fixed RWristYaw (rad)")
    hand_friction: float = Field(gt=0.0, le=5.0, description="lateral friction of the right hand's links")

    @model_validator(mode="after")
    def _within_limits(self) -> ArmConfig:
        for field in ("ranges", "home"):
            values = getattr(self, field)
            if set(values) != set(ARM_JOINTS):
                raise ValueError(f"{field}: needs exactly the joints {list(ARM_JOINTS)}, got {sorted(values)}")
        for joint, (low, high) in self.ranges.items():
            lim_low, lim_high = ARM_LIMITS[joint]
            if not lim_low <= low < high <= lim_high:
                raise ValueError(f"ranges.{joint}: [{low}, {high}] must be increasing within [{lim_low}, {lim_high}]")
        for joint, angle in self.home.items():
            lim_low, lim_high = ARM_LIMITS[joint]
            if not lim_low <= angle <= lim_high:
                raise ValueError(f"home.{joint}: {angle} is outside the joint limits [{lim_low}, {lim_high}]")
        return self

    def bounds(self) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """The angles that commands -1 and +1 map to, in ``ARM_JOINTS`` order."""
        return (tuple(self.ranges[joint][0] for joint in ARM_JOINTS),
                tuple(self.ranges[joint][1] for joint in ARM_JOINTS))

    def steps_per_action(self, physics_hz: int) -> int:
        return max(1, round(self.action_duration * physics_hz))

    def max_steps_per_action(self, physics_hz: int) -> int:
        return max(1, round(self.max_action_duration * physics_hz))


class GraspConfig(_Strict):
    """The ground-truth success predicate (physical grasp, no attachment)."""

    lift_height: float = Field(gt=0.0, le=0.5, description="cube bottom above the table top (m)")
    min_hand_contacts: int = Field(ge=1, le=64, description="contact points between cube and right hand")
    min_hand_links: int = Field(ge=1, le=16, description="distinct right-hand links touching the cube")


class DemoConfig(_Strict):
    """The scripted grab-and-lift: joint targets (rad) for each phase, run for ``phase_steps``."""

    cube: str
    open_hand: float = Field(ge=0.02, le=0.98)
    closed_hand: float = Field(ge=0.02, le=0.98)
    pre_grasp_pitch: float = Field(ge=-2.08, le=2.08)
    grasp_pitch: float = Field(ge=-2.08, le=2.08)
    lift_pitch: float = Field(ge=-2.08, le=2.08)
    shoulder_roll: float = Field(ge=-1.56207, le=-0.00872665)
    elbow_roll: float = Field(ge=0.00872665, le=1.56207)
    miss_roll_offset: float = Field(ge=-1.0, le=1.0, description="shoulder-roll offset of the deliberate miss (rad)")
    phase_steps: int = Field(ge=1, le=5000)
    frames_per_phase: int = Field(ge=1, le=16)
    trials: int = Field(ge=1, le=1000, description="seeded repeats measuring the script's success rate")


class CaptureConfig(_Strict):
    """The labelled dataset: sessions of success / non-success mouth-camera images.

    Labels come only from the ground-truth predicate on each frame's simulator state.
    """

    sessions: int = Field(ge=1, le=100)
    success_per_session: int = Field(ge=1, le=100_000)
    failure_per_session: int = Field(ge=1, le=100_000)
    workers: int = Field(ge=1, le=16, description="parallel processes, one session each")
    session_offset: dict[_POSE_JOINT, float] = Field(
        description="max |offset| (rad) of each session's arm working space, drawn per session")
    hold_ranges: dict[_POSE_JOINT, tuple[float, float]] = Field(
        description="joint ranges (rad) of the poses visited while holding a cube")
    hold_frames_per_grasp: int = Field(ge=1, le=1000)
    hold_move_steps: int = Field(ge=1, le=2000, description="physics steps between two hold frames")
    hard_frames_per_grasp: int = Field(ge=0, le=50, description="approach and drop frames kept per grasp")
    random_frames_per_episode: int = Field(ge=1, le=1000)
    near_cube_fraction: float = Field(ge=0.0, le=1.0, description="random poses aimed next to a cube")
    moved_cube_fraction: float = Field(ge=0.0, le=1.0, description="random episodes with cubes moved or fallen")
    rollout_fraction: float = Field(ge=0.0, le=1.0, description="random episodes that are rollouts of random "
                                                                "reach actions with physics (0 = none)")
    max_penetration: float = Field(ge=0.0, le=0.02, description="deepest hand/object overlap accepted (m)")
    visible_pixels: int = Field(ge=0, le=100_000, description="pixels of the held cube a success frame must show")
    max_episodes: int = Field(ge=1, le=1_000_000, description="give up on a session after this many episodes")
    sheet_samples: int = Field(ge=2, le=400, description="thumbnails on each session's contact sheet")

    @model_validator(mode="after")
    def _ranges(self) -> CaptureConfig:
        joints = set(POSE_JOINTS)
        for field in ("session_offset", "hold_ranges"):
            if set(getattr(self, field)) != joints:
                raise ValueError(f"{field}: needs exactly the joints {sorted(joints)}")
        for joint, (low, high) in self.hold_ranges.items():
            if not ARM_LIMITS[joint][0] <= low < high <= ARM_LIMITS[joint][1]:
                raise ValueError(f"hold_ranges.{joint}: [{low}, {high}] must be increasing within {ARM_LIMITS[joint]}")
        return self


class ClassifierConfig(_Strict):
    """The reward classifier: session split, input size and the training grid."""

    train_sessions: tuple[int, ...] = Field(min_length=1)
    val_sessions: tuple[int, ...] = Field(min_length=1)
    test_sessions: tuple[int, ...] = Field(min_length=1)
    width: int = Field(ge=16, le=640)
    height: int = Field(ge=12, le=480)
    epochs: tuple[int, ...] = Field(min_length=1, description="grid: one configuration per (epochs, batch size)")
    batch_sizes: tuple[int, ...] = Field(min_length=1)
    learning_rate: float = Field(gt=0.0, le=1.0)

    @model_validator(mode="after")
    def _split(self) -> ClassifierConfig:
        groups = (self.train_sessions, self.val_sessions, self.test_sessions)
        flat = [s for group in groups for s in group]
        if len(set(flat)) != len(flat):
            raise ValueError(f"train_sessions: train/val/test sessions must not overlap, got {list(groups)}")
        if min(flat) < 0:
            raise ValueError("train_sessions: session numbers must be >= 0")
        for name in ("epochs", "batch_sizes"):
            values = getattr(self, name)
            if min(values) < 1 or len(set(values)) != len(values):
                raise ValueError(f"{name}: values must be distinct and >= 1, got {list(values)}")
        return self


class RewardConfig(_Strict):
    """How the exported reward model is run."""

    runtime: Literal["onnx", "keras"]
    threads: int = Field(ge=1, le=16)
    latency_repeats: int = Field(ge=1, le=100_000)
    curve_frames_per_phase: int = Field(ge=1, le=64, description="frames per scripted phase in the reward curve")


class MiningConfig(_Strict):
    """The second classifier round: hard frames mined with the round-1 reward model (0 episodes = one round)."""

    episodes: int = Field(ge=0, le=100_000, description="search episodes of reach actions (0: no second round)")
    steps: int = Field(ge=1, le=1_000, description="reach actions per search episode")
    exploit: float = Field(ge=0.0, le=1.0, description="probability that an action steps from the episode's best command")
    sigma: float = Field(gt=0.0, le=2.0, description="std of that step, in normalised command units")
    min_probability: float = Field(gt=0.0, lt=1.0, description="keep frames the round-1 model scores at least this")
    workers: int = Field(ge=1, le=64, description="processes mining in parallel")
    audit_episodes: int = Field(ge=0, le=10_000, description="fresh search episodes that measure each round's false positives")


class EnvConfig(_Strict):
    """The Gymnasium environment around the scene (episode length, reward camera, termination)."""

    max_episode_steps: int = Field(ge=1, le=10_000, description="time limit (the paper: 50 actions)")
    success_threshold: float = Field(gt=0.0, le=1.0, description="episode ends when predicted success >= this")
    reward_camera: tuple[int, int] = Field(description="(width, height) the mouth camera renders for the reward")
    reward_temperature: float = Field(
        gt=0.0, le=100.0, description="reward = softmax(logits / T)[success]; 1 = the classifier's probability "
                                      "(the paper). Termination always uses the untempered probability")
    success_bootstrap: bool = Field(
        description="report an episode ended by predicted success to the learner as truncated, not terminal, "
                    "so the value of the success state is bootstrapped (false = the paper: terminal)")
    reward_history_pad: float = Field(
        ge=0.0, le=1.0, description="rewards15: the value the history starts filled with (the paper does not say; "
                                    "0 = ours so far). 0.5 lets a policy count its first 14 steps at temperature 1, "
                                    "where the rewards before a lift are ~1e-5, as indistinguishable from 0")
    action_margin: float = Field(
        ge=0.0, le=1.0, description="an action a reaches the arm as clip((1 + m) a, -1, 1): the bounds of the ranges "
                                    "are then hit from |a| >= 1 / (1 + m), inside tanh's reach (0 = the paper)")

    @model_validator(mode="after")
    def _camera(self) -> EnvConfig:
        width, height = self.reward_camera
        if not (16 <= width <= 1280 and 12 <= height <= 960):
            raise ValueError(f"reward_camera: [{width}, {height}] is outside [16..1280] x [12..960]")
        return self


class PCAConfig(_Strict):
    """PCA of camera images (the pca50 representation), fitted on the training sessions only."""

    width: int = Field(ge=8, le=640, description="images are resized to this before projection")
    height: int = Field(ge=6, le=480)
    max_images: int = Field(ge=60, le=1_000_000, description="at most this many training images are used")


class EmbeddingConfig(_Strict):
    """The ImageNet-pretrained image encoder of the embeddings representation."""

    backbone: Literal["efficientnet_lite0", "resnet50"]
    resnet50_weights: str | None = Field(description="local Keras ResNet50 weights file (backbone resnet50 only)")
    width: int = Field(ge=32, le=640, description="frames are resized to this before encoding")
    height: int = Field(ge=32, le=480)

    @model_validator(mode="after")
    def _weights(self) -> EmbeddingConfig:
        if self.backbone == "resnet50" and not self.resnet50_weights:
            raise ValueError("resnet50_weights: backbone resnet50 needs a local weights file (nothing is downloaded)")
        return self


class RepresentationsConfig(_Strict):
    """Resources the state representations are built from."""

    pca: PCAConfig
    embedding: EmbeddingConfig


#: SB3 hyperparameters a profile may override (an empty mapping = SB3's defaults, the paper protocol).
#: ``action_noise_sigma`` adds Gaussian exploration noise N(0, sigma) to every action dimension,
#: ``ou_noise_sigma`` Ornstein-Uhlenbeck noise (theta 0.15, dt 0.01, SB3's) of that sigma
#: (SB3's DDPG/TD3 default to none); at most one of the two.
HYPERPARAMETERS = ("learning_rate", "buffer_size", "learning_starts", "batch_size", "tau", "gamma",
                   "train_freq", "gradient_steps", "action_noise_sigma", "ou_noise_sigma")
INTEGER_HYPERPARAMETERS = ("buffer_size", "learning_starts", "batch_size", "train_freq", "gradient_steps")


class DemonstrationSizes(_Strict):
    """A representation's own demonstration sizes (unset = ``policy.demonstrations``' value)."""

    episodes: int | None = Field(default=None, ge=1, le=10_000)
    bc_steps: int | None = Field(default=None, ge=0, le=1_000_000)
    critic_steps: int | None = Field(default=None, ge=0, le=1_000_000)


class DemonstrationAim(_Strict):
    """Where the demonstrated grasp closes and what it shows (unset = the demo's grasp, lifted to
    :data:`pepperlift.demonstrations.SHOW_POSE`). Joint angles in rad, checked against ``arm.ranges``."""

    shoulder_roll: float | None = Field(default=None, ge=-1.56207, le=-0.00872665,
                                        description="RShoulderRoll of the descent and the close (unset = demo.shoulder_roll)")
    show_pose: tuple[float, float, float] | None = Field(
        default=None, description="(RShoulderPitch, RElbowRoll, RShoulderRoll) the lift goes to (unset = SHOW_POSE)")
    retry_rolls: tuple[float, ...] = Field(
        default=(), max_length=8,
        description="RShoulderRoll of the second, third, ... attempt after a lift the reward model did not end "
                    "(then the cycle starts again); () = every attempt at shoulder_roll")

    @model_validator(mode="after")
    def _retry_rolls(self) -> DemonstrationAim:
        low, high = ARM_LIMITS["RShoulderRoll"]
        stray = [roll for roll in self.retry_rolls if not low <= roll <= high]
        if stray:
            raise ValueError(f"retry_rolls: {stray} outside RShoulderRoll's limits [{low:g}, {high:g}]")
        return self


class DemonstrationsConfig(_Strict):
    """Learning from scripted demonstrations (:mod:`pepperlift.demonstrations`); ``episodes: 0`` = off (the paper)."""

    episodes: int = Field(ge=0, le=10_000, description="noisy grasp demonstrations played into the replay buffer "
                                                        "(their steps count against the training budget)")
    sigma: float = Field(ge=0.0, le=2.0, description="Gaussian noise on each demonstrated command")
    bc_steps: int = Field(ge=0, le=1_000_000, description="behaviour-cloning steps of the actor before training")
    critic_steps: int = Field(ge=0, le=1_000_000, description="critic updates (actor frozen) before training")
    bc_weight: float = Field(ge=0.0, le=1000.0, description="weight of the cloning loss added after every "
                                                            "actor update during training (0 = none)")
    per_representation: dict[str, DemonstrationSizes] = Field(
        description="smaller sizes for the representations whose budgets are cut (pixel learners), when on")
    aim: DemonstrationAim = Field(default_factory=DemonstrationAim,
                                  description="where the grasp closes and what it shows (a lever; unset = the demo's)")

    def for_representation(self, name: str) -> dict:
        """The sizes ``name`` trains with, as a dict; ``{}`` when demonstrations are off."""
        if self.episodes == 0:
            return {}
        own = self.per_representation.get(name)
        sizes = own.model_dump(exclude_none=True) if own else {}
        aim = self.aim.model_dump(mode="json", exclude_defaults=True)  # only what a setting aims
        return {**self.model_dump(exclude={"per_representation", "aim"}), **sizes, **({"aim": aim} if aim else {})}


class SelectionConfig(_Strict):
    """Checkpoint selection during training, in the manner of SB3's ``EvalCallback``: every ``every`` steps the
    actor plays ``episodes`` deterministic episodes (seeded ``seed + k``, neither test nor validation seeds) and
    the cell keeps the checkpoint the **reward model** ended most of (ties: the later one). ``every: 0`` = off."""

    every: int = Field(ge=0, le=10_000_000, description="training steps between checkpoints scored; 0 = off")
    episodes: int = Field(ge=1, le=1000, description="deterministic episodes that score each checkpoint")
    seed: int = Field(ge=0, description="episode k of a scoring resets with seed + k")


class ExtraSeedsConfig(_Strict):
    """More seeds for some representations (the grid is algorithms x representations x seeds plus these)."""

    representations: tuple[str, ...]
    seeds: tuple[int, ...]


class PolicyConfig(_Strict):
    """Policy training: the algorithm x representation x seed grid and its budgets."""

    algorithms: tuple[str, ...] = Field(min_length=1)
    representations: tuple[str, ...] = Field(min_length=1)
    seeds: tuple[int, ...] = Field(min_length=1)
    timesteps: dict[str, int] = Field(description="training timesteps per representation")
    hyperparameters: dict[str, float | int] = Field(description="overrides of SB3's defaults; {} = defaults")
    n_envs: int = Field(ge=1, le=16, description="environments stepped in parallel processes")
    replay_buffer_gb: float = Field(gt=0.0, le=512.0, description="replay buffers are capped to this size")
    torch_threads: int = Field(ge=1, le=64)
    device: Literal["cpu", "auto", "cuda"] = Field(
        description="the learners' torch device: cpu (the same numbers on every run of one machine type), auto "
                    "(a GPU when the stage sees one; `grid run` gives one to each pixel cell where the cluster "
                    "has GPUs) or cuda (a GPU required)")
    demonstrations: DemonstrationsConfig
    setting: str = Field(description="the lever setting of ablation.settings merged over arm, env and policy for "
                                     "every cell (sb3_defaults = {} = the paper protocol)")
    extra_seeds: ExtraSeedsConfig
    selection: SelectionConfig = Field(default_factory=lambda: SelectionConfig(every=0, episodes=20, seed=300_000),
                                       description="keep the best checkpoint by predicted success (a lever; off)")

    def cells(self) -> list[tuple[str, str, int]]:
        """Every (algorithm, representation, seed) of the grid, extra seeds included."""
        return [(algo, rep, seed) for algo in self.algorithms for rep in self.representations
                for seed in self.seeds + (self.extra_seeds.seeds if rep in self.extra_seeds.representations else ())]

    @model_validator(mode="after")
    def _names(self) -> PolicyConfig:
        # Algorithm and representation names are checked against their registries by the stages that use
        # them (pepperlift.policy.grid_params): this module is schema only and imports no registry.
        for field in ("algorithms", "representations", "seeds"):
            values = getattr(self, field)
            if len(set(values)) != len(values):
                raise ValueError(f"{field}: values must be distinct, got {list(values)}")
        if min(self.seeds + self.extra_seeds.seeds, default=0) < 0:
            raise ValueError("seeds: seeds must be >= 0")
        extra = self.extra_seeds
        if set(extra.seeds) & set(self.seeds) or len(set(extra.seeds)) != len(extra.seeds):
            raise ValueError(f"extra_seeds: seeds {list(extra.seeds)} must be distinct and not in seeds {list(self.seeds)}")
        stray = [name for name in extra.representations if name not in self.representations]
        if stray:
            raise ValueError(f"extra_seeds: representations {stray} are not in policy.representations")
        missing = [name for name in self.representations if name not in self.timesteps]
        if missing:
            raise ValueError(f"timesteps: no budget for {missing}")
        for name, steps in self.timesteps.items():
            if not 1 <= steps <= 10_000_000:
                raise ValueError(f"timesteps: {name}: {steps} must be in [1, 10000000]")
        for key, value in self.hyperparameters.items():
            if key not in HYPERPARAMETERS:
                raise ValueError(f"hyperparameters: unknown key {key!r}; allowed: {list(HYPERPARAMETERS)}")
            if key in INTEGER_HYPERPARAMETERS and not isinstance(value, int):
                raise ValueError(f"hyperparameters: {key}: must be an integer, got {value!r}")
            lowest = 0 if key == "learning_starts" else 1e-12
            if value < lowest:
                raise ValueError(f"hyperparameters: {key}: {value} must be {'>= 0' if lowest == 0 else '> 0'}")
        if {"action_noise_sigma", "ou_noise_sigma"} <= set(self.hyperparameters):
            raise ValueError("hyperparameters: give action_noise_sigma (Gaussian) or ou_noise_sigma, not both")
        return self


class EvaluationConfig(_Strict):
    """Testing trained policies with deterministic actions in fresh, seeded episodes."""

    timesteps: int = Field(ge=1, le=10_000_000, description="test timesteps per policy (whole episodes)")
    min_episodes: dict[str, int] = Field(
        description="per representation: test at least this many episodes, even past timesteps")
    seed: int = Field(ge=0, le=2**31 - 1, description="episode k is reset with seed + k")
    filmstrip_representations: tuple[str, ...] = Field(description="representations whose best policy is filmed")
    filmstrip_columns: int = Field(ge=1, le=20)


#: Top-level sections an ablation setting may override (the levers; capture and classifier stay fixed).
ABLATION_SECTIONS = ("arm", "env", "policy")


class AblationConfig(_Strict):
    """The lever study: one policy per (setting, algorithm, seed), scored on validation episodes.

    Each setting is a nested mapping merged over params (sections ``arm``, ``env``, ``policy``);
    ``{}`` is the base profile. Validation episodes are seeded ``validation_seed + k``, apart from
    the test episodes (``evaluation.seed``), so the winner is never chosen on test seeds.
    """

    representation: str
    algorithms: tuple[str, ...] = Field(min_length=1)
    seeds: tuple[int, ...] = Field(min_length=1)
    timesteps: int = Field(ge=1, le=10_000_000)
    validation_seed: int = Field(ge=0, le=2**31 - 1)
    validation_episodes: int = Field(ge=1, le=100_000)
    settings: dict[str, dict[str, Any]] = Field(min_length=1, description="name -> params overrides")
    run: tuple[str, ...] = Field(min_length=1, description="settings trained by the ablation pipeline, in order")

    @model_validator(mode="after")
    def _names(self) -> AblationConfig:
        unknown = [name for name in self.run if name not in self.settings]
        if unknown:
            raise ValueError(f"run: {unknown} are not in ablation.settings {sorted(self.settings)}")
        for name, overrides in self.settings.items():
            if not name.replace("_", "").isalnum():
                raise ValueError(f"settings: name {name!r} must be letters, digits and _")
            bad = sorted(set(overrides) - set(ABLATION_SECTIONS))
            if bad:
                raise ValueError(f"settings: {name}: may override only {list(ABLATION_SECTIONS)}, got {bad}")
        return self


class Params(_Strict):
    """Everything in params.yaml."""

    profile: Literal["smoke", "default", "paper"]
    seed: int = Field(ge=0, le=2**31 - 1)
    scene: SceneConfig
    camera: CameraConfig
    arm: ArmConfig
    grasp: GraspConfig
    demo: DemoConfig
    capture: CaptureConfig
    classifier: ClassifierConfig
    reward: RewardConfig
    mining: MiningConfig
    env: EnvConfig
    representations: RepresentationsConfig
    policy: PolicyConfig
    evaluation: EvaluationConfig
    ablation: AblationConfig

    @model_validator(mode="after")
    def _cross_checks(self) -> Params:
        names = [cube.name for cube in self.scene.cubes]
        if self.demo.cube not in names:
            raise ValueError(f"demo.cube: {self.demo.cube!r} is not one of scene.cubes {names}")
        index = names.index(self.demo.cube)
        distance = math.dist(self.scene.cubes[index].xy, RIGHT_SHOULDER_XY)
        if distance > ARM_REACH:
            raise ValueError(f"scene.cubes.{index}.xy: the grasped cube {self.demo.cube} is {distance:.3f} m from "
                             f"Pepper's right shoulder {list(RIGHT_SHOULDER_XY)} in the table's plane; the arm "
                             f"reaches {ARM_REACH} m")
        c = self.classifier
        used = max(c.train_sessions + c.val_sessions + c.test_sessions)
        if used >= self.capture.sessions:
            raise ValueError(f"classifier.train_sessions: session {used} does not exist "
                             f"(capture.sessions = {self.capture.sessions})")
        missing = [name for name in self.policy.representations if name not in self.evaluation.min_episodes]
        if missing:
            raise ValueError(f"evaluation.min_episodes: no episode count for {missing}")
        if any(not 1 <= n <= 100_000 for n in self.evaluation.min_episodes.values()):
            raise ValueError(f"evaluation.min_episodes: counts must lie in [1, 100000], "
                             f"got {dict(self.evaluation.min_episodes)}")
        if self.policy.setting not in self.ablation.settings:
            raise ValueError(f"policy.setting: {self.policy.setting!r} is not in ablation.settings "
                             f"{sorted(self.ablation.settings)}")
        if self.policy.demonstrations.episodes > 0 and self.arm.action_mode not in ("reach", "delta"):
            raise ValueError("policy.demonstrations: the scripted grasp is written for arm.action_mode reach or "
                             f"delta, got {self.arm.action_mode!r}; set demonstrations.episodes to 0 or change the mode")
        if self.policy.demonstrations.episodes > 0:
            self._aim_within_ranges()
        if self.ablation.validation_seed == self.evaluation.seed:
            raise ValueError("ablation.validation_seed: must differ from evaluation.seed (test seeds stay unseen)")
        if self.policy.selection.seed in (self.evaluation.seed, self.ablation.validation_seed):
            raise ValueError("policy.selection.seed: must differ from evaluation.seed and ablation.validation_seed "
                             "(a checkpoint is never chosen on the episodes that score it)")
        for name in self.evaluation.filmstrip_representations:
            if name not in self.policy.representations:
                raise ValueError(f"evaluation.filmstrip_representations: {name!r} is not trained "
                                 f"(policy.representations = {list(self.policy.representations)})")
        return self


    def _aim_within_ranges(self) -> None:
        """ValueError naming each aimed joint angle that ``arm.ranges`` cannot command (or a mode without aim)."""
        aim = self.policy.demonstrations.aim
        named = [] if aim.shoulder_roll is None else [("shoulder_roll", "RShoulderRoll", aim.shoulder_roll)]
        named += [(f"retry_rolls[{i}]", "RShoulderRoll", roll) for i, roll in enumerate(aim.retry_rolls)]
        if aim.show_pose is not None:
            named += [("show_pose", joint, angle)
                      for joint, angle in zip(("RShoulderPitch", "RElbowRoll", "RShoulderRoll"), aim.show_pose)]
        if named and self.arm.action_mode != "reach":
            raise ValueError(f"policy.demonstrations.aim: needs arm.action_mode reach (the {self.arm.action_mode} "
                             "grasp is fixed)")
        bounds = {joint: (min(pair), max(pair)) for joint, pair in self.arm.ranges.items()}
        outside = [f"{field} {joint} {angle:g} not in [{bounds[joint][0]:g}, {bounds[joint][1]:g}]"
                   for field, joint, angle in named if not bounds[joint][0] <= angle <= bounds[joint][1]]
        if outside:
            raise ValueError("policy.demonstrations.aim: outside arm.ranges: " + ", ".join(outside))


def apply_overrides(raw: dict, overrides: dict) -> dict:
    """``raw`` params with ``overrides`` merged in (nested mappings merge; other values replace)."""
    merged = copy.deepcopy(raw)
    for key, value in overrides.items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key] = apply_overrides(merged[key], value)
        else:
            merged[key] = copy.deepcopy(value)
    return merged


def _describe(error: ValidationError, source: str) -> str:
    """One line per problem: ``source: dotted.key: message (got value)``.

    Cross-field validators name their sub-key by starting the message with ``key: ``.
    """
    lines = []
    for item in error.errors():
        parts = [str(part) for part in item["loc"]]
        message = item["msg"].removeprefix("Value error, ")
        if item["type"] == "value_error" and ": " in message and " " not in message.split(": ", 1)[0]:
            sub_key, message = message.split(": ", 1)
            parts.append(sub_key)
        value = item.get("input")
        got = "" if item["type"] in ("missing", "value_error") or isinstance(value, dict) else f" (got {value!r})"
        lines.append(f"{source}: {'.'.join(parts) or '(top level)'}: {message}{got}")
    return "\n".join(lines)


def with_setting(params: Params, name: str) -> Params:
    """``params`` with the lever setting ``ablation.settings[name]`` merged over them (validated again), and
    ``policy.setting`` naming it."""
    if name not in params.ablation.settings:
        raise ConfigError(f"ablation.settings: no setting {name!r}; choose one of {sorted(params.ablation.settings)}")
    if not params.ablation.settings[name] and params.policy.setting == name:
        return params
    return _validated(_merged(params, name), source=f"params.yaml + ablation.settings.{name}")


def _validated(raw: dict, source: str) -> Params:
    try:
        # JSON mode: arrays may fill tuples, but no string is ever coerced to a number.
        return Params.model_validate_json(json.dumps(raw, default=str))
    except ValidationError as error:
        raise ConfigError(_describe(error, source)) from None


def _merged(params: Params, name: str) -> dict:
    """The raw params of lever setting ``name``: its overrides merged over ``params``, ``policy.setting`` naming it."""
    merged = apply_overrides(params.model_dump(mode="json"), params.ablation.settings[name])
    merged["policy"]["setting"] = name
    return merged


def check_settings(params: Params, source: str = "params.yaml") -> None:
    """Validate every lever setting of ``ablation.settings`` merged over ``params`` as its cell merges it
    (:func:`with_setting`): a bad value in the tenth setting fails when params are read, before any stage runs,
    not hours into the study. ConfigError naming ``ablation.settings.<name>`` and the key it sets."""
    problems = []
    for name in params.ablation.settings:
        try:
            _validated(_merged(params, name), f"{source}: ablation.settings.{name}")
        except ConfigError as error:
            problems.append(str(error))
    if problems:
        raise ConfigError("\n".join(problems))


def parse_params(raw: Any, source: str = "params.yaml") -> Params:
    """Validate a parsed params mapping and every lever setting merged over it (:func:`check_settings`);
    raise ConfigError naming every bad key."""
    if not isinstance(raw, dict):
        raise ConfigError(f"{source}: expected a mapping at the top level, got {type(raw).__name__}")
    params = _validated(raw, source)
    check_settings(params, source)
    return params

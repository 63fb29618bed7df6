"""The learning side's params: the reward classifier and model, mining, the env, the state representations,
the policy grid with its demonstrations, and the test episodes."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, model_validator

from pepperlift.config.base import DEVICES, Strict
from pepperlift.core.joints import ARM_LIMITS

class ClassifierConfig(Strict):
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


class RewardConfig(Strict):
    """How the exported reward model is run."""

    runtime: Literal["onnx", "keras"]
    threads: int = Field(ge=1, le=16)
    latency_repeats: int = Field(ge=1, le=100_000)
    curve_frames_per_phase: int = Field(ge=1, le=64, description="frames per scripted phase in the reward curve")


class MiningConfig(Strict):
    """The second classifier round: hard frames mined with the round-1 reward model (0 episodes = one round)."""

    episodes: int = Field(ge=0, le=100_000, description="search episodes of reach actions (0: no second round)")
    steps: int = Field(ge=1, le=1_000, description="reach actions per search episode")
    exploit: float = Field(ge=0.0, le=1.0, description="probability that an action steps from the episode's best command")
    sigma: float = Field(gt=0.0, le=2.0, description="std of that step, in normalised command units")
    min_probability: float = Field(gt=0.0, lt=1.0, description="keep frames the round-1 model scores at least this")
    workers: int = Field(ge=1, le=64, description="processes mining in parallel")
    audit_episodes: int = Field(ge=0, le=10_000, description="fresh search episodes that measure each round's false positives")


class EnvConfig(Strict):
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


class PCAConfig(Strict):
    """PCA of camera images (the pca50 representation), fitted on the training sessions only."""

    width: int = Field(ge=8, le=640, description="images are resized to this before projection")
    height: int = Field(ge=6, le=480)
    max_images: int = Field(ge=60, le=1_000_000, description="at most this many training images are used")


class EmbeddingConfig(Strict):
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


class RepresentationsConfig(Strict):
    """Resources the state representations are built from."""

    pca: PCAConfig
    embedding: EmbeddingConfig


#: SB3 hyperparameters a profile may override (an empty mapping = SB3's defaults, the paper protocol).
#: ``action_noise_sigma`` adds Gaussian exploration noise N(0, sigma) to every action dimension,
#: ``ou_noise_sigma`` Ornstein-Uhlenbeck noise (theta 0.15, dt 0.01, SB3's) of that sigma
#: (SB3's DDPG/TD3 default to none); at most one of the two. ``critic_layer_norm: 1`` (a lever; 0 or unset = SB3's
#: critic) puts a LayerNorm after each hidden layer of the critic (:mod:`pepperlift.rl.policies`).
HYPERPARAMETERS = ("learning_rate", "buffer_size", "learning_starts", "batch_size", "tau", "gamma",
                   "train_freq", "gradient_steps", "action_noise_sigma", "ou_noise_sigma", "critic_layer_norm")
INTEGER_HYPERPARAMETERS = ("buffer_size", "learning_starts", "batch_size", "train_freq", "gradient_steps",
                           "critic_layer_norm")


class DemonstrationSizes(Strict):
    """A representation's own demonstration sizes (unset = ``policy.demonstrations``' value)."""

    episodes: int | None = Field(default=None, ge=1, le=10_000)
    bc_steps: int | None = Field(default=None, ge=0, le=1_000_000)
    critic_steps: int | None = Field(default=None, ge=0, le=1_000_000)


class DemonstrationAim(Strict):
    """Where the demonstrated grasp closes and what it shows (unset = the demo's grasp, lifted to
    :data:`pepperlift.rl.demonstrations.SHOW_POSE`). Joint angles in rad, checked against ``arm.ranges``."""

    shoulder_roll: float | None = Field(default=None, ge=-1.56207, le=-0.00872665,
                                        description="RShoulderRoll of the descent and the close (unset = demo.shoulder_roll)")
    show_pose: tuple[float, float, float] | None = Field(
        default=None, description="(RShoulderPitch, RElbowRoll, RShoulderRoll) the lift goes to (unset = SHOW_POSE)")
    retry_rolls: tuple[float, ...] = Field(
        default=(), max_length=8,
        description="RShoulderRoll of the second, third, ... attempt after a lift the reward model did not end "
                    "(then the cycle starts again); () = every attempt at shoulder_roll")
    track_cube: bool = Field(
        default=False,
        description="the demonstrator sees the table, as a teleoperator would: each episode's grasp turns sideways "
                    "to where the demo's cube is (RShoulderRoll, RElbowRoll past the roll's limit; "
                    "pepperlift.rl.demonstrations.grasp_angles). The policy's observation and reward never hold it")

    @model_validator(mode="after")
    def _retry_rolls(self) -> DemonstrationAim:
        low, high = ARM_LIMITS["RShoulderRoll"]
        stray = [roll for roll in self.retry_rolls if not low <= roll <= high]
        if stray:
            raise ValueError(f"retry_rolls: {stray} outside RShoulderRoll's limits [{low:g}, {high:g}]")
        return self


#: The levers of ``policy.demonstrations`` whose default 0 is off: a cell's demonstrations name them only when on.
LEVERS = ("intervene_after", "demo_batch_fraction")


class DemonstrationsConfig(Strict):
    """Learning from scripted demonstrations (:mod:`pepperlift.rl.demonstrations`); ``episodes: 0`` = off (the paper)."""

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
    intervene_after: int = Field(
        default=0, ge=0, le=10_000,
        description="interventions (a lever, HIL-SERL's with the script as the human): a training episode still open "
                    "after this many steps is played to its end by the demonstrator (sigma, aim as the "
                    "demonstrations); those the reward model ends join the cloned pairs. 0 = off; below "
                    "env.max_episode_steps")
    demo_batch_fraction: float = Field(
        default=0.0, ge=0.0, lt=1.0,
        description="share of every learner batch drawn from the demonstrations' transitions, the rest uniformly from "
                    "the whole buffer (a lever; 0.5 = RLPD's symmetric sampling); 0 = off: SB3's uniform sampling")

    def for_representation(self, name: str) -> dict:
        """The sizes ``name`` trains with, as a dict; ``{}`` when demonstrations are off."""
        if self.episodes == 0:
            return {}
        own = self.per_representation.get(name)
        sizes = own.model_dump(exclude_none=True) if own else {}
        aim = self.aim.model_dump(mode="json", exclude_defaults=True)  # only what a setting aims
        levers = {key: getattr(self, key) for key in LEVERS if getattr(self, key)}  # only those that are on
        return {**self.model_dump(exclude={"per_representation", "aim", *LEVERS}), **sizes,
                **({"aim": aim} if aim else {}), **levers}


class SelectionConfig(Strict):
    """Checkpoint selection during training, in the manner of SB3's ``EvalCallback``: every ``every`` steps the
    actor plays ``episodes`` deterministic episodes (seeded ``seed + k``, neither test nor validation seeds) and
    the cell keeps the checkpoint the **reward model** ended most of (ties: the later one). ``every: 0`` = off."""

    every: int = Field(ge=0, le=10_000_000, description="training steps between checkpoints scored; 0 = off")
    episodes: int = Field(ge=1, le=1000, description="deterministic episodes that score each checkpoint")
    seed: int = Field(ge=0, description="episode k of a scoring resets with seed + k")


class ExtraSeedsConfig(Strict):
    """More seeds for some representations (the grid is algorithms x representations x seeds plus these)."""

    representations: tuple[str, ...]
    seeds: tuple[int, ...]


class PaperProtocolConfig(Strict):
    """The paper's protocol beside the grid (Table 1's ``paper_protocol`` control): for each algorithm and each of
    ``representations`` x ``seeds``, a policy trained with the lever setting ``setting`` (``sb3_defaults``: SB3's
    defaults, no demonstrations, no checkpoint selection) at the grid's budget for that representation, scored
    on the grid's test episodes. ``representations: []`` = off."""

    setting: str = Field(description="the lever setting of ablation.settings these policies train with")
    representations: tuple[str, ...] = Field(description="of policy.representations; [] = no such control")
    seeds: tuple[int, ...] = Field(min_length=1)


class PolicyConfig(Strict):
    """Policy training: the algorithm x representation x seed grid and its budgets."""

    algorithms: tuple[str, ...] = Field(min_length=1)
    representations: tuple[str, ...] = Field(min_length=1)
    seeds: tuple[int, ...] = Field(min_length=1)
    timesteps: dict[str, int] = Field(description="training timesteps per representation")
    hyperparameters: dict[str, float | int] = Field(description="overrides of SB3's defaults; {} = defaults")
    n_envs: int = Field(ge=1, le=16, description="environments stepped in parallel processes")
    replay_buffer_gb: float = Field(gt=0.0, le=512.0, description="replay buffers are capped to this size")
    torch_threads: int = Field(ge=1, le=64)
    device: Literal[DEVICES] = Field(
        description="the learners' torch device: cpu (the same numbers on every run of one machine type), auto "
                    "(a GPU when the stage sees one; `grid run` gives one to each pixel cell where the cluster "
                    "has GPUs) or cuda (a GPU required)")
    demonstrations: DemonstrationsConfig
    setting: str = Field(description="the lever setting of ablation.settings merged over arm, env and policy for "
                                     "every cell (sb3_defaults = {} = the paper protocol)")
    extra_seeds: ExtraSeedsConfig
    selection: SelectionConfig = Field(default_factory=lambda: SelectionConfig(every=0, episodes=20, seed=300_000),
                                       description="keep the best checkpoint by predicted success (a lever; off)")
    paper_protocol: PaperProtocolConfig = Field(
        default_factory=lambda: PaperProtocolConfig(setting="sb3_defaults", representations=(), seeds=(0,)),
        description="the paper's protocol trained beside some cells as their control (off by default)")

    def cells(self) -> list[tuple[str, str, int]]:
        """Every (algorithm, representation, seed) of the grid, extra seeds included."""
        return [(algo, rep, seed) for algo in self.algorithms for rep in self.representations
                for seed in self.seeds + (self.extra_seeds.seeds if rep in self.extra_seeds.representations else ())]

    @model_validator(mode="after")
    def _names(self) -> PolicyConfig:
        # Algorithm and representation names are checked against their registries by the stages that use
        # them (pepperlift.rl.spec.grid_params): this module is schema only and imports no registry.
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
        paper = self.paper_protocol
        stray = [name for name in paper.representations if name not in self.representations]
        if stray:
            raise ValueError(f"paper_protocol: representations {stray} are not in policy.representations")
        if len(set(paper.seeds)) != len(paper.seeds) or min(paper.seeds) < 0:
            raise ValueError(f"paper_protocol: seeds {list(paper.seeds)} must be distinct and >= 0")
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
            if key == "critic_layer_norm":
                if value not in (0, 1):
                    raise ValueError(f"hyperparameters: critic_layer_norm: 0 (SB3's critic) or 1, got {value!r}")
                continue
            lowest = 0 if key == "learning_starts" else 1e-12
            if value < lowest:
                raise ValueError(f"hyperparameters: {key}: {value} must be {'>= 0' if lowest == 0 else '> 0'}")
        if {"action_noise_sigma", "ou_noise_sigma"} <= set(self.hyperparameters):
            raise ValueError("hyperparameters: give action_noise_sigma (Gaussian) or ou_noise_sigma, not both")
        return self


class EvaluationConfig(Strict):
    """Testing trained policies with deterministic actions in fresh, seeded episodes."""

    timesteps: int = Field(ge=1, le=10_000_000, description="test timesteps per policy (whole episodes)")
    min_episodes: dict[str, int] = Field(
        description="per representation: test at least this many episodes, even past timesteps")
    seed: int = Field(ge=0, le=2**31 - 1, description="episode k is reset with seed + k")
    filmstrip_representations: tuple[str, ...] = Field(description="representations whose best policy is filmed")
    filmstrip_columns: int = Field(ge=1, le=20)


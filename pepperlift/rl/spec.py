"""One cell of the policy grid: the algorithms, a cell's spec (:class:`TrainSpec`) and how params name it.

The paper trained DDPG and TD3 with Stable-Baselines3's defaults for 10 000 timesteps; :meth:`TrainSpec.deviations`
lists every way a cell differs from that protocol. Algorithm and representation names are checked against their
registries here (:func:`grid_params`), so that :mod:`pepperlift.config` stays schema only.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field, replace

from pepperlift.config.base import DEVICES, ConfigError
from pepperlift.config.params import Params, with_overrides, with_setting
from pepperlift.core.artifacts import ArtifactError

#: Algorithm name -> Stable-Baselines3 class name (resolved lazily; SB3 imports torch). SAC is an extra
#: row (it explores by its entropy term); the paper's Table 1 has DDPG and TD3.
ALGORITHMS = {"ddpg": "DDPG", "td3": "TD3", "sac": "SAC"}
#: The paper trained and tested every policy for 10 000 timesteps.
PAPER_TIMESTEPS = 10_000
SB3_DEFAULT_BUFFER = 1_000_000


class PolicyError(ArtifactError):
    """A policy file is missing, tampered with, or does not match what it is loaded for."""


def torch_device(requested: str) -> str:
    """The torch device a learner with ``policy.device`` = ``requested`` trains on: ``cpu`` stays ``cpu``; ``auto``
    is ``cuda`` when torch sees a GPU (under `grid run`, only the one Ray gave the task), else ``cpu``; ``cuda``
    without a GPU is a PolicyError."""
    if requested not in DEVICES:
        raise PolicyError(f"policy.device: {requested!r} is not one of {list(DEVICES)}")
    if requested == "cpu":
        return "cpu"
    import torch

    if torch.cuda.is_available():
        return "cuda"
    if requested == "cuda":
        raise PolicyError("policy.device is cuda but torch sees no GPU here (CUDA_VISIBLE_DEVICES="
                          f"{os.environ.get('CUDA_VISIBLE_DEVICES', 'unset')!r}); set it to auto or cpu")
    return "cpu"


def algorithm_class(name: str):
    import stable_baselines3

    if name not in ALGORITHMS:
        raise ValueError(f"unknown algorithm {name!r}; choose one of {sorted(ALGORITHMS)}")
    return getattr(stable_baselines3, ALGORITHMS[name])


@dataclass(frozen=True)
class TrainSpec:
    """One cell of the training grid."""

    algorithm: str
    representation: str
    seed: int
    timesteps: int
    hyperparameters: dict = field(default_factory=dict)
    n_envs: int = 1
    replay_buffer_gb: float = 4.0
    torch_threads: int = 2
    env_deviations: tuple[str, ...] = ()
    #: ``policy.demonstrations`` as a dict (``{}`` or ``episodes: 0`` = off) and the grasp it plays.
    demonstrations: dict = field(default_factory=dict)
    demo_cycle: tuple[tuple[float, ...], ...] = ()
    #: The demonstrator's grasp per episode (a ``GraspAimer``): ``demo_cycle`` unless it tracks the cube.
    demo_aimer: object = None
    #: ``policy.selection`` as a dict (``{}`` = off: the cell keeps its last actor).
    selection: dict = field(default_factory=dict)
    #: ``policy.device``: ``cpu``, ``auto`` (a GPU when torch sees one) or ``cuda`` (a GPU required).
    device: str = "cpu"

    def __post_init__(self) -> None:
        if self.device not in DEVICES:
            raise ValueError(f"policy.device: {self.device!r} is not one of {list(DEVICES)}")
        if self.uses_demonstrations and self.algorithm not in ("ddpg", "td3"):
            raise ValueError(f"policy.demonstrations: behaviour cloning is built for ddpg and td3, not "
                             f"{self.algorithm!r}; set policy.demonstrations.episodes to 0 for it")
        if self.uses_demonstrations and not self.demo_cycle:
            raise ValueError("policy.demonstrations: no grasp commands to demonstrate (demo_cycle is empty)")
        if self.selection and (self.selection.get("every", 0) < 1 or self.selection.get("episodes", 0) < 1):
            raise ValueError(f"policy.selection: every and episodes must be >= 1 when on, got {self.selection}")

    @property
    def uses_demonstrations(self) -> bool:
        return self.demonstrations.get("episodes", 0) > 0

    @classmethod
    def from_params(cls, params, algorithm: str, representation: str, seed: int) -> TrainSpec:
        """The cell (algorithm, representation, seed) of the grid that ``params`` (a ``Params``) configures."""
        from pepperlift.rl.demonstrations import GraspAimer
        from pepperlift.rl.env import env_deviations
        from pepperlift.rl.representations import get as get_representation

        cfg = params.policy
        demonstrations = cfg.demonstrations.for_representation(representation)
        aimer = GraspAimer(params.demo, params.arm, cfg.demonstrations.aim, params.env.action_margin)
        cycle = tuple(map(tuple, aimer.cycle())) if demonstrations else ()
        notes = env_deviations(params.arm, params.env, get_representation(representation).reward_history)
        ranges = params.ablation.settings[cfg.setting].get("arm", {}).get("ranges", {})
        if ranges:
            spans = [f"{joint} [{params.arm.ranges[joint][0]:g}, {params.arm.ranges[joint][1]:g}] rad"
                     for joint in sorted(ranges)]
            notes.append(f"arm.ranges set by setting {cfg.setting} (commands -1..1 span them): " + ", ".join(spans))
        selection = cfg.selection.model_dump() if cfg.selection.every > 0 else {}
        return cls(algorithm, representation, seed, cfg.timesteps[representation], dict(cfg.hyperparameters),
                   cfg.n_envs, cfg.replay_buffer_gb, cfg.torch_threads, tuple(notes), demonstrations, cycle,
                   aimer if demonstrations and aimer.tracks_cube else None, selection, cfg.device)

    @property
    def name(self) -> str:
        return f"{self.algorithm}-{self.representation}-s{self.seed}"

    def deviations(self) -> list[str]:
        """How this cell differs from the paper's protocol (empty = paper protocol)."""
        notes = list(self.env_deviations)
        if self.timesteps != PAPER_TIMESTEPS:
            notes.append(f"{self.timesteps} training timesteps (paper: {PAPER_TIMESTEPS})")
        if self.hyperparameters:
            notes.append("SB3 hyperparameters overridden: " + ", ".join(
                f"{k}={v}" for k, v in sorted(self.hyperparameters.items())))
        if self.uses_demonstrations:
            d = self.demonstrations
            notes.append(f"learns from up to {d['episodes']} scripted grasp demonstrations (noise sigma "
                         f"{d['sigma']:g}, at most half the budget, their steps counted in it): the actor cloned from those the reward model ended "
                         f"({d['bc_steps']} steps), the critic pre-fitted ({d['critic_steps']} updates), cloning "
                         f"loss weight {d['bc_weight']:g} during training")
            if d.get("aim"):
                notes.append("the demonstrated grasp re-aimed: " + ", ".join(
                    f"{k}={v}" for k, v in sorted(d["aim"].items())))
            if d.get("demo_batch_fraction"):
                notes.append(f"{d['demo_batch_fraction']:g} of every learner batch drawn from the demonstrations")
            if d.get("intervene_after"):
                notes.append(f"the demonstrator takes over training episodes still open after {d['intervene_after']} "
                             "steps (interventions; those the reward model ends are cloned too)")
            if d.get("aim", {}).get("track_cube"):
                notes.append("the demonstrator sees the table (a teleoperator): each demonstration's grasp turns "
                             "sideways to where the cube lies; the policy's observation and reward do not hold it")
        if self.selection:
            s = self.selection
            notes.append(f"the actor kept is the checkpoint (every {s['every']} steps, and the last) whose "
                         f"{s['episodes']} deterministic episodes (seeds {s['seed']} + k) the reward model ended "
                         "most often (SB3 EvalCallback-style selection)")
        return notes


def check_names(params: Params, source: str = "params.yaml") -> None:
    """Raise ConfigError naming each algorithm or representation of ``params`` that no registry knows."""
    from pepperlift.rl.representations import get as get_representation

    problems = [f"{source}: {key}: unknown algorithm {name!r}; choose from {sorted(ALGORITHMS)}"
                for key, names in (("policy.algorithms", params.policy.algorithms),
                                   ("spread.algorithms", params.spread.algorithms))
                for name in names if name not in ALGORITHMS]
    named = [("policy.representations", name) for name in params.policy.representations]
    named += [("policy.demonstrations: per_representation", name)
              for name in params.policy.demonstrations.per_representation]
    named.append(("ablation.representation", params.ablation.representation))
    for key, name in named:
        try:
            get_representation(name)
        except ValueError as error:
            problems.append(f"{source}: {key}: {error}")
    stray = [name for name in params.spread.representations if name not in params.policy.representations]
    if stray and not problems:
        problems.append(f"{source}: spread.representations: {stray} are not in policy.representations "
                        f"{list(params.policy.representations)} (the main pipeline prepares their resources)")
    if problems:
        raise ConfigError("\n".join(problems))


def grid_params(params: Params, setting: str | None = None) -> Params:
    """``params`` as a policy trains with them: the lever setting ``ablation.settings[setting]`` (default
    ``policy.setting``) merged in, every algorithm and representation name checked, in every setting of
    ``ablation.settings`` (a bad one fails the first stage that reads the grid, not its own cell, hours later)."""
    check_names(params)
    for name in params.ablation.settings:
        check_names(with_setting(params, name), source=f"params.yaml + ablation.settings.{name}")
    return with_setting(params, params.policy.setting if setting is None else setting)


def grid_cell(params: Params, algorithm: str, representation: str, seed: int) -> TrainSpec:
    """The TrainSpec of one cell of the grid; ConfigError if the grid (``policy.cells()``) has no such cell."""
    cfg = params.policy
    for value, allowed, key in ((algorithm, cfg.algorithms, "algorithms"),
                                (representation, cfg.representations, "representations")):
        if value not in allowed:
            raise ConfigError(f"{value!r} is not in policy.{key} {list(allowed)}")
    seeds = [s for algo, rep, s in cfg.cells() if (algo, rep) == (algorithm, representation)]
    if seed not in seeds:
        raise ConfigError(f"seed {seed} is not one of {representation}'s seeds {seeds} (policy.seeds, "
                          "policy.extra_seeds)")
    return TrainSpec.from_params(params, algorithm, representation, seed)


def spread_params(params: Params, spread: str) -> Params:
    """``params`` as a cell of the spread study trains with them (spread/dvc.yaml): the lever setting
    ``spread.setting`` (:func:`grid_params`), each cube spread ``spread`` m sideways (``scene.cube_jitter_y``) and
    the demonstrator aiming at the true cube where ``spread.track_cube`` says so. ConfigError when ``spread`` is not
    one of ``spread.spreads``."""
    labels = params.spread.labels
    if spread not in labels:
        raise ConfigError(f"spread {spread!r} is not one of spread.spreads {list(labels)}")
    base = grid_params(params, params.spread.setting)
    overrides = {"scene": {"cube_jitter_y": labels[spread]}}
    if base.policy.demonstrations.episodes > 0:
        overrides["policy"] = {"demonstrations": {"aim": {"track_cube": params.spread.track_cube}}}
    return with_overrides(base, overrides, source=f"params.yaml + spread {spread}")


def spread_cell(params: Params, algorithm: str, representation: str, seed: int) -> TrainSpec:
    """The TrainSpec of one cell of the spread study (``params`` from :func:`spread_params`): the grid's cell at
    ``spread.timesteps``; ConfigError when the study has no such cell."""
    study = params.spread
    for value, allowed, key in ((algorithm, study.algorithms, "algorithms"),
                                (representation, study.representations, "representations"),
                                (seed, study.seeds, "seeds")):
        if value not in allowed:
            raise ConfigError(f"{value!r} is not in spread.{key} {list(allowed)}")
    return replace(TrainSpec.from_params(params, algorithm, representation, seed), timesteps=study.timesteps)

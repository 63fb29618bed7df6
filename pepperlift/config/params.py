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
from collections.abc import Callable
from pathlib import Path
from typing import Any, Literal

import yaml

from pydantic import Field, ValidationError, model_validator

from pepperlift.config.base import PROFILES, ConfigError, Strict
from pepperlift.config.learning import (ClassifierConfig, EnvConfig, EvaluationConfig, MiningConfig, PolicyConfig,
                                        RepresentationsConfig, RewardConfig)
from pepperlift.config.scene import (ARM_REACH, RIGHT_SHOULDER_XY, ArmConfig, CameraConfig, CaptureConfig,
                                     DemoConfig, GraspConfig, SceneConfig)

#: Top-level sections an ablation setting may override (the levers; capture and classifier stay fixed).
ABLATION_SECTIONS = ("arm", "env", "policy")


class AblationConfig(Strict):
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


class SpreadConfig(Strict):
    """The cube-spread study (spread/dvc.yaml): one policy per (spread, representation, algorithm, seed), trained
    with the lever setting ``setting`` (the grid's, ``policy.setting``, or another to compare) for ``timesteps``
    while each cube lies up to ``spread`` m sideways of its place (``scene.cube_jitter_y``; x keeps
    ``scene.cube_jitter_xy``: the arm reaches sideways, not further ahead), then tested on ``episodes`` test episodes
    (``evaluation.seed + k``) and validated on ``validation_episodes``. Its representations are the grid's
    (``policy.representations``: their resources come from the main pipeline)."""

    spreads: tuple[float, ...] = Field(min_length=1, max_length=10, description="scene.cube_jitter_y values (m)")
    representations: tuple[str, ...] = Field(min_length=1)
    algorithms: tuple[str, ...] = Field(min_length=1)
    seeds: tuple[int, ...] = Field(min_length=1)
    timesteps: int = Field(ge=1, le=10_000_000)
    episodes: int = Field(ge=1, le=100_000, description="test episodes per cell and per control")
    track_cube: bool = Field(description="the demonstrator aims at the true cube (policy.demonstrations.aim.track_cube)")
    setting: str = Field(description="the lever setting (ablation.settings) every cell trains with")
    validation_episodes: int = Field(
        ge=0, le=100_000, description="validation episodes per cell (seeds ablation.validation_seed + k, never the "
                                      "test seeds): what a setting is chosen on across runs of the study; 0 = none")

    @property
    def labels(self) -> dict[str, float]:
        """Each spread by its label, as its cells' names, paths and metrics/spread.json keys spell it (as DVC
        renders the number in spread/dvc.yaml: 0.03)."""
        return {str(float(spread)): spread for spread in self.spreads}

    @model_validator(mode="after")
    def _distinct(self) -> SpreadConfig:
        for name in ("spreads", "representations", "algorithms", "seeds"):
            values = getattr(self, name)
            if len(set(values)) != len(values):
                raise ValueError(f"{name}: {list(values)} repeats a value")
        if any(not 0.0 <= spread <= 0.1 for spread in self.spreads):
            raise ValueError(f"spreads: each must lie in [0, 0.1] m, got {list(self.spreads)}")
        return self


class Params(Strict):
    """Everything in params.yaml."""

    profile: Literal[PROFILES]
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
    spread: SpreadConfig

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
        if self.policy.paper_protocol.setting not in self.ablation.settings:
            raise ValueError(f"policy.paper_protocol.setting: {self.policy.paper_protocol.setting!r} is not in "
                             f"ablation.settings {sorted(self.ablation.settings)}")
        if self.spread.setting not in self.ablation.settings:
            raise ValueError(f"spread.setting: {self.spread.setting!r} is not in ablation.settings "
                             f"{sorted(self.ablation.settings)}")
        if self.policy.setting not in self.ablation.settings:
            raise ValueError(f"policy.setting: {self.policy.setting!r} is not in ablation.settings "
                             f"{sorted(self.ablation.settings)}")
        if self.policy.demonstrations.episodes > 0 and self.arm.action_mode not in ("reach", "delta"):
            raise ValueError("policy.demonstrations: the scripted grasp is written for arm.action_mode reach or "
                             f"delta, got {self.arm.action_mode!r}; set demonstrations.episodes to 0 or change the mode")
        if self.policy.demonstrations.episodes > 0:
            self._aim_within_ranges()
        after = self.policy.demonstrations.intervene_after
        if after and after >= self.env.max_episode_steps:
            raise ValueError(f"policy.demonstrations.intervene_after: {after} steps leave none of an episode's "
                             f"env.max_episode_steps {self.env.max_episode_steps} to the demonstrator")
        if self.ablation.validation_seed == self.evaluation.seed:
            raise ValueError("ablation.validation_seed: must differ from evaluation.seed (test seeds stay unseen)")
        if self.policy.selection.seed in (self.evaluation.seed, self.ablation.validation_seed):
            raise ValueError("policy.selection.seed: must differ from evaluation.seed and ablation.validation_seed "
                             "(a checkpoint is never chosen on the episodes that score it)")
        self._spread_cells()
        for name in self.evaluation.filmstrip_representations:
            if name not in self.policy.representations:
                raise ValueError(f"evaluation.filmstrip_representations: {name!r} is not trained "
                                 f"(policy.representations = {list(self.policy.representations)})")
        return self


    def _spread_cells(self) -> None:
        """ValueError naming a spread of the study that puts a cube off the table or onto the other (its names are
        checked with the grid's, :func:`pepperlift.rl.spec.check_names`)."""
        for spread in self.spread.spreads:
            try:
                SceneConfig.model_validate({**self.scene.model_dump(), "cube_jitter_y": spread})
            except ValidationError as error:
                raise ValueError(f"spread.spreads: {spread} as scene.cube_jitter_y: "
                                 f"{error.errors()[0]['msg']}") from None

    def _aim_within_ranges(self) -> None:
        """ValueError naming each aimed joint angle that ``arm.ranges`` cannot command (or a mode without aim)."""
        aim = self.policy.demonstrations.aim
        named = [] if aim.shoulder_roll is None else [("shoulder_roll", "RShoulderRoll", aim.shoulder_roll)]
        named += [(f"retry_rolls[{i}]", "RShoulderRoll", roll) for i, roll in enumerate(aim.retry_rolls)]
        if aim.show_pose is not None:
            named += [("show_pose", joint, angle)
                      for joint, angle in zip(("RShoulderPitch", "RElbowRoll", "RShoulderRoll"), aim.show_pose)]
        if (named or aim.track_cube) and self.arm.action_mode != "reach":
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


def with_overrides(params: Params, overrides: dict, source: str) -> Params:
    """``params`` with ``overrides`` (a nested mapping, as a lever setting holds) merged over them and validated
    again; ConfigError naming ``source`` and every bad key. For what compares two configurations in one run (a
    benchmark's before and after), where adding a lever setting to params.yaml would be the wrong place."""
    return _validated(apply_overrides(params.model_dump(mode="json"), overrides), source)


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


def read_params(path: Path, then: Callable[[Params], Params] | None = None) -> Params:
    """The params file at ``path`` (the caller names it: stages, probes and benchmarks pass their
    ``params.yaml``), parsed and validated (:func:`parse_params`), then ``then(params)`` (e.g. merging a lever
    setting). ConfigError naming the file and every bad key; nothing is read from anywhere else."""
    path = Path(path)
    try:
        raw = yaml.safe_load(path.read_text())
    except yaml.YAMLError as error:
        raise ConfigError(f"{path.name}: not valid YAML ({' '.join(str(error).split())})") from None
    except OSError as error:
        raise ConfigError(f"{path}: cannot be read ({error.strerror or error})") from None
    params = parse_params(raw, source=path.name)
    return then(params) if then is not None else params

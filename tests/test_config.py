"""params validation: every bad value fails naming its key, before any side effect."""

from __future__ import annotations

import copy
import shutil
import subprocess
import sys

import pytest
import yaml

from conftest import ROOT
from pepperlift.config.base import ConfigError
from pepperlift.config.params import parse_params, with_overrides
from pepperlift.rl.spec import grid_params
from pepperlift.config.profiles import deep_merge, load_yaml, render_profile


def broken(raw: dict, path: str, value) -> dict:
    """A copy of ``raw`` with the dotted ``path`` set to ``value`` (or removed if value is KeyError)."""
    data = copy.deepcopy(raw)
    *parents, leaf = path.split(".")
    node = data
    for part in parents:
        node = node[int(part)] if isinstance(node, list) else node[part]
    if value is KeyError:
        del node[leaf]
    else:
        node[leaf] = value
    return data


@pytest.mark.parametrize("profile", ["smoke", "default", "paper"])
def test_every_profile_is_valid(profile):
    params = parse_params(yaml.safe_load(render_profile(profile, ROOT / "profiles")))
    assert params.profile == profile


def test_committed_params_yaml_is_a_generated_profile():
    text = (ROOT / "params.yaml").read_text()
    assert any(text == render_profile(name, ROOT / "profiles") for name in ("smoke", "default", "paper")), (
        "params.yaml is out of date with profiles/; run `python stages/use_profile.py default`")


def test_yaml_aliases_in_a_profile_become_independent_copies(tmp_path):
    path = tmp_path / "profile.yaml"
    path.write_text("a: &shared {k: [1, 2]}\nb: *shared\n")
    data = load_yaml(path)
    assert data == {"a": {"k": [1, 2]}, "b": {"k": [1, 2]}}
    assert data["a"] is not data["b"] and data["a"]["k"] is not data["b"]["k"]
    assert "&" not in yaml.safe_dump(data)
    settings = load_yaml(ROOT / "profiles" / "default.yaml")["ablation"]["settings"]
    aimed, pitch = (settings[name]["policy"] for name in ("demos_aimed", "demos_aimed_clipped"))
    assert aimed == pitch and aimed is not pitch  # the profile shares this block through an alias
    for name in ("smoke", "default", "paper"):
        assert "&id" not in render_profile(name, ROOT / "profiles")


@pytest.mark.parametrize("path, value, key", [
    ("seed", "7", "seed"),                                  # wrong type (string)
    ("seed", -1, "seed"),                                   # negative
    ("demo.trials", 0, "demo.trials"),                      # zero count
    ("scene.physics_hz", 240.5, "scene.physics_hz"),        # float for int
    ("profile", "fast", "profile"),                         # unknown profile name
    ("scene.cube_jitter_xy", "1e-3", "scene.cube_jitter_xy"),  # YAML 1.1 reads 1e-3 as a string
    ("scene.cube_jiter_xy", 0.01, "scene.cube_jiter_xy"),   # typo key
    ("scene.cubes.0.xy", [0.78, -0.17], "scene.cubes.0.xy"),  # off the table's far edge with its jitter
    ("scene.table_xy", [0.5, 0.3], "scene.cubes.0.xy"),       # the table moved from under the cubes
    ("scene.cubes.1.xy", [0.35, -0.15], "scene.cubes.1.xy"),  # the two cubes can overlap
    ("scene.cubes.0.xy", [0.45, 0.25], "scene.cubes.0.xy"),   # on the table, out of the arm's reach
    ("scene.cube_jitter_y", 0.25, "scene.cube_jitter_y"),      # beyond its bound
    ("scene.cube_jitter_y", -0.01, "scene.cube_jitter_y"),     # negative
    ("grasp", KeyError, "grasp"),                           # missing section
    ("scene.cubes.0.rgba", [1, 0, 0], "scene.cubes.0.rgba"),  # wrong length
    ("arm.ranges.RHand", [0.5, 0.2], "arm.ranges.RHand"),                # decreasing range
    ("arm.home.RShoulderRoll", 0.5, "arm.home.RShoulderRoll"),                 # outside the joint limit
    ("demo.cube", "green", "demo.cube"),                    # names no cube
    ("policy.timesteps.rewards15", 0, "policy.timesteps"),               # zero budget
    ("policy.timesteps.rewards15", KeyError, "policy.timesteps"),        # no budget for a trained cell
    ("policy.n_envs", "2", "policy.n_envs"),                             # wrong type
    ("policy.seeds", [0, -3], "policy.seeds"),                           # negative seed
    ("policy.hyperparameters", {"learning_rate": "1e-3"}, "policy.hyperparameters"),  # YAML 1.1 string
    ("policy.hyperparameters", {"batch_szie": 64}, "policy.hyperparameters"),          # typo key
    ("policy.hyperparameters", {"batch_size": 6.5}, "policy.hyperparameters"),         # float for int
    ("policy.hyperparameters", {"critic_layer_norm": 2}, "policy.hyperparameters"),    # a switch: 0 or 1
    ("env.success_threshold", 0, "env.success_threshold"),               # zero
    ("env.max_episode_steps", -50, "env.max_episode_steps"),             # negative count
    ("env.reward_camera", [8, 6], "env.reward_camera"),                  # too small
    ("evaluation.timesteps", 0, "evaluation.timesteps"),                 # zero count
    ("evaluation.filmstrip_representations", ["pca51"], "evaluation.filmstrip_representations"),
    ("representations.embedding.backbone", "resnet50", "representations.embedding.resnet50_weights"),
    ("representations.pca.max_images", 10, "representations.pca.max_images"),
    ("policy", KeyError, "policy"),                                       # missing section
    ("policy.hyperparameters", {"action_noise_sigma": 0.3, "ou_noise_sigma": 0.3}, "policy.hyperparameters"),
    ("arm.action_mode", "teleport", "arm.action_mode"),                  # unknown action mode
    ("env.reward_temperature", 0.0, "env.reward_temperature"),          # zero temperature
    ("env.success_bootstrap", "yes", "env.success_bootstrap"),          # string for bool
    ("evaluation.min_episodes.rewards15", KeyError, "evaluation.min_episodes"),  # no count for a cell
    ("ablation.run", ["sb3_defaults", "missing"], "ablation.run"),       # names no setting
    ("ablation.settings.noise", {"capture": {"sessions": 2}}, "ablation.settings"),  # not a lever section
    ("ablation.validation_seed", 100000, "ablation.validation_seed"),    # the test seeds
    ("policy.selection.seed", 200000, "policy.selection.seed"),          # the validation seeds
    ("policy.selection.every", -1, "policy.selection.every"),            # negative interval
    ("policy.selection.episodes", 0, "policy.selection.episodes"),       # nothing scores a checkpoint
    ("mining.episodes", -1, "mining.episodes"),                          # negative count
    ("mining.min_probability", 1.0, "mining.min_probability"),           # keeps nothing
    ("mining", KeyError, "mining"),                                       # missing section
    ("env.reward_history_pad", 1.5, "env.reward_history_pad"),           # not a probability
    ("env.action_margin", -0.1, "env.action_margin"),                    # would narrow the ranges
    ("policy.demonstrations.sigma", -0.1, "policy.demonstrations.sigma"),  # negative noise
    ("policy.demonstrations.episodes", 2.5, "policy.demonstrations.episodes"),  # float for int
    ("policy.demonstrations", KeyError, "policy.demonstrations"),        # missing section
    ("policy.demonstrations.intervene_after", -1, "policy.demonstrations.intervene_after"),  # negative count
    ("policy.demonstrations.intervene_after", 50, "policy.demonstrations.intervene_after"),  # = the episode's length
    ("policy.setting", "reach_fast", "policy.setting"),                  # names no ablation setting
    ("spread.setting", "demos_fast", "spread.setting"),                  # names no ablation setting
    ("policy.device", "gpu", "policy.device"),                           # cpu, auto or cuda
    ("policy.extra_seeds.seeds", [0, 1], "policy.extra_seeds"),          # seed 0 is in policy.seeds
    ("policy.extra_seeds.representations", ["pca51"], "policy.extra_seeds"),  # not a trained representation
    ("policy.demonstrations.per_representation", {"pca50": {"episodez": 2}},
     "policy.demonstrations.per_representation.pca50.episodez"),         # typo key
])
def test_bad_params_are_rejected_naming_the_key(default_raw, path, value, key):
    with pytest.raises(ConfigError) as error:
        parse_params(broken(default_raw, path, value))
    assert f"params.yaml: {key}" in str(error.value)


def test_overrides_merge_over_params_and_a_bad_one_names_its_key(default_raw):
    params = parse_params(default_raw)
    faster = with_overrides(params, {"arm": {"joint_speed": 3.0}, "scene": {"physics_hz": 200}}, "here + --set")
    assert (faster.arm.joint_speed, faster.scene.physics_hz) == (3.0, 200)
    assert faster.arm.ranges == params.arm.ranges and params.arm.joint_speed == default_raw["arm"]["joint_speed"]
    with pytest.raises(ConfigError, match=r"here \+ --set: arm.joint_speed"):
        with_overrides(params, {"arm": {"joint_speed": -1.0}}, "here + --set")


@pytest.mark.parametrize("path, value, key", [
    ("policy.algorithms", ["ddpg", "ppo"], "policy.algorithms: unknown algorithm 'ppo'"),
    ("policy.representations", ["pixels_1x1"], "policy.representations: unknown representation 'pixels_1x1'"),
    ("policy.demonstrations.per_representation", {"pixels_1x1": {"episodes": 2}},
     "policy.demonstrations: per_representation: unknown representation 'pixels_1x1'"),
    ("ablation.representation", "pca51", "ablation.representation: unknown representation 'pca51'"),
])
def test_unknown_registry_names_are_rejected_by_the_grid_naming_the_key(default_raw, path, value, key):
    """config is schema only; the policy stages check names against the registries (grid_params)."""
    raw = broken(default_raw, path, value)
    if path == "policy.representations":
        raw = broken(broken(raw, "policy.extra_seeds.representations", []), "evaluation.filmstrip_representations", [])
        raw = broken(raw, "policy.paper_protocol.representations", [])
        raw["policy"]["timesteps"]["pixels_1x1"] = 10
        raw["evaluation"]["min_episodes"]["pixels_1x1"] = 1
    params = parse_params(raw)  # the schema accepts any name
    with pytest.raises(ConfigError) as error:
        grid_params(params)
    assert f"params.yaml: {key}" in str(error.value)


@pytest.mark.parametrize("path, value, key", [
    ("policy.paper_protocol.representations", ["pixels_1x1"],
     "policy.paper_protocol: representations ['pixels_1x1'] are not in policy.representations"),
    ("policy.paper_protocol.seeds", [0, 0], "policy.paper_protocol: seeds [0, 0] must be distinct"),
    ("policy.paper_protocol.setting", "sb3_default", "policy.paper_protocol.setting: 'sb3_default' is not in "
                                                     "ablation.settings"),
])
def test_a_bad_paper_protocol_control_names_its_key(default_raw, path, value, key):
    with pytest.raises(ConfigError) as error:
        parse_params(broken(default_raw, path, value))
    assert f"params.yaml: {key}" in str(error.value)


def test_demonstrations_need_an_action_mode_the_grasp_is_written_for(default_raw):
    raw = broken(default_raw, "policy.demonstrations.episodes", 5)
    with pytest.raises(ConfigError, match="params.yaml: policy.demonstrations: the scripted grasp is written for"):
        parse_params(broken(raw, "arm.action_mode", "incremental"))
    assert parse_params(broken(raw, "arm.action_mode", "reach")).policy.demonstrations.episodes == 5


def test_deep_merge_overrides_leaves_and_keeps_siblings():
    base = {"a": {"b": 1, "c": [1, 2]}, "d": 0}
    assert deep_merge(base, {"a": {"c": [3]}}) == {"a": {"b": 1, "c": [3]}, "d": 0}
    assert base == {"a": {"b": 1, "c": [1, 2]}, "d": 0}


def test_unknown_profile_is_rejected():
    with pytest.raises(ConfigError, match="unknown profile 'fast'"):
        render_profile("fast", ROOT / "profiles")


@pytest.mark.parametrize("text, named", [
    (None, "params.yaml: demo.trials"),                           # a bad value
    ("seed: 0\nscene: {physics_hz: 240\n", "params.yaml: not valid YAML"),  # malformed: an unclosed mapping
    ("- 1\n- 2\n", "params.yaml: expected a mapping at the top level"),
])
def test_stage_with_bad_params_exits_nonzero_before_writing(tmp_path, default_raw, text, named):
    """A stage run on bad params names the file and key and leaves no output behind."""
    for name in ("stages", "pepperlift"):
        shutil.copytree(ROOT / name, tmp_path / name, ignore=shutil.ignore_patterns("__pycache__"))
    (tmp_path / "params.yaml").write_text(text or yaml.safe_dump(broken(default_raw, "demo.trials", -3)))
    result = subprocess.run([sys.executable, "stages/grasp_demo.py"], cwd=tmp_path, capture_output=True,
                            text=True, stdin=subprocess.DEVNULL, timeout=120)
    assert result.returncode == 2
    assert named in result.stderr and "Traceback" not in result.stderr, result.stderr
    assert not (tmp_path / "reports").exists() and not (tmp_path / "metrics").exists()


def test_the_grid_lists_every_cell_once_with_its_extra_seeds(default_raw):
    raw = broken(default_raw, "policy.representations", ["pca50", "rewards15"])
    raw = broken(raw, "evaluation.filmstrip_representations", ["rewards15"])
    policy = parse_params(raw).policy
    assert policy.extra_seeds.representations == ("rewards15",) and policy.extra_seeds.seeds == (1, 2, 3, 4)
    assert policy.cells() == [("ddpg", "pca50", 0), *(("ddpg", "rewards15", s) for s in range(5)),
                              ("td3", "pca50", 0), *(("td3", "rewards15", s) for s in range(5))]


def test_policy_setting_is_merged_for_the_grid_and_paper_keeps_sb3_defaults():
    default = grid_params(parse_params(yaml.safe_load(render_profile("default", ROOT / "profiles"))))
    aim = {"aim": {"shoulder_roll": -0.02, "show_pose": [-0.1, 0.6, -0.3], "retry_rolls": [-0.065, -0.00872665]}}
    assert default.policy.setting == "demos"
    assert (default.policy.selection.every, default.policy.selection.episodes) == (2000, 20)
    assert (default.arm.action_mode, default.env.reward_history_pad) == ("reach", 0.5)
    assert default.arm.ranges["RShoulderRoll"] == (-0.35, -0.00872665)
    assert default.arm.ranges["RShoulderPitch"] == (-0.1, 1.2)  # the show pitch -0.1 is command -1
    assert dict(default.policy.hyperparameters) == {"action_noise_sigma": 0.1}
    assert default.policy.demonstrations.for_representation("rewards15") == {
        "episodes": 40, "sigma": 0.03, "bc_steps": 2000, "critic_steps": 2000, "bc_weight": 10.0, **aim}
    assert default.policy.demonstrations.for_representation("pixels_320x240") == {
        "episodes": 2, "sigma": 0.03, "bc_steps": 200, "critic_steps": 0, "bc_weight": 10.0, **aim}
    raw_paper = parse_params(yaml.safe_load(render_profile("paper", ROOT / "profiles")))
    paper = grid_params(raw_paper)
    assert paper == raw_paper and paper.policy.setting == "sb3_defaults"
    assert (paper.arm.action_mode, paper.env.reward_history_pad, dict(paper.policy.hyperparameters)) == (
        "incremental", 0.0, {})
    assert [paper.policy.demonstrations.for_representation(r) for r in paper.policy.representations] == [{}] * 7
    assert paper.policy.selection.every == 0  # the paper keeps each cell's last actor


@pytest.mark.parametrize("overrides, key", [
    ({"policy": {"hyperparameters": {"batch_szie": 8}}}, "policy.hyperparameters: unknown key 'batch_szie'"),
    ({"env": {"reward_history_pad": 1.5}}, "env.reward_history_pad"),                   # out of range
    ({"arm": {"ranges": {"RShoulderRoll": [-0.35, 0.5]}}}, "arm.ranges.RShoulderRoll"),  # past the joint limit
    ({"policy": {"selection": {"seed": 100000}}}, "policy.selection.seed"),             # the test seeds
])
def test_every_lever_setting_is_validated_when_params_are_read(default_raw, overrides, key):
    """A bad value in a setting that neither policy.setting nor ablation.run names still fails at parse time,
    naming the setting and the key it sets, before any stage runs (not hours into the study)."""
    raw = broken(default_raw, "ablation.settings.zz_tenth", overrides)
    assert "zz_tenth" not in raw["ablation"]["run"] and raw["policy"]["setting"] != "zz_tenth"
    with pytest.raises(ConfigError) as error:
        parse_params(raw)
    assert f"params.yaml: ablation.settings.zz_tenth: {key}" in str(error.value)
    assert parse_params(broken(default_raw, "ablation.settings.zz_tenth", {}))  # an empty setting is the base


def test_a_settings_unknown_representation_is_named_by_the_grid(default_raw):
    raw = broken(default_raw, "ablation.settings.zz_tenth",
                 {"policy": {"demonstrations": {"per_representation": {"pixels_1x1": {"episodes": 2}}}}})
    with pytest.raises(ConfigError, match=r"params.yaml \+ ablation.settings.zz_tenth: policy.demonstrations: "
                                          r"per_representation: unknown representation 'pixels_1x1'"):
        grid_params(parse_params(raw))  # schema only at parse time; the registries are the grid's
